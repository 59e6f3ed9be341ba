//! NIfTI-1 and NIfTI-2 (`.nii`, `.nii.gz`, `.hdr`/`.img` pairs): sizes, datatype, pixdim
//! spacing, `scl_slope`/`scl_inter`, and the sform (else qform) orientation, carried to the
//! output as a right-anterior-superior frame.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::{Codec, ReadOptions};
use crate::error::{Error, Result};
use crate::volume::{
    checked_voxel_count_within, Geometry, Samples, ScalarType, Volume, MAX_VOXELS,
};

mod geometry;
mod write;

use geometry::*;
pub use write::write;
pub(crate) use write::write_payload;

/// The header fields this reader uses, from either version.
struct Header {
    big_endian: bool,
    dims: Vec<i64>,
    datatype: i16,
    pixdim: [f64; 8],
    vox_offset: f64,
    scl_slope: f64,
    scl_inter: f64,
    qform_code: i32,
    sform_code: i32,
    quatern: [f64; 3],
    qoffset: [f64; 3],
    srow: [[f64; 4]; 3],
    /// The spatial unit's code (xyzt_units & 7): 0 unknown, 1 m, 2 mm, 3 µm.
    space_units: u8,
    single_file: bool,
}

fn scalar_type(datatype: i16) -> Option<(ScalarType, usize)> {
    Some(match datatype {
        2 => (ScalarType::U8, 1),
        4 => (ScalarType::I16, 2),
        8 => (ScalarType::I32, 4),
        16 => (ScalarType::F32, 4),
        64 => (ScalarType::F64, 8),
        256 => (ScalarType::I8, 1),
        512 => (ScalarType::U16, 2),
        768 => (ScalarType::U32, 4),
        _ => return None,
    })
}

/// What a header says about where the chosen frame's data lies.
struct Plan {
    h: Header,
    ty: ScalarType,
    dims: [usize; 3],
    frame: usize,
    needed: usize,
    frame_bytes: usize,
    data_path: PathBuf,
    offset: usize,
    start: usize,
    end: usize,
}

/// Reads the header in `head` and locates the chosen frame's data.
fn plan(path: &Path, head: &[u8], options: &ReadOptions, limit: usize) -> Result<Plan> {
    let bad = |m: String| Error::format(path, m);
    let h = parse_header(path, head)?;
    let (ty, size) = scalar_type(h.datatype).ok_or_else(|| {
        bad(format!(
            "NIfTI datatype {} is not supported (use 8-, 16- or 32-bit integers, float32 or float64)",
            h.datatype
        ))
    })?;
    let ndim = h.dims[0];
    if !(1..=7).contains(&ndim) {
        return Err(bad(format!("dim[0] = {ndim} is not 1 to 7")));
    }
    let mut dims = [1usize; 3];
    let mut frames = 1;
    for (i, &d) in h.dims[1..=ndim as usize].iter().enumerate() {
        if d < 1 {
            return Err(bad(format!("dim[{}] = {d} is not positive", i + 1)));
        }
        if i < 3 {
            dims[i] = d as usize;
        } else if i == 3 {
            frames = usize::try_from(d).unwrap_or(usize::MAX);
        } else if d > 1 {
            return Err(bad(format!(
                "a {ndim}-D image with {d} entries along dimension {}; only 3-D volumes and 4-D series are read",
                i + 1
            )));
        }
    }
    let frame = super::choose_frame(path, frames, options.frame)?;
    let count = checked_voxel_count_within(dims, limit).map_err(|e| bad(e.to_string()))?;
    let (frame_bytes, needed) = super::frame_extent(path, count, size, frame)?;
    let (data_path, offset): (PathBuf, usize) = if h.single_file {
        if !(h.vox_offset >= 0.0 && h.vox_offset.fract() == 0.0) {
            return Err(bad(format!(
                "vox_offset {} is not a byte offset",
                h.vox_offset
            )));
        }
        (path.to_path_buf(), h.vox_offset as usize)
    } else {
        (image_path(path)?, h.vox_offset.max(0.0) as usize)
    };
    let end = offset
        .checked_add(needed)
        .ok_or_else(|| bad(format!("vox_offset {} lies beyond any file", h.vox_offset)))?;
    let start = end - frame_bytes;
    Ok(Plan {
        h,
        ty,
        dims,
        frame,
        needed,
        frame_bytes,
        data_path,
        offset,
        start,
        end,
    })
}

/// Reads a NIfTI file; a `.hdr` reads its data from the `.img` beside it. An uncompressed file
/// is read only as far as the chosen frame ends (a 10 GiB file declaring 8³ voxels is not loaded
/// whole).
pub fn read(path: &Path, options: &ReadOptions) -> Result<Volume> {
    let head = super::read_prefix(path, 540)?;
    if head.starts_with(&[0x1f, 0x8b]) {
        return read_bytes(path, super::read_file(path)?, options);
    }
    let raw = match plan(path, &head, options, MAX_VOXELS) {
        Ok(p) if p.h.single_file => super::read_prefix(path, p.end as u64)?,
        Ok(_) => head,
        Err(e) => return Err(e),
    };
    read_bytes(path, raw, options)
}

