//! MetaImage (`.mha` with the data inside, `.mhd` with a detached data file), the format of ITK
//! and 3D Slicer: `ElementType`, `DimSize`, `ElementSpacing`, `Offset`, `TransformMatrix`,
//! `ElementDataFile` (`LOCAL` or a file beside the header), `CompressedData` (zlib),
//! `BinaryDataByteOrderMSB`, `HeaderSize`. ITK's world frame is left-posterior-superior.
//!
//! `TransformMatrix` lists the world direction of each index axis in turn (the first three
//! numbers are the direction of increasing i), as ITK's MetaImageIO reads and writes it.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use super::{Codec, ReadOptions};
use crate::error::{Error, Result};
use crate::files::Payload;
use crate::volume::{
    checked_voxel_count_within, Geometry, Samples, ScalarType, Volume, MAX_VOXELS,
};

/// ITK's world frame, the one MetaImage geometry is written in.
pub const SPACE: &str = "left-posterior-superior";

/// A header is text; one larger than this without `ElementDataFile` is not a MetaImage.
const MAX_HEADER: usize = 1 << 16;

fn element_type(name: &str) -> Option<ScalarType> {
    Some(match name {
        "MET_UCHAR" => ScalarType::U8,
        "MET_CHAR" => ScalarType::I8,
        "MET_USHORT" => ScalarType::U16,
        "MET_SHORT" => ScalarType::I16,
        "MET_UINT" | "MET_ULONG" => ScalarType::U32,
        "MET_INT" | "MET_LONG" => ScalarType::I32,
        "MET_FLOAT" => ScalarType::F32,
        "MET_DOUBLE" => ScalarType::F64,
        _ => return None,
    })
}

fn element_type_name(t: ScalarType) -> &'static str {
    match t {
        ScalarType::U8 => "MET_UCHAR",
        ScalarType::I8 => "MET_CHAR",
        ScalarType::U16 => "MET_USHORT",
        ScalarType::I16 => "MET_SHORT",
        ScalarType::U32 => "MET_UINT",
        ScalarType::I32 => "MET_INT",
        ScalarType::F32 => "MET_FLOAT",
        ScalarType::F64 => "MET_DOUBLE",
    }
}

/// Reads a MetaImage file.
pub fn read(path: &Path, options: &ReadOptions) -> Result<Volume> {
    // A header the reader refuses (sizes past the limit, say) is refused before the data is
    // read.
    let head = super::read_prefix(path, 2 * MAX_HEADER as u64)?;
    if let Ok((fields, _)) = parse_header(path, &head) {
        describe(path, &fields, options, MAX_VOXELS)?;
    }
    let bytes = super::read_file(path)?;
    read_bytes(path, &bytes, options)
}

/// Reads a MetaImage held in memory; `path` names it in errors and locates a detached data file.
pub fn read_bytes(path: &Path, bytes: &[u8], options: &ReadOptions) -> Result<Volume> {
    let bad = |m: String| Error::format(path, m);
    let (fields, data_start) = parse_header(path, bytes)?;
    let Meta {
        dims,
        ty,
        big_endian,
        geometry,
        frame,
        frames,
        needed,
        frame_bytes,
        compressed,
        data_file,
        header_size,
        compressed_size,
    } = describe(path, &fields, options, MAX_VOXELS)?;
    let (data_path, data): (PathBuf, std::borrow::Cow<[u8]>) = match data_file {
        None => (path.to_path_buf(), bytes[data_start..].into()),
        Some(p) => {
            let d = super::read_file(&p)?;
            (p, d.into())
        }
    };
    // The chosen frame starts `start` bytes into `data` (after HeaderSize, or inflated).
    let (data, start): (std::borrow::Cow<[u8]>, usize) = if compressed {
        if let Some(Ok(n)) = compressed_size.as_deref().map(str::parse::<usize>) {
            if n > data.len() {
                return Err(Error::format(
                    &data_path,
                    format!(
                        "truncated: CompressedDataSize is {n} bytes, {} are present",
                        data.len()
                    ),
                ));
            }
        }
        let inflated = if frame + 1 == frames {
            super::inflate_exact(&data_path, &data, needed, Codec::Zlib)?
        } else {
            super::inflate_exact_or_more(&data_path, &data, needed, Codec::Zlib)?
        };
        (inflated.into(), 0)
    } else {
        let skip = skip(path, header_size.as_deref(), data.len() as u64, needed)? as usize;
        if data.len() < skip.saturating_add(needed) {
            return Err(super::truncated(
                &data_path,
                data.len().saturating_sub(skip),
                dims,
                ty,
                frame,
                needed,
            ));
        }
        (data, skip)
    };
    let frame_data = &data[start + needed - frame_bytes..start + needed];
    let samples = Samples::from_bytes(ty, frame_data, big_endian)
        .map_err(|e| Error::format(path, e.to_string()))?;
    Volume::new(dims, samples, geometry).map_err(|e| bad(e.to_string()))
}

