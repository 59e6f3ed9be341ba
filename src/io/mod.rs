//! Reading volumes (NRRD, NIfTI, MetaImage, DICOM series) and writing them (NRRD, NIfTI,
//! MetaImage). Every reader checks declared sizes against the
//! data actually present before allocating, and names the file in every error.

pub mod bricked;
#[cfg(feature = "dicom")]
pub mod dicom;
pub mod layout;
pub mod metaimage;
pub mod nifti;
pub mod nrrd;
pub mod raw;
pub mod sums;

pub use crate::files::{
    check_not_input, probe_output, read_file, remove_temporaries, write_atomic,
};
pub(crate) use crate::files::{file_len, input_error, read_prefix, regular};

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result, Setting, SETTING};
use crate::volume::{Geometry, Volume};

/// Choices a reader cannot make from the file alone.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Which frame of a 4-D series (NIfTI, MetaImage, NRRD) to read, from 0. Without it a series of
    /// more than one frame is refused.
    pub frame: Option<usize>,
    /// Which DICOM series of a directory to read, by SeriesInstanceUID. Without it a directory
    /// holding more than one series is refused.
    pub series: Option<String>,
}

/// The formats volumes are read from and written to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Nrrd,
    Nifti,
    MetaImage,
    Dicom,
}

impl Format {
    pub fn name(self) -> &'static str {
        match self {
            Format::Nrrd => "NRRD",
            Format::Nifti => "NIfTI",
            Format::MetaImage => "MetaImage",
            Format::Dicom => "DICOM series",
        }
    }

    /// The format a file or directory is read as: a directory is a DICOM series, a file starting
    /// with the NRRD magic is NRRD, otherwise the extension decides.
    pub fn detect(path: &Path) -> Result<Format> {
        if path.is_dir() {
            return Ok(Format::Dicom);
        }
        regular(path)?;
        let mut head = [0u8; 132];
        let mut file = File::open(path).map_err(|e| input_error(path, e))?;
        let got = read_up_to(&mut file, &mut head).map_err(|e| Error::io(path, e))?;
        if head[..got].starts_with(b"NRRD") {
            return Ok(Format::Nrrd);
        }
        let name = path.to_string_lossy().to_ascii_lowercase();
        if [".nii", ".nii.gz", ".hdr"]
            .iter()
            .any(|e| name.ends_with(e))
        {
            return Ok(Format::Nifti);
        }
        if name.ends_with(".mha") || name.ends_with(".mhd") {
            return Ok(Format::MetaImage);
        }
        if got == 132 && &head[128..132] == b"DICM" {
            return Err(Error::format(
                path,
                "is one DICOM slice: give the directory holding its series",
            ));
        }
        Err(Error::setting(
            Some(path),
            Setting::RawLayout,
            format!("unrecognised format: expected NRRD (magic \"NRRD000x\"), NIfTI (.nii, .nii.gz, .hdr), MetaImage (.mha, .mhd) or a directory of DICOM slices; for headerless data give {SETTING}"),
        ))
    }

    /// The format an output path asks for, by its extension. Every name we write opens by
    /// that name in ITK/SimpleITK (and 3D Slicer), nibabel and teem/pynrrd, so a name they
    /// would not open as what we write is refused: `.nrrd.gz` (a gzip-wrapped NRRD no NRRD
    /// reader opens; gzip goes inside a `.nrrd` with `--gzip`).
    pub fn for_output(path: &Path) -> Result<Format> {
        let exact = path.to_string_lossy();
        let name = exact.to_ascii_lowercase();
        let known = [".nrrd", ".nii", ".nii.gz", ".mha", ".mhd", ".nrrd.gz"];
        if let Some(ext) = known
            .iter()
            .find(|e| name.ends_with(*e) && !exact.ends_with(*e))
        {
            return Err(Error::format(
                path,
                format!(
                    "name it with a lowercase {ext}: ITK and nibabel choose their reader by the \
                     name's case"
                ),
            ));
        }
        if name.ends_with(".nrrd.gz") {
            Err(Error::format(
                path,
                "ITK, Slicer and teem do not open a gzip-wrapped NRRD: name it .nrrd and add --gzip (gzip encoding inside the NRRD)",
            ))
        } else if name.ends_with(".nrrd") {
            Ok(Format::Nrrd)
        } else if name.ends_with(".nii") || name.ends_with(".nii.gz") {
            Ok(Format::Nifti)
        } else if name.ends_with(".mha") || name.ends_with(".mhd") {
            Ok(Format::MetaImage)
        } else {
            Err(Error::format(
                path,
                "unknown output format: name it .nrrd, .nii, .nii.gz, .mha or .mhd",
            ))
        }
    }

    /// As [`Format::for_output`], with whether the data is gzip-compressed: for NRRD (gzip
    /// encoding) and MetaImage (`CompressedData`) when `gzip` asks; for NIfTI exactly when the
    /// name ends `.nii.gz` (ITK and nibabel open a `.nii` as uncompressed), so `.nii` with
    /// `gzip` is refused.
    pub fn for_output_gzip(path: &Path, gzip: bool) -> Result<(Format, bool)> {
        let format = Format::for_output(path)?;
        if format != Format::Nifti {
            return Ok((format, gzip));
        }
        let gz = path.to_string_lossy().to_ascii_lowercase().ends_with(".gz");
        if gzip && !gz {
            return Err(Error::format(
                path,
                "a gzip-compressed NIfTI must be named .nii.gz (ITK and nibabel read a .nii as uncompressed)",
            ));
        }
        Ok((format, gz))
    }
}

