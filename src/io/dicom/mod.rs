//! DICOM series: a directory of slices (single-frame files, or the frames of enhanced
//! multi-frame files), parsed with dicom-rs (`dicom-object`).
//!
//! A directory scan keeps the image slices only: objects without an image (structured reports,
//! RT objects, presentation states: no Rows), images without a position (secondary captures),
//! localizers (scouts: ImageType LOCALIZER, or a minority of a series at another orientation),
//! Siemens MOSAIC images, multi-frame images without functional groups and colour images are
//! skipped and counted by kind, so a study export that holds them beside its CT reads as the
//! CT. A file that cannot be read (truncated, corrupt, an unsupported syntax) is set aside with
//! the series its bytes name, and fails only that series' read. One series is read: chosen by
//! SeriesInstanceUID, or the only one, or the only one of more than one slice (a slice: a file,
//! or a frame of an enhanced multi-frame file, placed by its functional groups); its slices are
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
mod frames;
mod header;
mod lengths;
mod pixels;
mod scan;
mod un;

use header::*;
use lengths::{check_lengths, meta_group, top_level_text, DEFLATED};
use pixels::{read_pixels, rescale};
pub use scan::files;
use scan::*;
use un::resolve_un;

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
    /// Its first slice is MONOCHROME1 (the lowest value white), which is read inverted within
    /// BitsStored, as ITK reads it.
    pub inverted: bool,
}

/// What one slice's header says; the pixel data is read once the series is chosen. A slice is
/// a file, or one frame of an enhanced multi-frame file.
#[derive(Clone)]
struct Slice {
    path: PathBuf,
    /// The frame of an enhanced multi-frame file (from 0), placed by its functional groups.
    frame: Option<usize>,
    /// How many frames its file holds (1 for a single-frame file).
    frames: usize,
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
    /// MONOCHROME1: the lowest stored value is white. Read inverted within BitsStored, as ITK
    /// reads it, so that density rises with the value as vicinity shading needs.
    inverted: bool,
    slope: f64,
    intercept: f64,
    /// SpacingBetweenSlices: a single slice's z spacing, as ITK reads it.
    spacing_between: Option<f64>,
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

    /// Its file's name, and the frame of a multi-frame file (counting from 1, as DICOM does).
    fn label(&self) -> String {
        match self.frame {
            Some(i) => format!("{} frame {}", name(&self.path), i + 1),
            None => name(&self.path),
        }
    }

    /// An error about this slice: naming its file, and its frame where it is one.
    fn error(&self, message: impl Into<String>) -> Error {
        let message = message.into();
        match self.frame {
            Some(i) => Error::format(&self.path, format!("frame {}: {message}", i + 1)),
            None => Error::format(&self.path, message),
        }
    }
}

/// What a DICOM file of a directory holds.
enum Found {
    /// Its image, or the frames of an enhanced multi-frame image.
    Slices(Vec<Slice>),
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
    /// DICOM files that could not be read (truncated, corrupt, in a transfer syntax we do not
    /// read, not readable at all), in path order: each fails its own series' read only.
    pub unreadable: Vec<Unreadable>,
}