/// What a header says about the samples and where they lie.
struct Meta {
    dims: [usize; 3],
    ty: ScalarType,
    big_endian: bool,
    geometry: Geometry,
    frame: usize,
    frames: usize,
    needed: usize,
    frame_bytes: usize,
    compressed: bool,
    /// The detached data file; None for `LOCAL` (after the header).
    data_file: Option<PathBuf>,
    header_size: Option<String>,
    compressed_size: Option<String>,
}

/// A header's fields, looked up by key as MetaIO does (case-insensitively), with the errors
/// naming the file.
struct Fields<'a> {
    path: &'a Path,
    fields: &'a [(String, String)],
}

impl<'a> Fields<'a> {
    fn bad(&self, message: String) -> Error {
        Error::format(self.path, message)
    }

    fn get(&self, key: &str) -> Option<&'a str> {
        self.fields
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(key))
            .map(|(_, v)| v.as_str())
    }

    /// `n` finite numbers, or None where the key is absent.
    fn numbers(&self, key: &str, n: usize) -> Result<Option<Vec<f64>>> {
        let Some(v) = self.get(key) else {
            return Ok(None);
        };
        let parsed: Option<Vec<f64>> = v.split_whitespace().map(|t| t.parse().ok()).collect();
        match parsed {
            Some(p) if p.len() == n && p.iter().all(|x| x.is_finite()) => Ok(Some(p)),
            _ => Err(self.bad(format!("{key} = {v:?}: expected {n} finite numbers"))),
        }
    }

    /// True or False (absent: false).
    fn flag(&self, key: &str) -> Result<bool> {
        match self.get(key) {
            None => Ok(false),
            Some(v) if v.eq_ignore_ascii_case("true") => Ok(true),
            Some(v) if v.eq_ignore_ascii_case("false") => Ok(false),
            Some(v) => Err(self.bad(format!("{key} = {v:?}: expected True or False"))),
        }
    }

    /// The first of `keys` present, as `n` numbers.
    fn first_numbers(&self, keys: [&str; 3], n: usize) -> Result<Option<Vec<f64>>> {
        keys.into_iter()
            .find(|k| self.get(k).is_some())
            .map(|k| self.numbers(k, n))
            .transpose()
            .map(Option::flatten)
    }

    /// NDims and DimSize: the axes and their sizes.
    fn sizes(&self) -> Result<(usize, Vec<usize>)> {
        if let Some(t) = self.get("ObjectType") {
            if !t.eq_ignore_ascii_case("Image") {
                return Err(self.bad(format!("ObjectType = {t}: only Image is read")));
            }
        }
        let ndims: usize = match self.get("NDims").map(str::parse) {
            Some(Ok(n)) if (1..=4).contains(&n) => n,
            Some(_) => return Err(self.bad("NDims must be 1, 2, 3 or 4".into())),
            None => return Err(self.bad("NDims is missing".into())),
        };
        let sizes: Vec<usize> = match self.get("DimSize") {
            Some(v) => v
                .split_whitespace()
                .map(|t| t.parse::<usize>().ok().filter(|&n| n > 0))
                .collect::<Option<Vec<_>>>()
                .filter(|s| s.len() == ndims)
                .ok_or_else(|| {
                    self.bad(format!(
                        "DimSize = {v:?}: expected {ndims} positive integers"
                    ))
                })?,
            None => return Err(self.bad("DimSize is missing".into())),
        };
        Ok((ndims, sizes))
    }

    /// The sample type, whether it is big-endian, and whether the data are compressed.
    fn samples(&self) -> Result<(ScalarType, bool, bool)> {
        let channels = self.get("ElementNumberOfChannels").unwrap_or("1");
        if channels.trim() != "1" {
            return Err(self.bad(format!(
                "ElementNumberOfChannels = {channels}: only scalar images are read"
            )));
        }
        let ty_name = self
            .get("ElementType")
            .ok_or_else(|| self.bad("ElementType is missing".into()))?;
        let ty = element_type(ty_name).ok_or_else(|| {
            self.bad(format!(
                "ElementType {ty_name} is not supported (use MET_UCHAR … MET_INT, MET_FLOAT or MET_DOUBLE)"
            ))
        })?;
        let big_endian =
            self.flag("BinaryDataByteOrderMSB")? || self.flag("ElementByteOrderMSB")?;
        if self.get("BinaryData").is_some() && !self.flag("BinaryData")? {
            return Err(self.bad("BinaryData = False (ASCII data) is not supported".into()));
        }
        Ok((ty, big_endian, self.flag("CompressedData")?))
    }

    /// Spacing, origin and axes of a grid of `ndims` axes (origin and axes only of 3 or more).
    fn geometry(&self, ndims: usize) -> Result<Geometry> {
        let mut geometry = Geometry::default();
        let spacing = match self.numbers("ElementSpacing", ndims)? {
            Some(s) => Some(s),
            None => self.numbers("ElementSize", ndims)?,
        };
        if let Some(s) = spacing {
            for (axis, &v) in s.iter().take(3).enumerate() {
                if v <= 0.0 {
                    return Err(self.bad(format!("ElementSpacing {v} is not positive")));
                }
                geometry.spacing[axis] = v;
            }
        }
        let offset = self.first_numbers(["Offset", "Position", "Origin"], ndims)?;
        let matrix = self.first_numbers(
            ["TransformMatrix", "Rotation", "Orientation"],
            ndims * ndims,
        )?;
        if ndims < 3 {
            return Ok(geometry);
        }
        if let Some(o) = offset {
            geometry.origin = [o[0], o[1], o[2]];
        }
        if let Some(m) = matrix {
            for axis in 0..3 {
                let col = [m[axis * ndims], m[axis * ndims + 1], m[axis * ndims + 2]];
                // Scaled first, so a column of 1e300s has a length, not an overflow.
                let scale = col.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                let len = scale
                    * col
                        .iter()
                        .map(|x| (x / scale) * (x / scale))
                        .sum::<f64>()
                        .sqrt();
                if !len.is_finite() || len <= 0.0 {
                    return Err(self.bad(format!("TransformMatrix axis {axis} has no length")));
                }
                geometry.axes[axis] = col.map(|x| x / len);
            }
        }
        geometry.space = Some(SPACE.into());
        Ok(geometry)
    }

    /// The detached data file; None for `LOCAL`.
    fn data_file(&self) -> Result<Option<PathBuf>> {
        let data_file = self
            .get("ElementDataFile")
            .ok_or_else(|| self.bad("ElementDataFile is missing".into()))?;
        if data_file == "LOCAL" {
            Ok(None)
        } else if data_file.eq_ignore_ascii_case("LIST") || data_file.contains('%') {
            Err(self.bad(format!(
                "ElementDataFile = {data_file}: slice lists and file patterns are not supported"
            )))
        } else {
            Ok(Some(
                self.path.parent().unwrap_or(Path::new(".")).join(data_file),
            ))
        }
    }
}