/// Where the chosen frame's samples lie, when they are uncompressed and can be read a box at a
/// time (see [`crate::io::layout`]); None for `.nii.gz` or a gzip-compressed `.img`. Errors are
/// those [`read`] gives for the header and the data's length.
pub(crate) fn layout(
    path: &Path,
    options: &ReadOptions,
) -> Result<Option<crate::io::layout::RawLayout>> {
    let head = super::read_prefix(path, 540)?;
    if head.starts_with(&[0x1f, 0x8b]) {
        return Ok(None);
    }
    let p = plan(path, &head, options, crate::volume::MAX_BRICKED_VOXELS)?;
    if !p.h.single_file && super::read_prefix(&p.data_path, 2)?.starts_with(&[0x1f, 0x8b]) {
        return Ok(None);
    }
    let len = super::file_len(&p.data_path)?;
    if len < p.end as u64 {
        return Err(super::truncated(
            &p.data_path,
            (len as usize).saturating_sub(p.offset),
            p.dims,
            p.ty,
            p.frame,
            p.needed,
        ));
    }
    Ok(Some(crate::io::layout::RawLayout {
        path: path.to_path_buf(),
        geometry: geometry(path, &p.h)?,
        scaling: scaling(&p.h),
        big_endian: p.h.big_endian,
        data: p.data_path,
        start: p.start as u64,
        dims: p.dims,
        stored: p.ty,
    }))
}

/// Reads a NIfTI file held in memory; `path` names it in errors and locates a `.img` beside a
/// `.hdr`.
pub fn read_bytes(path: &Path, raw: Vec<u8>, options: &ReadOptions) -> Result<Volume> {
    let bad = |m: String| Error::format(path, m);
    let gz = raw.starts_with(&[0x1f, 0x8b]);
    // Enough of the stream for either header; the data is inflated below once sizes are known.
    let inflated;
    let head: &[u8] = if gz {
        inflated = super::inflate_at_most(path, &raw, 540, Codec::Gzip)?;
        &inflated
    } else {
        &raw
    };
    let Plan {
        h,
        ty,
        dims,
        frame,
        needed,
        frame_bytes,
        data_path,
        offset,
        start,
        end,
    } = plan(path, head, options, MAX_VOXELS)?;
    // Only the chosen frame is kept: the bytes before it (the offset, earlier frames) are
    // inflated and dropped as they come.
    let gz_frame = |p: &Path, compressed: &[u8]| {
        super::inflate_at_least_after(p, compressed, start, frame_bytes, Codec::Gzip)
    };
    let bytes: Vec<u8> = if h.single_file && gz {
        gz_frame(path, &raw)?
    } else {
        let file = if h.single_file {
            raw
        } else if super::read_prefix(&data_path, 2)?.starts_with(&[0x1f, 0x8b]) {
            super::read_file(&data_path)?
        } else {
            super::read_prefix(&data_path, end as u64)?
        };
        if file.starts_with(&[0x1f, 0x8b]) {
            gz_frame(&data_path, &file)?
        } else if file.len() < end {
            return Err(super::truncated(
                &data_path,
                file.len().saturating_sub(offset),
                dims,
                ty,
                frame,
                needed,
            ));
        } else {
            file[start..end].to_vec()
        }
    };
    let mut samples =
        Samples::from_bytes(ty, &bytes, h.big_endian).map_err(|e| bad(e.to_string()))?;
    if let Some((slope, inter)) = scaling(&h) {
        samples = Samples::F64(samples.to_f64().iter().map(|v| v * slope + inter).collect());
    }
    let geometry = geometry(path, &h)?;
    Volume::new(dims, samples, geometry).map_err(|e| bad(e.to_string()))
}

/// The scaling `scl_slope · x + scl_inter` to apply, if any. A slope of 0 means none (NIfTI-1),
/// and so does one that is not finite, as nifti1_io and nibabel read it (nifti1_io stores a
/// non-finite field as 0); an intercept that is not finite is 0 (nifti1_io, ITK). ITK differs in
/// one case: with slope 0 and an intercept, it adds the intercept.
fn scaling(h: &Header) -> Option<(f64, f64)> {
    let (slope, inter) = (h.scl_slope, h.scl_inter);
    let inter = if inter.is_finite() { inter } else { 0.0 };
    (slope.is_finite() && slope != 0.0 && !(slope == 1.0 && inter == 0.0)).then_some((slope, inter))
}

