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

/// A voxel-to-world matrix in NIfTI's RAS frame: rows of (linear part | offset).
type Affine = [[f64; 4]; 3];

/// Where the grid lies, chosen from the qform and sform as ITK chooses (`itkNiftiImageIO`,
/// `SetImageIOOrientationFromNIfTI`): neither set, the identity in LPS at the origin; else the
/// sform where it is a rotation with scaling (no shear) and either there is no qform, its code
/// is scanner (1), or it matches the qform; else the qform; a sheared sform without a qform is
/// refused. Spacing is pixdim (as ITK: a scale in the sform that disagrees is left out), and
/// lengths are converted to mm from `xyzt_units` (metres and microns; unknown is mm).
fn geometry(path: &Path, h: &Header) -> Result<Geometry> {
    let scale = match h.space_units {
        1 => 1000.0,
        3 => 0.001,
        _ => 1.0,
    };
    let matrix = if h.qform_code == 0 && h.sform_code == 0 {
        None
    } else {
        Some(chosen_form(path, h)?)
    };
    let mut g = Geometry {
        nifti_codes: Some([
            h.qform_code.clamp(0, i16::MAX as i32) as i16,
            h.sform_code.clamp(0, i16::MAX as i32) as i16,
        ]),
        ..Geometry::default()
    };
    for axis in 0..3 {
        let pixdim = h.pixdim[axis + 1].abs();
        let column = matrix.map_or(0.0, |m| length(column(&m, axis)));
        g.spacing[axis] = scale
            * if pixdim.is_finite() && pixdim > 0.0 {
                pixdim
            } else if column.is_finite() && column > 0.0 {
                column
            } else {
                1.0
            };
    }
    match matrix {
        // ITK's reading of a NIfTI with no transform (nifti1_io's "method 1" has no frame).
        None => g.space = Some(super::metaimage::SPACE.into()),
        Some(m) => {
            for axis in 0..3 {
                let c = column(&m, axis);
                let len = length(c);
                if !(len.is_finite() && len > 0.0) {
                    return Err(Error::format(
                        path,
                        format!("the chosen transform's column {axis} has no length"),
                    ));
                }
                g.axes[axis] = c.map(|x| x / len);
            }
            g.origin = [m[0][3], m[1][3], m[2][3]].map(|x| x * scale);
            g.space = Some(SPACE.into());
        }
    }
    Ok(g)
}

fn column(m: &Affine, axis: usize) -> [f64; 3] {
    [m[0][axis], m[1][axis], m[2][axis]]
}

fn length(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// The sform or the qform, whichever ITK uses (see [`geometry`]); at least one code is set.
fn chosen_form(path: &Path, h: &Header) -> Result<Affine> {
    let q = qform(h);
    let s = if h.sform_code > 0 {
        h.srow
    } else {
        [[0.0; 4]; 3]
    };
    // ITK first takes the sform where it equals the qform element for element.
    let similar = (0..3).all(|r| (0..3).all(|c| (s[r][c] - q[r][c]).abs() <= 1e-5))
        && (0..3).map(|r| (s[r][3] - q[r][3]).abs()).sum::<f64>() <= 1e-7;
    let mut use_sform = h.sform_code > 0 && similar;
    if !use_sform && h.sform_code > 0 && rigid(&s) {
        use_sform = h.qform_code <= 0 || h.sform_code == 1 || same_placement(&s, &q);
    }
    if use_sform {
        Ok(s)
    } else if h.qform_code > 0 {
        Ok(q)
    } else {
        Err(Error::format(
            path,
            "the sform is sheared or singular (not a rotation with spacing) and there is no qform: \
             its axes are not orthonormal, which no output format (nor ITK) can carry",
        ))
    }
}

/// Whether a matrix is invertible and its columns, normalised, are orthonormal to 1e-4 (ITK's
/// test for an sform it can use).
fn rigid(m: &Affine) -> bool {
    let cols: [[f64; 3]; 3] = std::array::from_fn(|a| column(m, a));
    let lengths = cols.map(length);
    if lengths.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
        return false;
    }
    let unit: [[f64; 3]; 3] = std::array::from_fn(|a| cols[a].map(|x| x / lengths[a]));
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    (0..3).all(|i| (0..3).all(|j| (dot(unit[i], unit[j]) - f64::from(i == j)).abs() <= 1e-4))
}

/// Whether two matrices place the grid alike: the same axes, scales and offset to 1e-4.
fn same_placement(a: &Affine, b: &Affine) -> bool {
    (0..3).all(|axis| {
        let (ca, cb) = (column(a, axis), column(b, axis));
        let (la, lb) = (length(ca), length(cb));
        (la - lb).abs() <= 1e-4 && (0..3).all(|r| (ca[r] / la - cb[r] / lb).abs() <= 1e-4)
    }) && (0..3).all(|r| (a[r][3] - b[r][3]).abs() <= 1e-4)
}