/// Checks the header's fields and gathers what they say of the samples, for a grid of at most
/// `limit` voxels: one lookup per key, in the order MetaIO reads them.
fn describe(
    path: &Path,
    fields: &[(String, String)],
    options: &ReadOptions,
    limit: usize,
) -> Result<Meta> {
    let fields = Fields { path, fields };
    let (ndims, sizes) = fields.sizes()?;
    let (ty, big_endian, compressed) = fields.samples()?;
    let mut dims = [1usize; 3];
    dims[..ndims.min(3)].copy_from_slice(&sizes[..ndims.min(3)]);
    let frames = if ndims == 4 { sizes[3] } else { 1 };
    let frame = super::choose_frame(path, frames, options.frame)?;
    let count = checked_voxel_count_within(dims, limit).map_err(|e| fields.bad(e.to_string()))?;
    let (frame_bytes, needed) = super::frame_extent(path, count, ty.size(), frame)?;
    let geometry = fields.geometry(ndims)?;
    Ok(Meta {
        dims,
        ty,
        big_endian,
        geometry,
        frame,
        frames,
        needed,
        frame_bytes,
        compressed,
        data_file: fields.data_file()?,
        header_size: fields.get("HeaderSize").map(str::to_string),
        compressed_size: fields.get("CompressedDataSize").map(str::to_string),
    })
}

/// The bytes before the frames in a data region of `len` bytes: `HeaderSize` (-1: all but the
/// last `needed`).
fn skip(path: &Path, header_size: Option<&str>, len: u64, needed: usize) -> Result<u64> {
    match header_size.map(str::parse::<i64>) {
        None => Ok(0),
        Some(Ok(-1)) => Ok(len.saturating_sub(needed as u64)),
        Some(Ok(n)) if n >= 0 => Ok(n as u64),
        Some(_) => Err(Error::format(path, "HeaderSize must be -1 or a byte count")),
    }
}