fn image_path(hdr: &Path) -> Result<PathBuf> {
    for ext in ["img", "img.gz"] {
        let p = hdr.with_extension(ext);
        if p.exists() {
            return Ok(p);
        }
    }
    Err(Error::format(
        hdr,
        format!(
            "image file {} is missing",
            hdr.with_extension("img").display()
        ),
    ))
}

fn parse_header(path: &Path, b: &[u8]) -> Result<Header> {
    let bad = |m: &str| Error::format(path, m.to_string());
    if b.len() < 348 {
        return Err(bad("too short for a NIfTI header (348 bytes)"));
    }
    let sizeof = |big: bool| {
        let a: [u8; 4] = b[0..4].try_into().unwrap();
        if big {
            i32::from_be_bytes(a)
        } else {
            i32::from_le_bytes(a)
        }
    };
    let (version, big_endian) = match (sizeof(false), sizeof(true)) {
        (348, _) => (1, false),
        (_, 348) => (1, true),
        (540, _) => (2, false),
        (_, 540) => (2, true),
        (n, _) => {
            return Err(Error::format(
                path,
                format!("sizeof_hdr {n} is neither 348 (NIfTI-1) nor 540 (NIfTI-2)"),
            ))
        }
    };
    let r = Reader { b, big: big_endian };
    if version == 1 {
        let magic = &b[344..348];
        let single_file = match magic {
            b"n+1\0" => true,
            b"ni1\0" => false,
            // An Analyze 7.5 header is NIfTI-1's layout without its magic (and without a
            // placement: its orientation field is read differently by every tool).
            [0, 0, 0, 0] => {
                return Err(bad(
                    "an Analyze 7.5 header (no NIfTI magic), whose orientation tools read \
                     differently: convert it to NIfTI first, placing it as you know it was \
                     acquired (e.g. nibabel, or FSL fslchfiletype)",
                ))
            }
            _ => return Err(bad("NIfTI-1 magic is neither \"n+1\" nor \"ni1\"")),
        };
        Ok(Header {
            big_endian,
            dims: (0..8).map(|i| r.i16(40 + 2 * i) as i64).collect(),
            datatype: r.i16(70),
            pixdim: std::array::from_fn(|i| r.f32(76 + 4 * i) as f64),
            vox_offset: r.f32(108) as f64,
            scl_slope: r.f32(112) as f64,
            scl_inter: r.f32(116) as f64,
            qform_code: r.i16(252) as i32,
            sform_code: r.i16(254) as i32,
            quatern: std::array::from_fn(|i| r.f32(256 + 4 * i) as f64),
            qoffset: std::array::from_fn(|i| r.f32(268 + 4 * i) as f64),
            srow: std::array::from_fn(|row| {
                std::array::from_fn(|c| r.f32(280 + 16 * row + 4 * c) as f64)
            }),
            space_units: b[123] & 7,
            single_file,
        })
    } else {
        if b.len() < 540 {
            return Err(bad("too short for a NIfTI-2 header (540 bytes)"));
        }
        let single_file = match &b[4..8] {
            b"n+2\0" => true,
            b"ni2\0" => false,
            _ => return Err(bad("NIfTI-2 magic is neither \"n+2\" nor \"ni2\"")),
        };
        Ok(Header {
            big_endian,
            dims: (0..8).map(|i| r.i64(16 + 8 * i)).collect(),
            datatype: r.i16(12),
            pixdim: std::array::from_fn(|i| r.f64(104 + 8 * i)),
            vox_offset: r.i64(168) as f64,
            scl_slope: r.f64(176),
            scl_inter: r.f64(184),
            qform_code: r.i32(344),
            sform_code: r.i32(348),
            quatern: std::array::from_fn(|i| r.f64(352 + 8 * i)),
            qoffset: std::array::from_fn(|i| r.f64(376 + 8 * i)),
            srow: std::array::from_fn(|row| std::array::from_fn(|c| r.f64(400 + 32 * row + 8 * c))),
            space_units: (r.i32(500) & 7) as u8,
            single_file,
        })
    }
}

struct Reader<'a> {
    b: &'a [u8],
    big: bool,
}

macro_rules! getter {
    ($name:ident, $t:ty) => {
        fn $name(&self, at: usize) -> $t {
            const N: usize = std::mem::size_of::<$t>();
            let a: [u8; N] = self.b[at..at + N].try_into().unwrap();
            if self.big {
                <$t>::from_be_bytes(a)
            } else {
                <$t>::from_le_bytes(a)
            }
        }
    };
}

impl Reader<'_> {
    getter!(i16, i16);
    getter!(i32, i32);
    getter!(i64, i64);
    getter!(f32, f32);
    getter!(f64, f64);
}

/// The NIfTI world frame.
pub const SPACE: &str = "right-anterior-superior";