/// As [`read_with`], also returning every file it read (the header, detached data files, each
/// DICOM slice): what an output must not overwrite ([`check_not_input`]).
pub fn read_with_sources(path: &Path, options: &ReadOptions) -> Result<(Volume, Vec<PathBuf>)> {
    crate::files::collecting_sources(path, || read_with(path, options))
}

/// As [`raw::read`], also returning the file it read.
pub fn read_raw_with_sources(path: &Path, spec: &raw::RawSpec) -> Result<(Volume, Vec<PathBuf>)> {
    raw::read(path, spec).map(|v| (v, vec![path.to_path_buf()]))
}

/// What every writer checks first: the samples fill the sizes, and the geometry is one every
/// format (and our readers) can carry (public fields let anything in; see [`Geometry::validate`]).
pub(crate) fn check_writable(
    path: &Path,
    dims: [usize; 3],
    samples: usize,
    geometry: &Geometry,
) -> Result<()> {
    check_writable_within(path, dims, samples, geometry, crate::volume::MAX_VOXELS)
}

/// As [`check_writable`] for a grid of up to `limit` voxels (a bricked run's output).
pub(crate) fn check_writable_within(
    path: &Path,
    dims: [usize; 3],
    samples: usize,
    geometry: &Geometry,
    limit: usize,
) -> Result<()> {
    let count = crate::volume::checked_voxel_count_within(dims, limit)
        .map_err(|e| Error::format(path, format!("not written: {e}")))?;
    if samples != count {
        return Err(Error::format(
            path,
            format!(
                "not written: {}×{}×{} needs {count} values, the volume holds {samples}",
                dims[0], dims[1], dims[2]
            ),
        ));
    }
    geometry
        .validate()
        .map_err(|e| Error::format(path, format!("not written: {e}")))
}

/// What can be checked of an output before computing it: the format its name gives (with
/// `gzip`, see [`Format::for_output_gzip`]), sizes that format can hold (NIfTI-1: 32767 per
/// axis), a geometry every format can carry ([`Geometry::validate`]), and that every file it
/// writes can be created.
pub fn check_output(path: &Path, dims: [usize; 3], geometry: &Geometry, gzip: bool) -> Result<()> {
    geometry
        .validate()
        .map_err(|e| Error::format(path, format!("not written: {e}")))?;
    if Format::for_output_gzip(path, gzip)?.0 == Format::Nifti {
        if let Some(d) = dims.iter().find(|&&d| d > i16::MAX as usize) {
            return Err(Error::format(
                path,
                format!("NIfTI-1 sizes are at most 32767; this volume has {d}"),
            ));
        }
    }
    probe_output(path)?;
    Ok(())
}