/// Where the chosen frame's samples lie, when they are uncompressed and can be read a box at a
/// time (see [`crate::io::layout`]); None for `CompressedData = True`. Errors are those [`read`]
/// gives for the header and the data's length.
pub(crate) fn layout(
    path: &Path,
    options: &ReadOptions,
) -> Result<Option<crate::io::layout::RawLayout>> {
    // The header ends within MAX_HEADER bytes or is refused; a longer prefix makes sure its
    // last line is whole.
    let head = super::read_prefix(path, 2 * MAX_HEADER as u64)?;
    let (fields, data_start) = parse_header(path, &head)?;
    if data_start == head.len() && super::file_len(path)? > head.len() as u64 {
        // The prefix may have cut the last header line: the whole-file reader decides.
        return Ok(None);
    }
    let meta = describe(path, &fields, options, crate::volume::MAX_BRICKED_VOXELS)?;
    if meta.compressed {
        return Ok(None);
    }
    let (data, region) = match meta.data_file {
        None => (path.to_path_buf(), data_start as u64),
        Some(p) => {
            super::regular(&p)?;
            (p, 0)
        }
    };
    let len = super::file_len(&data)?.saturating_sub(region);
    let skip = skip(path, meta.header_size.as_deref(), len, meta.needed)?;
    if len < skip.saturating_add(meta.needed as u64) {
        return Err(super::truncated(
            &data,
            len.saturating_sub(skip) as usize,
            meta.dims,
            meta.ty,
            meta.frame,
            meta.needed,
        ));
    }
    Ok(Some(crate::io::layout::RawLayout {
        path: path.to_path_buf(),
        data,
        start: region + skip + (meta.needed - meta.frame_bytes) as u64,
        dims: meta.dims,
        stored: meta.ty,
        big_endian: meta.big_endian,
        scaling: None,
        geometry: meta.geometry,
    }))
}

/// Splits the header into `key = value` fields up to `ElementDataFile`, returning them and where
/// the data begins.
fn parse_header(path: &Path, bytes: &[u8]) -> Result<(Vec<(String, String)>, usize)> {
    let bad = |m: &str| Error::format(path, m.to_string());
    let mut fields = Vec::new();
    let mut at = 0;
    while at < bytes.len() {
        if at > MAX_HEADER {
            return Err(bad(
                "no ElementDataFile in the first 64 KiB: not a MetaImage",
            ));
        }
        let end = bytes[at..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |p| at + p);
        let line = std::str::from_utf8(&bytes[at..end])
            .map_err(|_| bad("header is not text: not a MetaImage"))?
            .trim_end_matches('\r');
        at = (end + 1).min(bytes.len());
        if line.trim().is_empty() {
            continue;
        }
        let (key, value) = line.split_once('=').ok_or_else(|| {
            Error::format(path, format!("header line {line:?} is not KEY = VALUE"))
        })?;
        let (key, value) = (key.trim().to_string(), value.trim().to_string());
        let last = key.eq_ignore_ascii_case("ElementDataFile");
        fields.push((key, value));
        if last {
            return Ok((fields, at));
        }
    }
    Err(bad("ElementDataFile is missing: not a MetaImage header"))
}

/// The `i`-th name a data file of an `.mhd` header at `path` may take: `<stem>.raw` (or
/// `<stem>.zraw` compressed), then `<stem>.1.raw`, `<stem>.2.raw`, …: the first free one is
/// taken, so replacing a pair never replaces a data file. None for `.mha` (data inside).
pub fn data_file(path: &Path, compress: bool, i: usize) -> Option<PathBuf> {
    let detached = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mhd"));
    detached.then(|| {
        let stem = path.file_stem().unwrap_or_default().to_string_lossy();
        let ext = if compress { "zraw" } else { "raw" };
        let name = match i {
            0 => format!("{stem}.{ext}"),
            _ => format!("{stem}.{i}.{ext}"),
        };
        path.parent().unwrap_or(Path::new("")).join(name)
    })
}

/// The data file that the `.mhd` header now at `path` names, where it is one of the names
/// [`data_file`] gives (so one this writer, or ITK, made for that header): what replacing the
/// pair removes. A data file of another name (another volume's, a user's) is never removed.
pub fn replaced_data_file(path: &Path) -> Option<PathBuf> {
    data_file(path, false, 0)?;
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .ok()?
        .take(MAX_HEADER as u64 + 4096)
        .read_to_end(&mut bytes)
        .ok()?;
    let (fields, _) = parse_header(path, &bytes).ok()?;
    let (_, named) = fields.last()?;
    let stem = path.file_stem()?.to_string_lossy().into_owned();
    let ours = ["raw", "zraw"].iter().any(|ext| {
        named
            .strip_prefix(&format!("{stem}."))
            .and_then(|rest| {
                rest.strip_suffix(&format!(".{ext}"))
                    .or((rest == *ext).then_some(""))
            })
            .is_some_and(|n| {
                n.is_empty() || (n.bytes().all(|b| b.is_ascii_digit()) && !n.starts_with('0'))
            })
    });
    ours.then(|| path.parent().unwrap_or(Path::new("")).join(named))
}

