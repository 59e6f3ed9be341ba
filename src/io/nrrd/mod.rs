//! NRRD (teem's "nearly raw raster data"), versions NRRD0001 to NRRD0005: attached and detached
//! headers, raw, gzip and ascii encodings, every scalar type name, both byte orders, `spacings`
//! or `space directions`, `space origin`. The writer produces NRRD0005 with the input's geometry,
//! so 3D Slicer, ParaView and teem open a light volume aligned with its input.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::volume::{
    checked_voxel_count_within, Geometry, Samples, ScalarType, Volume, MAX_VOXELS,
};

mod data;
mod decode;
mod write;
use data::{refuse_long_raw, skip_bytes_then_inflate, skip_lines, take_raw};
use decode::{decode, parse_ascii};
pub(crate) use write::write_payload;
pub use write::{write, write_volume};

/// Largest header accepted: real headers are a few hundred bytes.
const MAX_HEADER: usize = 1 << 20;

/// Element type as declared, before 64-bit integers are narrowed to f64.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum NrrdType {
    Scalar(ScalarType),
    I64,
    U64,
}

impl NrrdType {
    fn size(self) -> usize {
        match self {
            NrrdType::Scalar(t) => t.size(),
            NrrdType::I64 | NrrdType::U64 => 8,
        }
    }
}