/// Every existing file [`write`] would replace or remove for `path`: the file itself and, for a
/// MetaImage `.mhd` over an earlier pair, that pair's data file (a new data file takes a free
/// name, so it replaces nothing).
pub fn output_files(path: &Path) -> Vec<PathBuf> {
    let mut files = vec![path.to_path_buf()];
    files.extend(metaimage::replaced_data_file(path));
    files
}

/// Reads a volume, choosing the format by content or extension (see [`Format::detect`]).
pub fn read(path: &Path) -> Result<Volume> {
    read_with(path, &ReadOptions::default())
}

/// Reads a volume with the choices in `options`.
pub fn read_with(path: &Path, options: &ReadOptions) -> Result<Volume> {
    let format = Format::detect(path)?;
    if options.series.is_some() && format != Format::Dicom {
        return Err(Error::setting(
            Some(path),
            Setting::Series,
            format!("{SETTING} applies only to a DICOM directory"),
        ));
    }
    match format {
        Format::Nrrd => nrrd::read_frame(path, options.frame),
        Format::Nifti => nifti::read(path, options),
        Format::MetaImage => metaimage::read(path, options),
        Format::Dicom => read_dicom(path, options),
    }
}

#[cfg(feature = "dicom")]
fn read_dicom(path: &Path, options: &ReadOptions) -> Result<Volume> {
    if options.frame.is_some() {
        return Err(Error::setting(
            Some(path),
            Setting::Frame,
            format!("{SETTING} does not apply to a DICOM series"),
        ));
    }
    dicom::read_series(path, options.series.as_deref()).map(|(volume, _)| volume)
}

#[cfg(not(feature = "dicom"))]
fn read_dicom(path: &Path, _: &ReadOptions) -> Result<Volume> {
    Err(Error::format(
        path,
        "is a directory; reading DICOM series needs the `dicom` feature",
    ))
}

/// Writes a volume in the format its extension names, with its geometry: `gzip` compresses
/// NRRD and MetaImage data, a `.nii.gz` name NIfTI (see [`Format::for_output_gzip`]).
pub fn write(path: &Path, volume: &Volume, gzip: bool) -> Result<()> {
    let (format, gz) = Format::for_output_gzip(path, gzip)?;
    match format {
        Format::Nrrd => nrrd::write_volume(path, volume, gz, false),
        Format::Nifti => nifti::write(path, volume, gz),
        Format::MetaImage => metaimage::write(path, volume, gz),
        Format::Dicom => unreachable!("for_output never names DICOM"),
    }
}

/// As [`write`], for a grid of `dims` whose samples of type `ty` (little-endian) are `payload`.
pub(crate) fn write_payload(
    path: &Path,
    dims: [usize; 3],
    geometry: &Geometry,
    ty: crate::volume::ScalarType,
    payload: &crate::files::Payload,
    gzip: bool,
) -> Result<()> {
    let count = payload.len() / ty.size() as u64;
    check_writable_within(
        path,
        dims,
        count as usize,
        geometry,
        crate::volume::MAX_BRICKED_VOXELS,
    )?;
    let (format, gz) = Format::for_output_gzip(path, gzip)?;
    match format {
        Format::Nrrd => nrrd::write_payload(path, dims, geometry, ty, payload, gz, false),
        Format::Nifti => nifti::write_payload(path, dims, geometry, ty, payload, gz),
        Format::MetaImage => metaimage::write_payload(path, dims, geometry, ty, payload, gz),
        Format::Dicom => unreachable!("for_output never names DICOM"),
    }
}

/// The frame to read of a series of `frames`, refusing a series without a choice and a choice
/// beyond it.
pub(crate) fn choose_frame(path: &Path, frames: usize, chosen: Option<usize>) -> Result<usize> {
    match chosen {
        None if frames > 1 => Err(Error::setting(
            Some(path),
            Setting::Frame,
            format!(
                "a 4-D series of {frames} frames: choose one with {SETTING} K (0 to {})",
                frames - 1
            ),
        )),
        None => Ok(0),
        Some(k) if k < frames => Ok(k),
        Some(k) => Err(Error::setting(
            Some(path),
            Setting::Frame,
            format!(
                "{SETTING} {k}: the file holds {frames} frame{} (0 to {})",
                if frames == 1 { "" } else { "s" },
                frames - 1
            ),
        )),
    }
}