/// A file of a folder that could not be read as a slice.
#[derive(Debug)]
pub struct Unreadable {
    pub path: PathBuf,
    /// The SeriesInstanceUID its bytes name, where they show one: reading that series fails
    /// with [`Unreadable::error`]; a file that names none is skipped whatever is read.
    pub series: Option<String>,
    /// Why it could not be read (naming the file).
    pub error: Error,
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
                inverted: slices[0].inverted,
            })
            .collect()
    }

    /// Reads one series: the only one, or the one whose SeriesInstanceUID is `series`. A file of
    /// that series that could not be read fails it; other unreadable files are skipped.
    pub fn read(self, series: Option<&str>) -> Result<(Volume, SeriesSummary)> {
        // Files whose series could not be told were skipped: where the series then fails its
        // checks (a gap where one was), the error names them.
        let untold: Vec<String> = (self.unreadable.iter())
            .filter(|u| u.series.is_none())
            .map(|u| name(&u.path))
            .collect();
        self.read_series(series).map_err(|e| match e {
            Error::Format { path, message } if !untold.is_empty() => Error::Format {
                path,
                message: format!(
                    "{message} ({} unreadable file{} whose series could not be told {} skipped: {})",
                    untold.len(),
                    if untold.len() == 1 { "" } else { "s" },
                    if untold.len() == 1 { "was" } else { "were" },
                    untold.join(", ")
                ),
            },
            e => e,
        })
    }

    /// [`Directory::read`], its errors as they are.
    ///
    /// Long (about 140 lines) on purpose: it is the series' consistency checks in the order they
    /// depend on each other (choice, unreadable files, sizes, orientation, order along the
    /// normal, spacing, tilt, pixels), each naming the offending file; split up, each piece would
    /// need all of them.
    fn read_series(self, series: Option<&str>) -> Result<(Volume, SeriesSummary)> {
        let dir = self.path.as_path();
        let bad = |m: String| Error::format(dir, m);
        let all = self.slices;
        let mut unreadable = self.unreadable;
        // A file of the series read that could not be read fails the read; any other is skipped.
        let fails = |uid: &str, u: &Unreadable| u.series.as_deref() == Some(uid);
        let uid = match choose_series(dir, &all, series) {
            Ok(uid) => uid,
            // A series asked for whose files are all unreadable: the first one's error.
            Err(e) => match series.and_then(|want| {
                unreadable
                    .iter()
                    .position(|u| u.series.as_deref().is_some_and(|s| names(want, s)))
            }) {
                Some(i) => return Err(unreadable.swap_remove(i).error),
                None => return Err(e),
            },
        };
        if let Some(i) = unreadable.iter().position(|u| fails(&uid, u)) {
            return Err(unreadable.swap_remove(i).error);
        }
        let mut slices: Vec<Slice> = all.into_iter().filter(|s| s.series == uid).collect();
        if let Some(s) = slices.iter().find(|s| !s.is_readable()) {
            return Err(compressed_syntax(&s.path, &s.syntax));
        }

        check_one_grid(&slices)?;
        let o = slices[0].orientation;
        let row = [o[0], o[1], o[2]];
        let col = [o[3], o[4], o[5]];
        // Orthonormal axes from cosines that may be rounded (Gram–Schmidt: the row kept, the
        // column made perpendicular to it).
        let row = unit(row);
        let col = unit(std::array::from_fn(|c| col[c] - dot(col, row) * row[c]));
        let normal = unit(cross(row, col));
        let along = |p: &[f64; 3]| dot(*p, normal);
        slices.sort_by(|a, b| along(&a.position).total_cmp(&along(&b.position)));
        // A byte-identical copy of a slice (an export that wrote a file twice) is that slice:
        // dropped, not refused as a duplicate.
        slices.dedup_by(|b, a| {
            a.position == b.position
                && (a.frame, b.frame) == (None, None)
                && same_bytes(&a.path, &b.path)
        });
        let first = &slices[0];

        let spacing_z = slice_step(&slices, normal)?;

        let [columns, rows] = first.size;
        let dims = [columns, rows, slices.len()];
        let count = checked_voxel_count(dims).map_err(|e| bad(e.to_string()))?;
        let per_slice = columns * rows;
        pixels::check_fit(&slices, [columns, rows])?;
        let mut raw: Vec<i64> = Vec::with_capacity(count);
        // Each file opened once: the frames of a multi-frame file lie together once sorted.
        let mut opened: Option<(&Path, DefaultDicomObject)> = None;
        for s in &slices {
            if opened.as_ref().is_none_or(|(p, _)| *p != s.path.as_path()) {
                opened = Some((&s.path, open(&s.path, false)?));
            }
            let (_, obj) = opened.as_ref().expect("opened above");
            read_pixels(s, obj, per_slice, &mut raw)?;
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
            inverted: first.inverted,
        };
        let volume = Volume::new(dims, samples, geometry).map_err(|e| bad(e.to_string()))?;
        Ok((volume, summary))
    }
}