/// Parses every type name the NRRD format allows.
fn parse_type(name: &str) -> Option<NrrdType> {
    let n = name.split_whitespace().collect::<Vec<_>>().join(" ");
    use ScalarType::*;
    Some(match n.as_str() {
        "signed char" | "int8" | "int8_t" => NrrdType::Scalar(I8),
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => NrrdType::Scalar(U8),
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => {
            NrrdType::Scalar(I16)
        }
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => {
            NrrdType::Scalar(U16)
        }
        "int" | "signed int" | "int32" | "int32_t" => NrrdType::Scalar(I32),
        "uint" | "unsigned int" | "uint32" | "uint32_t" => NrrdType::Scalar(U32),
        "longlong"
        | "long long"
        | "long long int"
        | "signed long long"
        | "signed long long int"
        | "int64"
        | "int64_t" => NrrdType::I64,
        "ulonglong" | "unsigned long long" | "unsigned long long int" | "uint64" | "uint64_t" => {
            NrrdType::U64
        }
        "float" => NrrdType::Scalar(F32),
        "double" => NrrdType::Scalar(F64),
        _ => return None,
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Encoding {
    Raw,
    Gzip,
    Ascii,
}

/// The parsed header fields this reader uses.
#[derive(Debug, Default)]
struct Header {
    ty: Option<NrrdType>,
    dimension: Option<usize>,
    sizes: Option<Vec<usize>>,
    encoding: Option<Encoding>,
    big_endian: Option<bool>,
    spacings: Option<Vec<f64>>,
    /// Each axis' kind (domain, space, time, list, vector, …): which axis of a 4-D file is
    /// not spatial.
    kinds: Option<Vec<String>>,
    space_directions: Option<Vec<Option<Vec<f64>>>>,
    space_origin: Option<Vec<f64>>,
    space: Option<String>,
    space_dimension: Option<usize>,
    /// Per axis: `axis mins`, `axis maxs` (NaN: not given), and whether `centers` says node.
    axis_mins: Option<Vec<f64>>,
    axis_maxs: Option<Vec<f64>>,
    node_centered: Option<Vec<bool>>,
    data_file: Option<String>,
    line_skip: usize,
    byte_skip: i64,
}

/// Reads a NRRD file (attached or detached header). Raw data longer than the header declares is
/// refused from the file's length, before it is read (a 10 GiB file declaring 8³ voxels cost
/// 10.5 GB before its error).
pub fn read(path: &Path) -> Result<Volume> {
    read_frame(path, None)
}

/// As [`read`], choosing the frame (from 0) of a 4-D file (one whose fourth real axis is time
/// or a list: see [`frame_axis`]).
pub fn read_frame(path: &Path, frame: Option<usize>) -> Result<Volume> {
    let head = crate::io::read_prefix(path, MAX_HEADER as u64 + 1)?;
    if let Ok((header, start)) = parse_header(path, &head) {
        // A header the reader refuses (sizes past the limit, say) is refused before its data
        // is read.
        describe(path, &header, MAX_VOXELS, frame)?;
        if let (None, Some(start)) = (&header.data_file, start) {
            refuse_long_raw(path, &header, crate::io::file_len(path)?, start as u64)?;
        }
    }
    let bytes = crate::io::read_file(path)?;
    read_bytes_frame(path, &bytes, frame)
}

/// Reads NRRD from memory; `path` names it in errors and anchors a relative `data file`.
pub fn read_bytes(path: &Path, bytes: &[u8]) -> Result<Volume> {
    read_bytes_frame(path, bytes, None)
}

fn read_bytes_frame(path: &Path, bytes: &[u8], frame: Option<usize>) -> Result<Volume> {
    let (header, data_start) = parse_header(path, bytes)?;
    let bad = |m: String| Error::format(path, m);
    let Described {
        ty,
        dims,
        count,
        frames,
        needed,
        big_endian,
        encoding,
        geometry,
    } = describe(path, &header, MAX_VOXELS, frame)?;

    // The data: after the header, or in the detached file.
    let (data_path, data_bytes): (PathBuf, Vec<u8>) = match &header.data_file {
        None => {
            if data_start.is_none() {
                return Err(bad(
                    "header ends without a blank line and names no \"data file\"".into(),
                ));
            }
            (path.to_path_buf(), Vec::new())
        }
        Some(name) => {
            let base = path.parent().unwrap_or(Path::new("."));
            let p = base.join(name);
            refuse_long_raw(&p, &header, crate::io::file_len(&p).unwrap_or(0), 0)?;
            let b = crate::io::read_file(&p)
                .map_err(|e| Error::format(path, format!("data file {e}")))?;
            (p, b)
        }
    };
    let data: &[u8] = match (&header.data_file, data_start) {
        (None, Some(start)) => &bytes[start..],
        _ => &data_bytes,
    };
    let data = skip_lines(&data_path, data, header.line_skip)?;
    let payload = match encoding {
        Encoding::Raw => take_raw(&data_path, data, header.byte_skip, needed)?,
        Encoding::Gzip => {
            let inflated = skip_bytes_then_inflate(&data_path, data, header.byte_skip, needed)?;
            return finish(
                path,
                dims,
                frame_of(
                    decode(ty, &inflated, big_endian, &data_path)?,
                    dims,
                    &frames,
                ),
                geometry,
            );
        }
        Encoding::Ascii => {
            return finish(
                path,
                dims,
                frame_of(parse_ascii(&data_path, data, ty, count)?, dims, &frames),
                geometry,
            );
        }
    };
    finish(
        path,
        dims,
        frame_of(decode(ty, payload, big_endian, &data_path)?, dims, &frames),
        geometry,
    )
}

/// The chosen frame of a 4-D file's samples (all of them, fastest axis first), as a 3-D grid of
/// `dims`; 3-D samples as they are.
fn frame_of(samples: Samples, dims: [usize; 3], frames: &Option<Frames>) -> Samples {
    let Some(f) = frames else {
        return samples;
    };
    let n = samples.len() / (dims[0] * dims[1] * dims[2]).max(1);
    // The four axes' sizes, fastest first, and their strides.
    let mut sizes = dims.to_vec();
    sizes.insert(f.axis, n);
    let mut strides = [1usize; 4];
    for i in 1..4 {
        strides[i] = strides[i - 1] * sizes[i - 1];
    }
    let spatial: Vec<usize> = (0..4).filter(|&i| i != f.axis).collect();
    let base = f.chosen * strides[f.axis];
    let [sx, sy, sz] = [
        strides[spatial[0]],
        strides[spatial[1]],
        strides[spatial[2]],
    ];
    fn pick<T: Copy>(v: &[T], dims: [usize; 3], base: usize, s: [usize; 3]) -> Vec<T> {
        let mut out = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                let row = base + z * s[2] + y * s[1];
                out.extend((0..dims[0]).map(|x| v[row + x * s[0]]));
            }
        }
        out
    }
    match samples {
        Samples::U8(v) => Samples::U8(pick(&v, dims, base, [sx, sy, sz])),
        Samples::I8(v) => Samples::I8(pick(&v, dims, base, [sx, sy, sz])),
        Samples::U16(v) => Samples::U16(pick(&v, dims, base, [sx, sy, sz])),
        Samples::I16(v) => Samples::I16(pick(&v, dims, base, [sx, sy, sz])),
        Samples::U32(v) => Samples::U32(pick(&v, dims, base, [sx, sy, sz])),
        Samples::I32(v) => Samples::I32(pick(&v, dims, base, [sx, sy, sz])),
        Samples::F32(v) => Samples::F32(pick(&v, dims, base, [sx, sy, sz])),
        Samples::F64(v) => Samples::F64(pick(&v, dims, base, [sx, sy, sz])),
    }
}

/// The fourth axis of a 4-D file, and the frame along it that is read.
struct Frames {
    /// Its place among the four real axes, fastest first.
    axis: usize,
    chosen: usize,
}

/// The axis of a 4-D file that is not spatial: the one whose space direction is "none", else
/// whose kind is not a domain or space axis (list, vector, time, …), else the slowest (as a
/// NIfTI's fourth axis is time).
fn frame_axis(h: &Header, real: &[usize]) -> usize {
    let none = |a: &&usize| {
        h.space_directions
            .as_ref()
            .is_some_and(|d| d.get(**a).is_some_and(Option::is_none))
    };
    let other = |a: &&usize| {
        h.kinds.as_ref().is_some_and(|k| {
            k.get(**a)
                .is_some_and(|k| !matches!(k.as_str(), "domain" | "space" | "???" | "none"))
        })
    };
    real.iter()
        .find(none)
        .or_else(|| real.iter().find(other))
        .copied()
        .unwrap_or(real[real.len() - 1])
}

/// What a header says about the samples, whatever their encoding.
struct Described {
    ty: NrrdType,
    dims: [usize; 3],
    /// Samples stored (every frame of a 4-D file).
    count: usize,
    /// A 4-D file's frame axis and chosen frame.
    frames: Option<Frames>,
    needed: usize,
    big_endian: bool,
    encoding: Encoding,
    geometry: Geometry,
}

/// Checks the header's fields and gathers what they say of the samples, for a grid of at most
/// `limit` voxels.
fn describe(path: &Path, header: &Header, limit: usize, frame: Option<usize>) -> Result<Described> {
    let bad = |m: String| Error::format(path, m);

    let ty = header
        .ty
        .ok_or_else(|| bad("missing field \"type\"".into()))?;
    let dimension = header
        .dimension
        .ok_or_else(|| bad("missing field \"dimension\"".into()))?;
    let sizes = header
        .sizes
        .clone()
        .ok_or_else(|| bad("missing field \"sizes\"".into()))?;
    if sizes.len() != dimension {
        return Err(bad(format!(
            "\"sizes\" lists {} values for dimension {dimension}",
            sizes.len()
        )));
    }
    let encoding = header
        .encoding
        .ok_or_else(|| bad("missing field \"encoding\"".into()))?;
    // Axes of size 1 beyond the third carry nothing; a fourth real axis (time, a list of
    // gradients) is a series of volumes, one chosen with a frame; more is not a volume.
    let (axes, frames): (Vec<usize>, Option<Frames>) = if dimension <= 3 {
        ((0..dimension).collect(), None)
    } else {
        let mut keep: Vec<usize> = (0..dimension).filter(|&a| sizes[a] != 1).collect();
        match keep.len() {
            0..=3 => (keep, None),
            4 => {
                let axis = frame_axis(header, &keep);
                keep.retain(|&a| a != axis);
                let chosen = crate::io::choose_frame(path, sizes[axis], frame)?;
                (keep, Some(Frames { axis, chosen }))
            }
            _ => {
                return Err(bad(format!(
                    "dimension {dimension} with sizes {sizes:?} is not a 3-D scalar volume, nor \
                     a 4-D series of them"
                )))
            }
        }
    };
    if frames.is_none() {
        // A 3-D file is its one frame, as a NIfTI's is.
        crate::io::choose_frame(path, 1, frame)?;
    }
    let mut dims = [1usize; 3];
    for (d, &a) in axes.iter().enumerate() {
        dims[d] = sizes[a];
    }
    let count = checked_voxel_count_within(dims, limit).map_err(|e| bad(e.to_string()))?;
    // Every frame's samples are in the data; the chosen one is taken from them.
    let stored = match &frames {
        Some(f) => count.checked_mul(sizes[f.axis]),
        None => Some(count),
    }
    .filter(|&n| frames.is_none() || n <= crate::volume::MAX_VOXELS)
    .ok_or_else(|| {
        bad(format!(
            "sizes {sizes:?} hold more samples than the {} a file may",
            crate::volume::MAX_VOXELS
        ))
    })?;
    let needed = stored
        .checked_mul(ty.size())
        .ok_or_else(|| bad("declared data size overflows".into()))?;
    let big_endian = match (header.big_endian, ty.size(), encoding) {
        (Some(b), _, _) => b,
        (None, 1, _) | (None, _, Encoding::Ascii) => false,
        (None, _, _) => {
            return Err(bad(
                "missing field \"endian\", required for multi-byte types".into(),
            ))
        }
    };
    let geometry = geometry(path, header, &axes)?;
    let frames = frames.map(|f| Frames {
        axis: axes.iter().filter(|&&a| a < f.axis).count(),
        ..f
    });
    Ok(Described {
        ty,
        dims,
        count: stored,
        frames,
        needed,
        big_endian,
        encoding,
        geometry,
    })
}

/// Where the samples lie, when they are raw and can be read a box at a time (see
/// [`crate::io::layout`]); None for gzip or ASCII encoding, a line skip or 64-bit integers
/// (narrowed on reading). Errors are those [`read`] gives for the header and the data's length.
pub(crate) fn layout(path: &Path) -> Result<Option<crate::io::layout::RawLayout>> {
    let head = crate::io::read_prefix(path, MAX_HEADER as u64 + 1)?;
    let (header, data_start) = parse_header(path, &head)?;
    // A 4-D file needs its frame chosen (this errors, as `read` does); with one chosen it is
    // read whole, not a box at a time (see `crate::io::layout`).
    let d = describe(path, &header, crate::volume::MAX_BRICKED_VOXELS, None)?;
    let NrrdType::Scalar(stored) = d.ty else {
        return Ok(None);
    };
    if d.encoding != Encoding::Raw || header.line_skip != 0 {
        return Ok(None);
    }
    let (data, region) = match &header.data_file {
        None => {
            let start = data_start.ok_or_else(|| {
                Error::format(
                    path,
                    "header ends without a blank line and names no \"data file\"",
                )
            })?;
            (path.to_path_buf(), start as u64)
        }
        Some(name) => {
            let p = path.parent().unwrap_or(Path::new(".")).join(name);
            crate::io::regular(&p).map_err(|e| Error::format(path, format!("data file {e}")))?;
            (p, 0)
        }
    };
    let len = crate::io::file_len(&data)?;
    let have = len.saturating_sub(region);
    let needed = d.needed as u64;
    // As `take_raw`: a byte skip of -1 takes the last `needed` bytes; else exactly `needed`
    // bytes must follow the skip.
    let skip = match header.byte_skip {
        -1 if have < needed => return Err(data::short(&data, have as usize, d.needed)),
        -1 => have - needed,
        skip if skip as u64 > have => {
            return Err(Error::format(
                &data,
                format!("\"byte skip: {skip}\" passes the end of the data"),
            ))
        }
        skip => skip as u64,
    };
    match (have - skip).cmp(&needed) {
        std::cmp::Ordering::Equal => {}
        std::cmp::Ordering::Less => {
            return Err(data::short(&data, (have - skip) as usize, d.needed))
        }
        std::cmp::Ordering::Greater => {
            return Err(Error::format(
                &data,
                format!(
                    "holds {} bytes of data, more than the {needed} that sizes and type declare",
                    have - skip
                ),
            ))
        }
    }
    Ok(Some(crate::io::layout::RawLayout {
        path: path.to_path_buf(),
        data,
        start: region + skip,
        dims: d.dims,
        stored,
        big_endian: d.big_endian,
        scaling: None,
        geometry: d.geometry,
    }))
}

fn finish(path: &Path, dims: [usize; 3], samples: Samples, geometry: Geometry) -> Result<Volume> {
    Volume::new(dims, samples, geometry).map_err(|e| Error::format(path, e.to_string()))
}

/// Splits the header into fields; returns the offset just after the blank line, if any.
///
/// Long (about 160 lines) on purpose: one match arm per NRRD field, as teem's field table is
/// one list; splitting it would scatter that table.
fn parse_header(path: &Path, bytes: &[u8]) -> Result<(Header, Option<usize>)> {
    let bad = |m: String| Error::format(path, m);
    let (lines, data_start) = header_lines(path, bytes)?;
    let mut h = Header::default();
    for (i, line) in lines.iter().enumerate().skip(1) {
        if line.starts_with('#') {
            continue;
        }
        if line.contains(":=") && !line.contains(": ") {
            continue; // key/value pair: not ours to interpret
        }
        let (key, value) = line.split_once(": ").ok_or_else(|| {
            bad(format!(
                "header line {} {line:?} is not \"field: value\"",
                i + 1
            ))
        })?;
        let value = value.trim();
        let field = |m: &str| bad(format!("field \"{key}\": {m} (got {value:?})"));
        let key = key.trim().to_ascii_lowercase();
        if !layout_field(&mut h, &key, value, &field)? {
            geometry_field(&mut h, &key, value, &field)?;
        }
    }
    Ok((h, data_start))
}

/// The header's lines, up to the empty line that ends it (where the data start, when attached),
/// with the magic line checked.
fn header_lines(path: &Path, bytes: &[u8]) -> Result<(Vec<String>, Option<usize>)> {
    let bad = |m: String| Error::format(path, m);
    let mut pos = 0;
    let mut lines = Vec::new();
    let mut data_start = None;
    while pos < bytes.len() {
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |e| pos + e);
        let raw = &bytes[pos..end];
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        pos = (end + 1).min(bytes.len());
        if raw.is_empty() {
            if lines.is_empty() {
                return Err(bad("empty first line: not a NRRD file".into()));
            }
            data_start = Some(pos);
            break;
        }
        if pos > MAX_HEADER {
            return Err(bad(format!("header longer than {MAX_HEADER} bytes")));
        }
        let line = std::str::from_utf8(raw)
            .map_err(|_| bad(format!("header line {} is not text", lines.len() + 1)))?;
        lines.push(line.to_string());
    }
    let magic = lines.first().map(String::as_str).unwrap_or("");
    match magic.strip_prefix("NRRD000") {
        Some("1" | "2" | "3" | "4" | "5") => {}
        _ => {
            return Err(bad(format!(
                "magic line {magic:?} is not NRRD0001 to NRRD0005"
            )))
        }
    }
    Ok((lines, data_start))
}