/// The qform's matrix (nifti1_io's `nifti_quatern_to_mat44`; without a qform code, its
/// spacing-only matrix, which ITK compares the sform with).
fn qform(h: &Header) -> Affine {
    let d = |i: usize| {
        let p = h.pixdim[i];
        if p > 0.0 {
            p
        } else {
            1.0
        }
    };
    if h.qform_code <= 0 {
        return [
            [d(1), 0.0, 0.0, 0.0],
            [0.0, d(2), 0.0, 0.0],
            [0.0, 0.0, d(3), 0.0],
        ];
    }
    let [b, c, dq] = h.quatern;
    let a = (1.0 - (b * b + c * c + dq * dq)).max(0.0).sqrt();
    let rot = [
        [
            a * a + b * b - c * c - dq * dq,
            2.0 * (b * c - a * dq),
            2.0 * (b * dq + a * c),
        ],
        [
            2.0 * (b * c + a * dq),
            a * a + c * c - b * b - dq * dq,
            2.0 * (c * dq - a * b),
        ],
        [
            2.0 * (b * dq - a * c),
            2.0 * (c * dq + a * b),
            a * a + dq * dq - c * c - b * b,
        ],
    ];
    let qfac = if h.pixdim[0] < 0.0 { -1.0 } else { 1.0 };
    let scale = [d(1), d(2), d(3) * qfac];
    std::array::from_fn(|r| {
        [
            rot[r][0] * scale[0],
            rot[r][1] * scale[1],
            rot[r][2] * scale[2],
            h.qoffset[r],
        ]
    })
}

fn datatype_code(t: ScalarType) -> i16 {
    match t {
        ScalarType::U8 => 2,
        ScalarType::I16 => 4,
        ScalarType::I32 => 8,
        ScalarType::F32 => 16,
        ScalarType::F64 => 64,
        ScalarType::I8 => 256,
        ScalarType::U16 => 512,
        ScalarType::U32 => 768,
    }
}

/// The NIfTI world frame.
pub const SPACE: &str = "right-anterior-superior";

/// Writes a volume as a single-file NIfTI-1 (`.nii`, gzip-compressed for `.nii.gz`), its geometry
/// in the RAS frame as both an sform and, when the axes are orthonormal, a qform, with the
/// codes a NIfTI input declared ([`Geometry::nifti_codes`]; else 1, scanner). A NIfTI input with
/// neither form is written with neither again, so that every reader places the output as it
/// placed the input (ITK and nibabel differ there). NIfTI-1 stores geometry as float32:
/// spacing, origin and axes round to 24 bits.
pub fn write(path: &Path, volume: &Volume, gzip: bool) -> Result<()> {
    super::check_writable(path, volume.dims(), volume.len(), &volume.geometry)?;
    let data = volume.samples().to_bytes(false);
    write_payload(
        path,
        volume.dims(),
        &volume.geometry,
        volume.samples().scalar_type(),
        &crate::files::Payload::Bytes(&data),
        gzip,
    )
}