/// The series to read: the one asked for, else the only one, else the only one that is a
/// volume (more than one slice) beside single images.
fn choose_series(dir: &Path, all: &[Slice], series: Option<&str>) -> Result<String> {
    let bad = |m: String| Error::format(dir, m);
    // Each series' slice count and description, by UID.
    let mut uids: BTreeMap<&str, (usize, &str)> = BTreeMap::new();
    for s in all {
        uids.entry(&s.series).or_insert((0, &s.description)).0 += 1;
    }
    let listing = |uids: &mut dyn Iterator<Item = (&&str, &(usize, &str))>| {
        uids.map(|(u, (n, d))| format!("{u} ({n} slice{}, {d:?})", if *n == 1 { "" } else { "s" }))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let volumes: Vec<&str> = uids
        .iter()
        .filter(|(_, (n, _))| *n > 1)
        .map(|(u, _)| *u)
        .collect();
    let uid = match series {
        Some(want) if uids.contains_key(want) => want.to_string(),
        // A UID is long: its start or its end, where one series' alone, chooses it.
        Some(want) => {
            let matching: Vec<&str> = uids.keys().filter(|u| names(want, u)).copied().collect();
            match matching[..] {
                [one] => one.to_string(),
                [] => {
                    return Err(bad(format!(
                        "no series {want}; found {}",
                        listing(&mut uids.iter())
                    )))
                }
                _ => {
                    let both = uids.iter().filter(|(u, _)| matching.contains(u));
                    return Err(bad(format!(
                        "{want} begins or ends {} series' UIDs: {}; give more of it",
                        matching.len(),
                        listing(&mut both.into_iter())
                    )));
                }
            }
        }
        None if uids.len() > 1 && volumes.len() == 1 => volumes[0].to_string(),
        None if uids.len() > 1 => {
            return Err(Error::setting(
                Some(dir),
                Setting::Series,
                format!(
                    "holds {} series: choose one with {SETTING} UID (or its start or end): {}",
                    uids.len(),
                    listing(&mut uids.iter())
                ),
            ))
        }
        None => uids.keys().next().expect("scan finds a slice").to_string(),
    };
    Ok(uid)
}

/// Whether `want` names the series `uid`: the whole UID, or (not empty) its start or end.
fn names(want: &str, uid: &str) -> bool {
    want == uid || (!want.is_empty() && (uid.starts_with(want) || uid.ends_with(want)))
}

/// Whether two files hold the same bytes (false where either cannot be read).
fn same_bytes(a: &Path, b: &Path) -> bool {
    let len = |p: &Path| std::fs::metadata(p).map(|m| m.len()).ok();
    matches!((len(a), len(b)), (Some(x), Some(y)) if x == y) && {
        let (x, y) = (std::fs::read(a), std::fs::read(b));
        matches!((x, y), (Ok(x), Ok(y)) if x == y)
    }
}

/// Every slice shares the first one's grid: size, orientation, pixel spacing and storage.
fn check_one_grid(slices: &[Slice]) -> Result<()> {
    let first = &slices[0];
    for s in &slices[1..] {
        let what = if s.size != first.size {
            Some(format!(
                "is {}×{}, {} is {}×{}",
                s.size[0],
                s.size[1],
                first.label(),
                first.size[0],
                first.size[1]
            ))
        } else if !close(&s.orientation, &first.orientation, 1e-4) {
            Some("has another ImageOrientationPatient than the series' first slice".into())
        } else if !close(&s.pixel_spacing, &first.pixel_spacing, 1e-6) {
            Some("has another PixelSpacing than the series' first slice".into())
        } else if (s.bits_allocated, s.bits_stored, s.signed, s.inverted)
            != (
                first.bits_allocated,
                first.bits_stored,
                first.signed,
                first.inverted,
            )
        {
            Some(
                "stores pixels with other bits, sign or photometric interpretation than the \
                 series' first slice"
                    .into(),
            )
        } else {
            None
        };
        if let Some(what) = what {
            return Err(s.error(what));
        }
    }
    Ok(())
}

/// The step between slices sorted along `normal`: for a single slice its SpacingBetweenSlices,
/// else 1, as ITK reads it (not SliceThickness, which ITK ignores there); else the
/// mean step, once every step is checked to be the series' median step (no duplicate, missing
/// or uneven slice) and straight along the normal (no gantry tilt).
fn slice_step(slices: &[Slice], normal: [f64; 3]) -> Result<f64> {
    let along = |p: &[f64; 3]| dot(*p, normal);
    let step = if slices.len() == 1 {
        slices[0]
            .spacing_between
            .filter(|t| *t > 0.0)
            .unwrap_or(1.0)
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
                return Err(w[1].error(format!(
                    "has the same ImagePositionPatient along the slice normal as {}: duplicate slice",
                    w[0].label()
                )));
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
                return Err(w[1].error(format!(
                    "{what}: {step:.4} mm from {} to {}, the series steps {median:.4} mm",
                    w[0].label(),
                    w[1].label()
                )));
            }
            let delta: [f64; 3] = std::array::from_fn(|c| w[1].position[c] - w[0].position[c]);
            let sideways: [f64; 3] = std::array::from_fn(|c| delta[c] - step * normal[c]);
            if dot(sideways, sideways).sqrt() > (0.01 * step).max(0.01) {
                return Err(w[1].error(
                    "slice positions move sideways to the slice normal (gantry tilt or a sheared series): not a regular grid",
                ));
            }
        }
        mean
    };

    Ok(step)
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