/// Sets a field of how the samples are laid out (type, sizes, encoding, byte order, where the
/// data are); false when `key` is none of those.
fn layout_field(
    h: &mut Header,
    key: &str,
    value: &str,
    field: &dyn Fn(&str) -> Error,
) -> Result<bool> {
    match key {
        "type" => {
            h.ty = Some(parse_type(&value.to_ascii_lowercase()).ok_or_else(|| {
                if value == "block" {
                    field("type \"block\" is not a scalar type")
                } else {
                    field("unknown type")
                }
            })?)
        }
        "dimension" => {
            let d: usize = value.parse().map_err(|_| field("not a whole number"))?;
            if d == 0 || d > 16 {
                return Err(field("must be 1 to 16"));
            }
            h.dimension = Some(d);
        }
        "sizes" => {
            h.sizes = Some(
                value
                    .split_whitespace()
                    .map(|s| s.parse::<usize>().ok().filter(|&n| n > 0))
                    .collect::<Option<Vec<_>>>()
                    .ok_or_else(|| field("sizes must be positive whole numbers"))?,
            )
        }
        "encoding" => {
            h.encoding =
                Some(match value.to_ascii_lowercase().as_str() {
                    "raw" => Encoding::Raw,
                    "gzip" | "gz" => Encoding::Gzip,
                    "ascii" | "text" | "txt" => Encoding::Ascii,
                    "bzip2" | "bz2" => return Err(field(
                        "bzip2 is not read (as ITK's NRRD reader does not): re-encode it as gzip \
                         (unu save -e gzip, or pynrrd with compression gzip)",
                    )),
                    "hex" | "zrl" => {
                        return Err(field("unsupported encoding (use raw, gzip or ascii)"))
                    }
                    _ => return Err(field("unknown encoding")),
                })
        }
        "endian" => {
            h.big_endian = Some(match value {
                "little" => false,
                "big" => true,
                _ => return Err(field("must be little or big")),
            })
        }
        "data file" | "datafile" => {
            if value.starts_with("LIST") || value.contains('%') {
                return Err(field(
                    "multi-file data (LIST or a name pattern) is not supported",
                ));
            }
            h.data_file = Some(value.to_string());
        }
        "line skip" | "lineskip" => {
            h.line_skip = value.parse().map_err(|_| field("not a whole number"))?
        }
        "byte skip" | "byteskip" => {
            h.byte_skip = value
                .parse()
                .ok()
                .filter(|&b: &i64| b >= -1)
                .ok_or_else(|| field("must be -1 or a whole number"))?
        }
        _ => return Ok(false),
    }
    Ok(true)
}

