//! DICOM series: a directory of single-frame slices, parsed with dicom-rs (`dicom-object`).
//!
//! A directory scan keeps the image slices only: objects without an image (structured reports,
//! RT objects, presentation states: no Rows), images without a position (secondary captures),
//! localizers (scouts: ImageType LOCALIZER, or a minority of a series at another orientation),
//! multi-frame and colour images are skipped and counted by kind, so a study
//! export that holds them beside its CT reads as the CT. One series is read: chosen by
//! SeriesInstanceUID, or the only one, or the only one of more than one slice; its slices are
//! ordered by
//! ImagePositionPatient along the slice normal (the cross product of the two
//! ImageOrientationPatient directions), the slice spacing comes from those positions, and
//! RescaleSlope/RescaleIntercept are applied (Hounsfield units for CT). Uneven spacing, gantry
//! tilt (positions that do not advance along the normal), slices of different sizes or
//! orientations and compressed pixel data (in the series read) are refused with the file named. The geometry is in
//! DICOM's patient frame, left-posterior-superior.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dicom_dictionary_std::tags;
use dicom_object::{DefaultDicomObject, OpenFileOptions};

use crate::error::{Error, Result, Setting, SETTING};
use crate::volume::{checked_voxel_count, Geometry, Volume};

mod codecs;
mod lengths;
mod pixels;
use lengths::check_lengths;
use pixels::{read_pixels, rescale};

/// DICOM's patient frame.
pub const SPACE: &str = "left-posterior-superior";

/// Native (uncompressed) transfer syntaxes; the little-endian ones and the retired big-endian.
const NATIVE_SYNTAXES: [&str; 3] = [
    "1.2.840.10008.1.2",
    "1.2.840.10008.1.2.1",
    "1.2.840.10008.1.2.2",
];

/// Compressed transfer syntaxes whose pixels are decoded ([`codecs`], pure Rust): RLE
/// lossless, JPEG baseline, extended (8-bit; a 12-bit stream is refused with the decoder's
/// message), lossless (process 14 and its first-order selection),
/// JPEG 2000 lossless and lossy.
const DECODED_SYNTAXES: [&str; 7] = [
    "1.2.840.10008.1.2.5",
    "1.2.840.10008.1.2.4.50",
    "1.2.840.10008.1.2.4.51",
    "1.2.840.10008.1.2.4.57",
    "1.2.840.10008.1.2.4.70",
    "1.2.840.10008.1.2.4.90",
    "1.2.840.10008.1.2.4.91",
];

/// One series found in a directory.
#[derive(Debug, Clone, PartialEq)]
pub struct SeriesSummary {
    pub uid: String,
    pub description: String,
    pub modality: String,
    /// Slices (files) in the series.
    pub slices: usize,
    /// Columns × rows of its first slice.
    pub size: [usize; 2],
}

/// What one slice's header says; the pixel data is read once the series is chosen.
struct Slice {
    path: PathBuf,
    series: String,
    description: String,
    modality: String,
    position: [f64; 3],
    orientation: [f64; 6],
    pixel_spacing: [f64; 2],
    size: [usize; 2],
    bits_allocated: u16,
    bits_stored: u16,
    signed: bool,
    slope: f64,
    intercept: f64,
    thickness: Option<f64>,
    /// Its transfer syntax UID: native, or one of [`DECODED_SYNTAXES`] (checked for the
    /// series chosen).
    syntax: String,
}

impl Slice {
    fn is_native(&self) -> bool {
        NATIVE_SYNTAXES.contains(&self.syntax.as_str())
    }

    /// Whether its pixels can be read: native, or compressed in a syntax we decode.
    fn is_readable(&self) -> bool {
        self.is_native() || DECODED_SYNTAXES.contains(&self.syntax.as_str())
    }
}