/// Writes a volume as MetaImage in ITK's frame: `.mha` with the data inside, `.mhd` with the data
/// in a `.raw` (or, compressed, `.zraw`) file beside it ([`data_file`]). Both are published
/// atomically: at every instant the header names a whole data file, the old one or the new.
pub fn write(path: &Path, volume: &Volume, compress: bool) -> Result<()> {
    super::check_writable(path, volume.dims(), volume.len(), &volume.geometry)?;
    let data = volume.samples().to_bytes(false);
    write_payload(
        path,
        volume.dims(),
        &volume.geometry,
        volume.samples().scalar_type(),
        &Payload::Bytes(&data),
        compress,
    )
}

/// As [`write`], for `dims` samples of type `ty` (little-endian) in `payload` (the caller has
/// checked its length). Compressed data from a file is compressed into an unnamed temporary
/// file first, for `CompressedDataSize`.
pub(crate) fn write_payload(
    path: &Path,
    dims: [usize; 3],
    geometry: &Geometry,
    ty: ScalarType,
    payload: &Payload,
    compress: bool,
) -> Result<()> {
    let zlib = |out: &mut dyn Write| -> std::io::Result<()> {
        let mut enc = flate2::write::ZlibEncoder::new(out, flate2::Compression::new(6));
        payload.copy_to(&mut enc)?;
        enc.finish().map(drop)
    };
    let (compressed_bytes, compressed_file);
    let data = match (compress, payload) {
        (false, _) => Payload::Bytes(&[]),
        (true, Payload::Bytes(_)) => {
            let mut v = Vec::new();
            zlib(&mut v).map_err(|e| Error::io(path, e))?;
            compressed_bytes = v;
            Payload::Bytes(&compressed_bytes)
        }
        (true, Payload::File(..)) => {
            let (dir, _) = crate::files::split(path)?;
            let mut file = tempfile::tempfile_in(dir).map_err(|e| Error::io(path, e))?;
            {
                let mut out = std::io::BufWriter::new(&mut file);
                zlib(&mut out).map_err(|e| Error::io(path, e))?;
                out.flush().map_err(|e| Error::io(path, e))?;
            }
            let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
            compressed_file = file;
            Payload::File(&compressed_file, len)
        }
    };
    let data = if compress { &data } else { payload };
    let header = |data_name: &str| {
        metaimage_header(geometry, dims, ty, compress.then(|| data.len()), data_name)
    };
    if data_file(path, compress, 0).is_some() {
        let pair = crate::files::Pair {
            header: path,
            data_names: &|i| data_file(path, compress, i).expect("an .mhd path"),
            header_bytes: &|name| header(name).into_bytes(),
            replaced: &|| replaced_data_file(path),
        };
        crate::files::publish_pair(&pair, data)
    } else {
        let header = header("LOCAL");
        super::write_atomic(path, |out| {
            out.write_all(header.as_bytes())?;
            data.copy_to(out)
        })
    }
}

/// A MetaImage header for the samples, naming `data_name` as their file (`LOCAL`: after it).
fn metaimage_header(
    geometry: &Geometry,
    dims: [usize; 3],
    ty: ScalarType,
    compressed: Option<u64>,
    data_name: &str,
) -> String {
    let g = super::geometry_in(geometry, SPACE);
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let matrix: Vec<f64> = g.axes.iter().flatten().copied().collect();
    let mut header = String::new();
    header += "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n";
    header += &format!(
        "CompressedData = {}\n",
        if compressed.is_some() {
            "True"
        } else {
            "False"
        }
    );
    if let Some(size) = compressed {
        header += &format!("CompressedDataSize = {size}\n");
    }
    header += &format!("TransformMatrix = {}\n", list(&matrix));
    header += &format!("Offset = {}\n", list(&g.origin));
    header += "CenterOfRotation = 0 0 0\n";
    header += &format!("ElementSpacing = {}\n", list(&g.spacing));
    header += &format!("DimSize = {} {} {}\n", dims[0], dims[1], dims[2]);
    header += &format!("ElementType = {}\n", element_type_name(ty));
    header += &format!("ElementDataFile = {data_name}\n");
    header
}