/// Sets a field of where the samples sit (spacings, axis extents, centering, space, directions,
/// origin); others (kinds, units, labels, content, measurement frame, …) are ignored.
fn geometry_field(
    h: &mut Header,
    key: &str,
    value: &str,
    field: &dyn Fn(&str) -> Error,
) -> Result<()> {
    match key {
        "spacings" => {
            h.spacings = Some(
                value
                    .split_whitespace()
                    .map(parse_f64)
                    .collect::<Option<Vec<_>>>()
                    .ok_or_else(|| field("not numbers"))?,
            )
        }
        "axis mins" | "axismins" | "axis maxs" | "axismaxs" => {
            let v = value
                .split_whitespace()
                .map(parse_f64)
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| field("not numbers"))?;
            if key.to_ascii_lowercase().contains("min") {
                h.axis_mins = Some(v);
            } else {
                h.axis_maxs = Some(v);
            }
        }
        "centers" | "centerings" => {
            h.node_centered = Some(value.split_whitespace().map(|c| c == "node").collect())
        }
        "space directions" => {
            h.space_directions = Some(
                value
                    .split_whitespace()
                    .map(|t| {
                        if t == "none" {
                            Ok(None)
                        } else {
                            parse_vector(t).map(Some).ok_or(())
                        }
                    })
                    .collect::<std::result::Result<Vec<_>, ()>>()
                    .map_err(|_| field("expected vectors like (1,0,0) or none"))?,
            )
        }
        "space origin" => {
            h.space_origin =
                Some(parse_vector(value).ok_or_else(|| field("expected a vector like (0,0,0)"))?)
        }
        "space" => {
            h.space_dimension = Some(space_dimension(value).ok_or_else(|| field("unknown space"))?);
            h.space = Some(value.to_string());
        }
        "space dimension" => {
            h.space_dimension = Some(
                value
                    .parse()
                    .ok()
                    .filter(|d| (1..=16).contains(d))
                    .ok_or_else(|| field("not a whole number from 1 to 16"))?,
            )
        }
        "kinds" => h.kinds = Some(value.split_whitespace().map(str::to_string).collect()),
        _ => {} // units, labels, content, measurement frame, …
    }
    Ok(())
}