/// As [`write`], for `dims` samples of type `ty` (little-endian) in `payload` (the caller has
/// checked its length).
pub(crate) fn write_payload(
    path: &Path,
    dims: [usize; 3],
    geometry: &Geometry,
    ty: ScalarType,
    payload: &crate::files::Payload,
    gzip: bool,
) -> Result<()> {
    let g = super::geometry_in(geometry, SPACE);
    let [qform_code, sform_code] = match geometry.nifti_codes {
        Some([0, 0]) if without_transform(geometry) => [0, 0],
        Some([q, s]) if q > 0 || s > 0 => [q, s],
        _ => [1, 1],
    };
    let mut h = vec![0u8; 352];
    let mut put = |at: usize, bytes: &[u8]| h[at..at + bytes.len()].copy_from_slice(bytes);
    put(0, &348i32.to_le_bytes());
    put(38, b"r");
    let dim: [i16; 8] = [3, 0, 0, 0, 1, 1, 1, 1];
    for (i, d) in dim.iter().enumerate() {
        put(40 + 2 * i, &d.to_le_bytes());
    }
    for (i, &d) in dims.iter().enumerate() {
        let d = i16::try_from(d).map_err(|_| {
            Error::format(
                path,
                format!("NIfTI-1 sizes are at most 32767; this volume has {d}"),
            )
        })?;
        put(42 + 2 * i, &d.to_le_bytes());
    }
    put(70, &datatype_code(ty).to_le_bytes());
    put(72, &((ty.size() * 8) as i16).to_le_bytes());
    let (quatern, qfac) = quaternion(&g.axes).unzip();
    // Without a qform the sform must say where the grid is.
    let sform_code = if quatern.is_none() && sform_code == 0 {
        qform_code.max(1)
    } else {
        sform_code
    };
    let pixdim = [
        qfac.unwrap_or(1.0),
        g.spacing[0],
        g.spacing[1],
        g.spacing[2],
        1.0,
        0.0,
        0.0,
        0.0,
    ];
    for (i, p) in pixdim.iter().enumerate() {
        put(76 + 4 * i, &(*p as f32).to_le_bytes());
    }
    put(108, &352f32.to_le_bytes());
    put(112, &1f32.to_le_bytes());
    put(123, &[2]); // xyzt_units: millimetres
    let descrip = b"vicinity";
    put(148, descrip);
    if let (Some(q), true) = (quatern, qform_code > 0) {
        put(252, &qform_code.to_le_bytes());
        for (i, v) in q.iter().enumerate() {
            put(256 + 4 * i, &(*v as f32).to_le_bytes());
        }
        for (i, v) in g.origin.iter().enumerate() {
            put(268 + 4 * i, &(*v as f32).to_le_bytes());
        }
    }
    put(254, &sform_code.to_le_bytes());
    for row in (0..3).filter(|_| sform_code > 0) {
        let srow = [
            g.axes[0][row] * g.spacing[0],
            g.axes[1][row] * g.spacing[1],
            g.axes[2][row] * g.spacing[2],
            g.origin[row],
        ];
        for (c, v) in srow.iter().enumerate() {
            put(280 + 16 * row + 4 * c, &(*v as f32).to_le_bytes());
        }
    }
    put(344, b"n+1\0");
    super::write_atomic(path, |out| {
        if gzip {
            let mut enc = flate2::write::GzEncoder::new(out, flate2::Compression::new(6));
            enc.write_all(&h)?;
            payload.copy_to(&mut enc)?;
            enc.finish()?;
        } else {
            out.write_all(&h)?;
            payload.copy_to(out)?;
        }
        Ok(())
    })
}

/// Whether `g` is what a NIfTI with neither qform nor sform places (ITK: the identity in LPS at
/// the origin), so that one can be written for it.
fn without_transform(g: &Geometry) -> bool {
    let lps = super::geometry_in(g, super::metaimage::SPACE);
    lps.origin == [0.0; 3] && lps.axes == Geometry::default().axes
}

/// The qform quaternion (b, c, d) and qfac of the axes, when they are orthonormal
/// (after nifti1_io's `nifti_mat44_to_quatern`).
fn quaternion(axes: &[[f64; 3]; 3]) -> Option<([f64; 3], f64)> {
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    for i in 0..3 {
        for j in 0..3 {
            let want = if i == j { 1.0 } else { 0.0 };
            if (dot(axes[i], axes[j]) - want).abs() > 1e-6 {
                return None;
            }
        }
    }
    // r[row][col], column = axis.
    let mut r: [[f64; 3]; 3] = std::array::from_fn(|row| std::array::from_fn(|col| axes[col][row]));
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    let qfac = if det < 0.0 {
        for row in &mut r {
            row[2] = -row[2];
        }
        -1.0
    } else {
        1.0
    };
    let trace = r[0][0] + r[1][1] + r[2][2] + 1.0;
    let (mut a, mut b, mut c, mut d);
    if trace > 0.5 {
        a = 0.5 * trace.sqrt();
        b = 0.25 * (r[2][1] - r[1][2]) / a;
        c = 0.25 * (r[0][2] - r[2][0]) / a;
        d = 0.25 * (r[1][0] - r[0][1]) / a;
    } else {
        let xd = 1.0 + r[0][0] - r[1][1] - r[2][2];
        let yd = 1.0 + r[1][1] - r[0][0] - r[2][2];
        let zd = 1.0 + r[2][2] - r[0][0] - r[1][1];
        if xd > 1.0 {
            b = 0.5 * xd.sqrt();
            c = 0.25 * (r[0][1] + r[1][0]) / b;
            d = 0.25 * (r[0][2] + r[2][0]) / b;
            a = 0.25 * (r[2][1] - r[1][2]) / b;
        } else if yd > 1.0 {
            c = 0.5 * yd.sqrt();
            b = 0.25 * (r[0][1] + r[1][0]) / c;
            d = 0.25 * (r[1][2] + r[2][1]) / c;
            a = 0.25 * (r[0][2] - r[2][0]) / c;
        } else {
            d = 0.5 * zd.sqrt();
            b = 0.25 * (r[0][2] + r[2][0]) / d;
            c = 0.25 * (r[1][2] + r[2][1]) / d;
            a = 0.25 * (r[1][0] - r[0][1]) / d;
        }
        if a < 0.0 {
            (a, b, c, d) = (-a, -b, -c, -d);
        }
    }
    let _ = a;
    Some(([b, c, d], qfac))
}