/// What a DICOM file of a directory holds.
enum Found {
    Slice(Box<Slice>),
    /// Not an image slice of a volume: the kind, as `vicinity info` counts them.
    Other(&'static str),
}

/// The DICOM slices of one directory, each header read once: list its series, then read one.
pub struct Directory {
    path: PathBuf,
    slices: Vec<Slice>,
    /// Files that were not DICOM (no "DICM" magic, or DICOMDIR).
    pub skipped: usize,
    /// DICOM files that are not image slices, by kind (see [`Directory::scan`]).
    pub others: BTreeMap<&'static str, usize>,
}

/// The series in `dir`, in UID order, with the number of files that were not DICOM.
pub fn list_series(dir: &Path) -> Result<(Vec<SeriesSummary>, usize)> {
    let directory = Directory::scan(dir)?;
    Ok((directory.series(), directory.skipped))
}

/// Reads one series of the directory `dir`: the only one, or the one whose SeriesInstanceUID is
/// `series`.
pub fn read_series(dir: &Path, series: Option<&str>) -> Result<(Volume, SeriesSummary)> {
    Directory::scan(dir)?.read(series)
}

impl Directory {
    /// Reads the header of every DICOM file in `dir`, keeping the image slices; the others are
    /// counted by kind in [`Directory::others`].
    pub fn scan(dir: &Path) -> Result<Directory> {
        scan(dir)
    }

    /// The series found, in UID order.
    pub fn series(&self) -> Vec<SeriesSummary> {
        let mut by_uid: BTreeMap<&str, Vec<&Slice>> = BTreeMap::new();
        for s in &self.slices {
            by_uid.entry(&s.series).or_default().push(s);
        }
        by_uid
            .into_iter()
            .map(|(uid, slices)| SeriesSummary {
                uid: uid.to_string(),
                description: slices[0].description.clone(),
                modality: slices[0].modality.clone(),
                slices: slices.len(),
                size: slices[0].size,
            })
            .collect()
    }