/// Where each index axis points, as three letters of R/L, A/P, S/I (the axis' largest
/// component, after nibabel's `aff2axcodes`); geometry in no anatomical frame is taken as LPS
/// (see [`geometry_in`]).
pub fn orientation_code(g: &Geometry) -> String {
    let ras = geometry_in(g, nifti::SPACE);
    let letters = [['R', 'L'], ['A', 'P'], ['S', 'I']];
    ras.axes
        .iter()
        .map(|a| {
            let c = (0..3)
                .max_by(|&x, &y| a[x].abs().total_cmp(&a[y].abs()))
                .expect("three components");
            letters[c][usize::from(a[c] < 0.0)]
        })
        .collect()
}

/// Whether `space` names an anatomical frame (RAS, LAS, LPS): any other, or none, is taken as
/// LPS (see [`geometry_in`]).
pub fn is_anatomical(space: Option<&str>) -> bool {
    space.and_then(frame_signs).is_some()
}

/// Bytes of one frame of `count` samples of `size` bytes, and of the frames up to and including
/// `frame` (frames are stored one after another), refusing a frame no file could reach.
pub(crate) fn frame_extent(
    path: &Path,
    count: usize,
    size: usize,
    frame: usize,
) -> Result<(usize, usize)> {
    let frame_bytes = count * size;
    frame_bytes
        .checked_mul(frame + 1)
        .map(|needed| (frame_bytes, needed))
        .ok_or_else(|| Error::format(path, format!("frame {frame} lies beyond any file")))
}

/// The error for sample data shorter than the header declares.
pub(crate) fn truncated(
    path: &Path,
    have: usize,
    dims: [usize; 3],
    ty: crate::volume::ScalarType,
    frame: usize,
    needed: usize,
) -> Error {
    let upto = if frame > 0 {
        " up to the chosen frame"
    } else {
        ""
    };
    Error::format(
        path,
        format!(
            "truncated: {have} bytes of data, {}×{}×{} {} samples{upto} need {needed}",
            dims[0],
            dims[1],
            dims[2],
            ty.name()
        ),
    )
}

/// Per-axis signs of a named anatomical frame relative to right-anterior-superior.
fn frame_signs(space: &str) -> Option<[f64; 3]> {
    Some(match space.to_ascii_lowercase().as_str() {
        "right-anterior-superior" | "ras" => [1.0, 1.0, 1.0],
        "left-anterior-superior" | "las" => [-1.0, 1.0, 1.0],
        "left-posterior-superior" | "lps" => [-1.0, -1.0, 1.0],
        _ => return None,
    })
}

/// The same placement expressed in the world frame `space` (RAS, LAS or LPS). Geometry in no
/// declared frame, or in one without anatomical letters (NRRD `scanner-xyz`, `3D-right-handed`),
/// is taken as left-posterior-superior, as ITK takes it (a NRRD with `space dimension: 3` only,
/// a MetaImage, a NIfTI with neither qform nor sform): so a NIfTI written from it lands where
/// ITK, Slicer and ParaView show the input.
pub fn geometry_in(g: &Geometry, space: &str) -> Geometry {
    let mut out = g.clone();
    let to = frame_signs(space).expect("a known target frame");
    let from = g
        .space
        .as_deref()
        .and_then(frame_signs)
        .unwrap_or([-1.0, -1.0, 1.0]);
    let f: [f64; 3] = std::array::from_fn(|c| from[c] * to[c]);
    out.origin = std::array::from_fn(|c| g.origin[c] * f[c]);
    out.axes = g.axes.map(|v| std::array::from_fn(|c| v[c] * f[c]));
    out.space = Some(space.to_string());
    out
}

pub(crate) fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

/// A compressed stream's container.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Codec {
    /// gzip members (NRRD, `.nii.gz`).
    Gzip,
    /// A zlib stream (MetaImage `CompressedData`).
    Zlib,
}

/// Inflates at most `limit` bytes of a compressed stream: a stream that lies about its size is
/// never inflated further than the caller can use.
pub(crate) fn inflate_at_most(
    path: &Path,
    compressed: &[u8],
    limit: usize,
    codec: Codec,
) -> Result<Vec<u8>> {
    inflate_range(path, compressed, 0, limit, codec).map(|(_, out)| out)
}