fn space_dimension(space: &str) -> Option<usize> {
    crate::volume::space_dimension(space)
}

fn parse_f64(s: &str) -> Option<f64> {
    match s.to_ascii_lowercase().as_str() {
        "nan" => Some(f64::NAN),
        t => t.parse().ok(),
    }
}

fn parse_vector(s: &str) -> Option<Vec<f64>> {
    let inner = s.trim().strip_prefix('(')?.strip_suffix(')')?;
    let v = inner
        .split(',')
        .map(|c| c.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<Vec<f64>>>()?;
    (!v.is_empty()).then_some(v)
}

/// Spacing and orientation of the kept axes from `space directions`, else `spacings`, else 1.
fn geometry(path: &Path, h: &Header, axes: &[usize]) -> Result<Geometry> {
    let bad = |m: String| Error::format(path, m);
    let dimension = h.dimension.unwrap_or(axes.len());
    let mut g = Geometry {
        space: h.space.clone(),
        ..Geometry::default()
    };
    if let Some(dirs) = &h.space_directions {
        if dirs.len() != dimension {
            return Err(bad(format!(
                "\"space directions\" lists {} entries for dimension {dimension}",
                dirs.len()
            )));
        }
        let sd = h.space_dimension.unwrap_or(3);
        for (d, &a) in axes.iter().enumerate() {
            let Some(v) = &dirs[a] else {
                return Err(bad(format!(
                    "spatial axis {a} has space direction \"none\""
                )));
            };
            if v.len() != sd {
                return Err(bad(format!(
                    "space direction of axis {a} has {} components, the space has {sd}",
                    v.len()
                )));
            }
            let mut v3 = [0.0; 3];
            for (i, x) in v.iter().take(3).enumerate() {
                v3[i] = *x;
            }
            let len = (v3[0] * v3[0] + v3[1] * v3[1] + v3[2] * v3[2]).sqrt();
            if !(len > 0.0 && len.is_finite()) {
                return Err(bad(format!("space direction of axis {a} has no length")));
            }
            g.spacing[d] = len;
            g.axes[d] = v3.map(|x| x / len);
        }
    } else if let Some(sp) = &h.spacings {
        if sp.len() != dimension {
            return Err(bad(format!(
                "\"spacings\" lists {} values for dimension {dimension}",
                sp.len()
            )));
        }
        for (d, &a) in axes.iter().enumerate() {
            let s = sp[a];
            if s.is_nan() {
                continue; // unknown: 1
            }
            if !(s.is_finite() && s != 0.0) {
                return Err(bad(format!("spacing {s} of axis {a} is not usable")));
            }
            // A negative spacing flips the axis.
            g.spacing[d] = s.abs();
            if s < 0.0 {
                g.axes[d] = g.axes[d].map(|x| -x);
            }
        }
    }
    if let Some(o) = &h.space_origin {
        for (i, x) in o.iter().take(3).enumerate() {
            g.origin[i] = *x;
        }
    } else if h.space_directions.is_none() {
        for (d, &a) in axes.iter().enumerate() {
            g.origin[d] = axis_origin(h, a).unwrap_or(0.0);
        }
    }
    Ok(g)
}

/// Where the first sample of axis `a` lies from its `axis mins`, as teem's `nrrdOriginCalculate`
/// gives it and ITK reads it: the min for node-centred samples, half a spacing past it for
/// cell-centred ones (the default), the spacing from `spacings` or else from `axis maxs`.
fn axis_origin(h: &Header, a: usize) -> Option<f64> {
    let get = |v: &Option<Vec<f64>>| v.as_ref()?.get(a).copied().filter(|x| x.is_finite());
    let min = get(&h.axis_mins)?;
    let node = h
        .node_centered
        .as_ref()
        .and_then(|c| c.get(a).copied())
        .unwrap_or(false);
    if node {
        return Some(min);
    }
    let size = h.sizes.as_ref()?.get(a).copied()? as f64;
    let spacing = get(&h.spacings).or_else(|| Some((get(&h.axis_maxs)? - min) / size))?;
    Some(min + spacing / 2.0)
}