    /// Reads one series: the only one, or the one whose SeriesInstanceUID is `series`.
    ///
    /// Long (about 130 lines) on purpose: it is the series' consistency checks in the order they
    /// depend on each other (choice, sizes, orientation, order along the normal, spacing, tilt,
    /// pixels), each naming the offending file; split up, each piece would need all of them.
    pub fn read(self, series: Option<&str>) -> Result<(Volume, SeriesSummary)> {
        let dir = self.path.as_path();
        let bad = |m: String| Error::format(dir, m);
        let all = self.slices;
        let mut uids: BTreeMap<&str, usize> = BTreeMap::new();
        for s in &all {
            *uids.entry(&s.series).or_default() += 1;
        }
        let listing = || {
            uids.iter()
                .map(|(u, n)| format!("{u} ({n} slices)"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        // Without a choice, the only series, or the only one that is a volume (more than one
        // slice) beside single images.
        let volumes: Vec<&str> = uids
            .iter()
            .filter(|(_, &n)| n > 1)
            .map(|(u, _)| *u)
            .collect();
        let uid = match series {
            Some(want) if uids.contains_key(want) => want.to_string(),
            Some(want) => return Err(bad(format!("no series {want}; found {}", listing()))),
            None if uids.len() > 1 && volumes.len() == 1 => volumes[0].to_string(),
            None if uids.len() > 1 => {
                return Err(Error::setting(
                    Some(dir),
                    Setting::Series,
                    format!(
                        "holds {} series: choose one with {SETTING} UID: {}",
                        uids.len(),
                        listing()
                    ),
                ))
            }
            None => uids.keys().next().expect("scan finds a slice").to_string(),
        };
        let mut slices: Vec<Slice> = all.into_iter().filter(|s| s.series == uid).collect();
        if let Some(s) = slices.iter().find(|s| !s.is_readable()) {
            return Err(compressed_syntax(&s.path, &s.syntax));
        }

        // Every slice must share the first one's grid.
        let first = &slices[0];
        for s in &slices[1..] {
            let what = if s.size != first.size {
                Some(format!(
                    "is {}×{}, {} is {}×{}",
                    s.size[0],
                    s.size[1],
                    name(&first.path),
                    first.size[0],
                    first.size[1]
                ))
            } else if !close(&s.orientation, &first.orientation, 1e-4) {
                Some("has another ImageOrientationPatient than the series' first slice".into())
            } else if !close(&s.pixel_spacing, &first.pixel_spacing, 1e-6) {
                Some("has another PixelSpacing than the series' first slice".into())
            } else if (s.bits_allocated, s.bits_stored, s.signed)
                != (first.bits_allocated, first.bits_stored, first.signed)
            {
                Some("stores pixels with other bits or sign than the series' first slice".into())
            } else {
                None
            };
            if let Some(what) = what {
                return Err(Error::format(&s.path, what));
            }
        }
        let o = first.orientation;
        let row = [o[0], o[1], o[2]];
        let col = [o[3], o[4], o[5]];
        let normal = unit(cross(row, col));
        let (row, col) = (unit(row), unit(col));
        let along = |p: &[f64; 3]| dot(*p, normal);
        slices.sort_by(|a, b| along(&a.position).total_cmp(&along(&b.position)));
        let first = &slices[0];

        let spacing_z = if slices.len() == 1 {
            slices[0].thickness.filter(|t| *t > 0.0).unwrap_or(1.0)
        } else {
            let steps: Vec<f64> = slices
                .windows(2)
                .map(|w| along(&w[1].position) - along(&w[0].position))
                .collect();
            let mean = steps.iter().sum::<f64>() / steps.len() as f64;
            // The series' step is the median: a gap or a stray slice moves the mean, and the
            // error would name a slice next to which nothing is wrong.
            let mut sorted = steps.clone();
            sorted.sort_by(f64::total_cmp);
            let median = sorted[sorted.len() / 2];
            for (w, step) in slices.windows(2).zip(&steps) {
                if *step <= 1e-6 {
                    return Err(Error::format(
                        &w[1].path,
                        format!(
                            "has the same ImagePositionPatient along the slice normal as {}: duplicate slice",
                            name(&w[0].path)
                        ),
                    ));
                }
                // Positions are decimal strings of a few digits: allow 1% or 0.01 mm.
                let tolerance = (0.01 * median).max(0.01);
                if (step - median).abs() > tolerance {
                    let times = (step / median).round();
                    let what = if times >= 2.0 && (step - times * median).abs() <= tolerance {
                        let n = times as usize - 1;
                        format!("{n} slice{} missing", if n == 1 { "" } else { "s" })
                    } else {
                        "uneven slice spacing".into()
                    };
                    return Err(Error::format(
                        &w[1].path,
                        format!(
                            "{what}: {step:.4} mm from {} to {}, the series steps {median:.4} mm",
                            name(&w[0].path),
                            name(&w[1].path)
                        ),
                    ));
                }
                let delta: [f64; 3] = std::array::from_fn(|c| w[1].position[c] - w[0].position[c]);
                let sideways: [f64; 3] = std::array::from_fn(|c| delta[c] - step * normal[c]);
                if dot(sideways, sideways).sqrt() > (0.01 * step).max(0.01) {
                    return Err(Error::format(
                        &w[1].path,
                        "slice positions move sideways to the slice normal (gantry tilt or a sheared series): not a regular grid",
                    ));
                }
            }
            mean
        };

        let [columns, rows] = first.size;
        let dims = [columns, rows, slices.len()];
        let count = checked_voxel_count(dims).map_err(|e| bad(e.to_string()))?;
        let per_slice = columns * rows;
        pixels::check_fit(&slices, [columns, rows])?;
        let mut raw: Vec<i64> = Vec::with_capacity(count);
        for s in &slices {
            read_pixels(s, per_slice, &mut raw)?;
        }
        let samples = rescale(&slices, per_slice, raw);
        let geometry = Geometry {
            // PixelSpacing is (between rows, between columns): x steps along a row.
            spacing: [first.pixel_spacing[1], first.pixel_spacing[0], spacing_z],
            origin: slices[0].position,
            axes: [row, col, normal],
            space: Some(SPACE.into()),
            nifti_codes: None,
        };
        let summary = SeriesSummary {
            uid,
            description: slices[0].description.clone(),
            modality: slices[0].modality.clone(),
            slices: slices.len(),
            size: first.size,
        };
        let volume = Volume::new(dims, samples, geometry).map_err(|e| bad(e.to_string()))?;
        Ok((volume, summary))
    }
}

/// The DICOM slices of `dir` (files with the DICM magic; others are counted and skipped).
fn scan(dir: &Path) -> Result<Directory> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut paths: Vec<PathBuf> = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let path = entry.path();
        if path.is_file() {
            paths.push(path);
        }
    }
    paths.sort();
    // A DICOMDIR index and no slices beside it (they are in its subfolders): the files it
    // references.
    let index = dir.join("DICOMDIR");
    let dicomdir = paths.contains(&index);
    if dicomdir && paths.len() == 1 {
        paths = referenced_files(&index)?;
    }
    let mut slices = Vec::new();
    let mut skipped = 0;
    let mut others: BTreeMap<&'static str, usize> = BTreeMap::new();
    for path in paths {
        if path.file_name().is_some_and(|n| n == "DICOMDIR") {
            skipped += 1;
            continue;
        }
        if !has_dicm_magic(&path)? {
            skipped += 1;
            continue;
        }
        match slice_header(&path)? {
            Found::Slice(s) => slices.push(*s),
            Found::Other(kind) => *others.entry(kind).or_default() += 1,
        }
    }
    let scouts = drop_other_orientations(&mut slices);
    if scouts > 0 {
        *others.entry(OTHER_ORIENTATION).or_default() += scouts;
    }
    if slices.is_empty() {
        let found = if !others.is_empty() {
            format!(
                "holds no image slices of a volume: only {}",
                others
                    .iter()
                    .map(|(k, n)| format!("{n} {k}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        } else if dicomdir {
            "holds a DICOMDIR index whose records reference no image slices".to_string()
        } else {
            format!("holds no DICOM files (no \"DICM\" at byte 128 in any of its {skipped} files)")
        };
        return Err(Error::format(dir, found));
    }
    Ok(Directory {
        path: dir.to_path_buf(),
        slices,
        skipped,
        others,
    })
}

/// How [`Directory::others`] counts slices dropped by [`drop_other_orientations`].
const OTHER_ORIENTATION: &str = "images at another orientation than their series (scouts)";

/// Drops, per series, the slices whose ImageOrientationPatient differs from that of most of the
/// series (scouts filed in the series they locate): only where most is more than half and at
/// least two slices, so a series split evenly between orientations is still refused by name
/// when read. Returns how many were dropped.
fn drop_other_orientations(slices: &mut Vec<Slice>) -> usize {
    let before = slices.len();
    let mut keep = vec![true; before];
    let series: std::collections::BTreeSet<String> =
        slices.iter().map(|s| s.series.clone()).collect();
    for uid in &series {
        let members: Vec<usize> = (0..before).filter(|&i| &slices[i].series == uid).collect();
        let alike =
            |i: usize, j: usize| close(&slices[i].orientation, &slices[j].orientation, 1e-4);
        let count = |i: usize| members.iter().filter(|&&j| alike(i, j)).count();
        let Some(&most) = members.iter().max_by_key(|&&i| count(i)) else {
            continue;
        };
        let n = count(most);
        if n < members.len() && n >= 2 && 2 * n > members.len() {
            for &i in &members {
                keep[i] = alike(i, most);
            }
        }
    }
    let mut flags = keep.into_iter();
    slices.retain(|_| flags.next().unwrap_or(true));
    before - slices.len()
}

/// The files a DICOMDIR's directory records reference (ReferencedFileID: path components
/// relative to the DICOMDIR's folder), in record order, each once; a reference that leaves the
/// folder or names no file is refused.
fn referenced_files(index: &Path) -> Result<Vec<PathBuf>> {
    let obj = open(index, false)?;
    let root = index.parent().unwrap_or(Path::new("."));
    let records = obj
        .element_opt(tags::DIRECTORY_RECORD_SEQUENCE)
        .ok()
        .flatten()
        .and_then(|e| e.items())
        .ok_or_else(|| Error::format(index, "has no DirectoryRecordSequence"))?;
    let (mut files, mut seen) = (Vec::new(), std::collections::HashSet::new());
    for record in records {
        let Some(id) = record.element_opt(tags::REFERENCED_FILE_ID).ok().flatten() else {
            continue; // patient, study and series records reference no file
        };
        let parts = id
            .to_multi_str()
            .map_err(|e| Error::format(index, format!("ReferencedFileID: {e}")))?;
        let mut path = root.to_path_buf();
        for part in parts.iter().map(|p| p.trim_end_matches(['\0', ' ']).trim()) {
            if part.is_empty() || part == "." || part == ".." || part.contains(['/', '\\']) {
                return Err(Error::format(
                    index,
                    format!("ReferencedFileID {parts:?} does not name a file below its folder"),
                ));
            }
            path.push(part);
        }
        if !path.is_file() {
            return Err(Error::format(
                index,
                format!("references {}, which is not there", path.display()),
            ));
        }
        if seen.insert(path.clone()) {
            files.push(path);
        }
    }
    Ok(files)
}

fn has_dicm_magic(path: &Path) -> Result<bool> {
    let mut head = [0u8; 132];
    let mut file = std::fs::File::open(path).map_err(|e| crate::io::input_error(path, e))?;
    let got = super::read_up_to(&mut file, &mut head).map_err(|e| Error::io(path, e))?;
    Ok(missing_prefix(&head[..got]).is_some())
}

/// How many bytes a DICOM file lacks before what dicom-rs reads (a 128-byte preamble, then
/// "DICM"): 0 for a standard file; 128 for one that starts with "DICM"; 132 for one that starts
/// with its file meta group, (0002,0000) UL. SimpleITK (GDCM) reads both kinds. None: not a
/// DICOM file with a file meta group.
fn missing_prefix(head: &[u8]) -> Option<usize> {
    if head.len() >= 132 && &head[128..132] == b"DICM" {
        Some(0)
    } else if head.starts_with(b"DICM") {
        Some(128)
    } else if head.starts_with(&[0x02, 0x00, 0x00, 0x00, b'U', b'L']) {
        Some(132)
    } else {
        None
    }
}

/// The first `limit` bytes of `path` as dicom-rs expects them, with the preamble (and magic)
/// the file lacks put in front, and how many bytes were put there.
fn read_dicom_prefix(path: &Path, limit: u64) -> Result<(Vec<u8>, usize)> {
    let bytes = crate::io::read_prefix(path, limit)?;
    let missing = missing_prefix(&bytes).unwrap_or(0);
    if missing == 0 {
        return Ok((bytes, 0));
    }
    let mut out = vec![0u8; 128];
    if missing == 132 {
        out.extend_from_slice(b"DICM");
    }
    out.extend_from_slice(&bytes);
    Ok((out, missing))
}

/// The first bytes of a slice read for its header: enough for any header we have seen, so a
/// 10 GiB slice is not loaded whole to learn its size (a longer header falls back to the whole
/// file).
const HEADER_PREFIX: u64 = 4 << 20;

fn open(path: &Path, header_only: bool) -> Result<DefaultDicomObject> {
    let total = crate::io::file_len(path)?;
    let mut bytes = None;
    if total > HEADER_PREFIX {
        // A large file: its header first, then (for the pixels) only as far as they end.
        let (head, missing) = read_dicom_prefix(path, HEADER_PREFIX)?;
        let pixel_end = check_lengths(path, &head, total as usize + missing)?;
        if header_only {
            if let Ok(obj) = OpenFileOptions::new()
                .read_until(tags::PIXEL_DATA)
                .from_reader(&head[..])
            {
                return Ok(obj);
            }
        } else if let Some(end) = pixel_end {
            bytes = Some(read_dicom_prefix(path, end.saturating_sub(missing) as u64)?.0);
        }
    }
    let bytes = match bytes {
        Some(b) => b,
        None => read_dicom_prefix(path, u64::MAX)?.0,
    };
    check_lengths(path, &bytes, bytes.len())?;
    let options = OpenFileOptions::new();
    let options = if header_only {
        options.read_until(tags::PIXEL_DATA)
    } else {
        options
    };
    options
        .from_reader(&bytes[..])
        .map_err(|e| Error::format(path, format!("not a readable DICOM file: {}", chain(&e))))
}

fn compressed_syntax(path: &Path, syntax: &str) -> Error {
    Error::format(
        path,
        format!(
            "transfer syntax {syntax} is not supported (JPEG-LS, deflate and others; RLE, JPEG and JPEG 2000 are read): decompress first (e.g. gdcmconv --raw)"
        ),
    )
}

/// An error and its causes, joined: dicom-rs puts the useful part in the sources.
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s += &format!(": {c}");
        cause = c.source();
    }
    s
}

/// One slice's header, every attribute the series checks need, each refused by name.
///
/// Long (about 140 lines) on purpose: one read per DICOM attribute, in a flat list that is
/// easier to check against the standard than helpers would be.
fn slice_header(path: &Path) -> Result<Found> {
    let obj = open(path, true)?;
    let syntax = obj
        .meta()
        .transfer_syntax()
        .trim_end_matches(['\0', ' '])
        .to_string();
    let missing = |tag: &str| Error::format(path, format!("has no {tag}"));
    let bad = |tag: &str, why: String| Error::format(path, format!("{tag}: {why}"));
    let text = |tag, name: &str| -> Result<Option<String>> {
        match obj.element_opt(tag) {
            Ok(Some(e)) => e
                .to_str()
                .map(|s| Some(s.trim_end_matches(['\0', ' ']).trim().to_string()))
                .map_err(|e| bad(name, e.to_string())),
            Ok(None) => Ok(None),
            Err(e) => Err(bad(name, e.to_string())),
        }
    };
    let floats = |tag, name: &str, n: usize| -> Result<Option<Vec<f64>>> {
        match obj.element_opt(tag) {
            Ok(Some(e)) => {
                let v = e.to_multi_float64().map_err(|e| bad(name, e.to_string()))?;
                if v.len() != n || v.iter().any(|x| !x.is_finite()) {
                    return Err(bad(name, format!("expected {n} finite numbers, got {v:?}")));
                }
                Ok(Some(v))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(bad(name, e.to_string())),
        }
    };
    let uint = |tag, name: &str| -> Result<Option<u32>> {
        match obj.element_opt(tag) {
            Ok(Some(e)) => e
                .to_int::<u32>()
                .map(Some)
                .map_err(|e| bad(name, e.to_string())),
            Ok(None) => Ok(None),
            Err(e) => Err(bad(name, e.to_string())),
        }
    };

    // Objects that are not slices of a volume, skipped (not refused): a study export holds them.
    let is_present = |tag| matches!(obj.element_opt(tag), Ok(Some(_)));
    if !is_present(tags::ROWS) {
        return Ok(Found::Other(
            "objects without an image (reports, RT, presentation states)",
        ));
    }
    if !is_present(tags::IMAGE_POSITION_PATIENT) || !is_present(tags::IMAGE_ORIENTATION_PATIENT) {
        return Ok(Found::Other(
            "images without a position (secondary captures)",
        ));
    }
    let image_type = text(tags::IMAGE_TYPE, "ImageType")?.unwrap_or_default();
    if image_type.to_ascii_uppercase().contains("LOCALIZER") {
        return Ok(Found::Other("localizers (scouts)"));
    }
    if uint(tags::NUMBER_OF_FRAMES, "NumberOfFrames")?.unwrap_or(1) != 1 {
        return Ok(Found::Other("multi-frame images"));
    }
    if uint(tags::SAMPLES_PER_PIXEL, "SamplesPerPixel")?.unwrap_or(1) != 1 {
        return Ok(Found::Other("colour images"));
    }
    let series = text(tags::SERIES_INSTANCE_UID, "SeriesInstanceUID")?
        .ok_or_else(|| missing("SeriesInstanceUID"))?;
    let rows = uint(tags::ROWS, "Rows")?.ok_or_else(|| missing("Rows"))?;
    let columns = uint(tags::COLUMNS, "Columns")?.ok_or_else(|| missing("Columns"))?;
    if rows == 0 || columns == 0 {
        return Err(Error::format(
            path,
            format!("is {columns}×{rows}: empty slice"),
        ));
    }
    let bits_allocated =
        uint(tags::BITS_ALLOCATED, "BitsAllocated")?.ok_or_else(|| missing("BitsAllocated"))?;
    if ![8, 16, 32].contains(&bits_allocated) {
        return Err(bad(
            "BitsAllocated",
            format!("{bits_allocated}: only 8, 16 and 32 are read"),
        ));
    }
    let bits_stored = uint(tags::BITS_STORED, "BitsStored")?.unwrap_or(bits_allocated);
    if !(1..=bits_allocated).contains(&bits_stored) {
        return Err(bad(
            "BitsStored",
            format!("{bits_stored} with BitsAllocated {bits_allocated}"),
        ));
    }
    let signed = uint(tags::PIXEL_REPRESENTATION, "PixelRepresentation")?.unwrap_or(0) == 1;
    let position = floats(tags::IMAGE_POSITION_PATIENT, "ImagePositionPatient", 3)?
        .ok_or_else(|| missing("ImagePositionPatient"))?;
    let orientation = floats(
        tags::IMAGE_ORIENTATION_PATIENT,
        "ImageOrientationPatient",
        6,
    )?
    .ok_or_else(|| missing("ImageOrientationPatient"))?;
    let (row, col) = (
        [orientation[0], orientation[1], orientation[2]],
        [orientation[3], orientation[4], orientation[5]],
    );
    if (dot(row, row) - 1.0).abs() > 1e-3
        || (dot(col, col) - 1.0).abs() > 1e-3
        || dot(row, col).abs() > 1e-3
    {
        return Err(bad(
            "ImageOrientationPatient",
            "the row and column directions are not orthonormal".into(),
        ));
    }
    let pixel_spacing =
        floats(tags::PIXEL_SPACING, "PixelSpacing", 2)?.ok_or_else(|| missing("PixelSpacing"))?;
    if pixel_spacing.iter().any(|&s| s <= 0.0) {
        return Err(bad(
            "PixelSpacing",
            format!("{pixel_spacing:?} is not positive"),
        ));
    }
    let slope = floats(tags::RESCALE_SLOPE, "RescaleSlope", 1)?.map_or(1.0, |v| v[0]);
    let intercept = floats(tags::RESCALE_INTERCEPT, "RescaleIntercept", 1)?.map_or(0.0, |v| v[0]);
    let thickness = floats(tags::SLICE_THICKNESS, "SliceThickness", 1)
        .ok()
        .flatten()
        .map(|v| v[0]);
    Ok(Found::Slice(Box::new(Slice {
        path: path.to_path_buf(),
        series,
        description: text(tags::SERIES_DESCRIPTION, "SeriesDescription")?.unwrap_or_default(),
        modality: text(tags::MODALITY, "Modality")?.unwrap_or_default(),
        position: [position[0], position[1], position[2]],
        orientation: std::array::from_fn(|i| orientation[i]),
        pixel_spacing: [pixel_spacing[0], pixel_spacing[1]],
        size: [columns as usize, rows as usize],
        bits_allocated: bits_allocated as u16,
        bits_stored: bits_stored as u16,
        signed,
        slope,
        intercept,
        thickness,
        syntax,
    })))
}

fn name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn unit(a: [f64; 3]) -> [f64; 3] {
    let len = dot(a, a).sqrt();
    a.map(|x| x / len)
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