/// Bytes `skip..skip + take` of a compressed stream (fewer where it ends sooner), and the number of
/// bytes before them that the stream held (`skip` unless it ended sooner). The skipped bytes are
/// inflated and thrown away a buffer at a time: an offset in a header costs time, never memory
/// (a `.nii.gz` whose vox_offset pointed 20 GB into a stream of zeros was OOM-killed).
pub(crate) fn inflate_range(
    path: &Path,
    compressed: &[u8],
    skip: usize,
    take: usize,
    codec: Codec,
) -> Result<(usize, Vec<u8>)> {
    let (mut reader, name): (Box<dyn Read>, &str) = match codec {
        Codec::Gzip => (
            Box::new(flate2::read::MultiGzDecoder::new(compressed)),
            "gzip",
        ),
        Codec::Zlib => (Box::new(flate2::read::ZlibDecoder::new(compressed)), "zlib"),
    };
    let corrupt = |e: std::io::Error| Error::format(path, format!("corrupt {name} data: {e}"));
    let skipped = std::io::copy(&mut (&mut reader).take(skip as u64), &mut std::io::sink())
        .map_err(corrupt)? as usize;
    let mut out = Vec::with_capacity(take.min(compressed.len().saturating_mul(64)));
    reader
        .take(take as u64)
        .read_to_end(&mut out)
        .map_err(corrupt)?;
    Ok((skipped, out))
}

/// Inflates a stream that must hold exactly `expected` bytes, refusing more without inflating
/// past `expected + 1`.
pub(crate) fn inflate_exact(
    path: &Path,
    compressed: &[u8],
    expected: usize,
    codec: Codec,
) -> Result<Vec<u8>> {
    inflate_exact_after(path, compressed, 0, expected, codec)
}

/// As [`inflate_exact`] for the `expected` bytes that follow `skip` bytes of the stream (NRRD's
/// `byte skip`), which are dropped as they are inflated.
pub(crate) fn inflate_exact_after(
    path: &Path,
    compressed: &[u8],
    skip: usize,
    expected: usize,
    codec: Codec,
) -> Result<Vec<u8>> {
    let (skipped, out) = inflate_range(path, compressed, skip, expected.saturating_add(1), codec)?;
    let declared = skip + expected;
    let including = if skip > 0 {
        format!(" (including a byte skip of {skip})")
    } else {
        String::new()
    };
    match out.len().cmp(&expected) {
        std::cmp::Ordering::Equal => Ok(out),
        std::cmp::Ordering::Less => Err(Error::format(
            path,
            format!(
                "truncated: compressed data inflates to {} bytes, the header declares {declared}{including}",
                skipped + out.len()
            ),
        )),
        std::cmp::Ordering::Greater => Err(Error::format(
            path,
            format!(
                "compressed data inflates past the {declared} bytes the header declares{including}"
            ),
        )),
    }
}

/// Inflates the first `needed` bytes of a stream that must hold at least that many (NIfTI
/// allows trailing extensions; a chosen frame need not be the last).
pub(crate) fn inflate_exact_or_more(
    path: &Path,
    compressed: &[u8],
    needed: usize,
    codec: Codec,
) -> Result<Vec<u8>> {
    inflate_at_least_after(path, compressed, 0, needed, codec)
}

/// As [`inflate_exact_or_more`] for the `needed` bytes that follow `skip` bytes of the stream
/// (a NIfTI frame after its offset and the frames before it), which are dropped as they are
/// inflated.
pub(crate) fn inflate_at_least_after(
    path: &Path,
    compressed: &[u8],
    skip: usize,
    needed: usize,
    codec: Codec,
) -> Result<Vec<u8>> {
    let (skipped, out) = inflate_range(path, compressed, skip, needed, codec)?;
    if out.len() < needed {
        return Err(Error::format(
            path,
            format!(
                "truncated: compressed data inflates to {} bytes, the header declares {}",
                skipped + out.len(),
                skip + needed
            ),
        ));
    }
    Ok(out)
}
