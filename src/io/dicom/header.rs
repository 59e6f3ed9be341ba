//! One slice's header: opening a file (with or without its preamble), refusing what dicom-rs
//! would mis-read or over-allocate, and the fields a slice needs.

use super::*;

/// The first bytes of a slice read for its header: enough for any header we have seen, so a
/// 10 GiB slice is not loaded whole to learn its size (a longer header falls back to the whole
/// file).
pub(super) const HEADER_PREFIX: u64 = 4 << 20;

pub(super) fn open(path: &Path, header_only: bool) -> Result<DefaultDicomObject> {
    let total = crate::io::file_len(path)?;
    let mut bytes = None;
    if total > HEADER_PREFIX {
        // A large file: its header first, then (for the pixels) only as far as they end.
        let (head, missing) = read_dicom_prefix(path, HEADER_PREFIX)?;
        let (head, grown) = resolved(path, head, total as usize + missing)?;
        let pixel_end = check_lengths(path, &head, total as usize + missing + grown)?;
        if header_only {
            if let Ok(obj) = OpenFileOptions::new()
                .read_until(tags::PIXEL_DATA)
                .from_reader(&head[..])
            {
                return Ok(obj);
            }
        } else if let Some(end) = pixel_end {
            let end = end.saturating_sub(grown + missing) as u64;
            bytes = Some(read_dicom_prefix(path, end)?.0);
        }
    }
    let bytes = match bytes {
        Some(b) => b,
        None => read_dicom_prefix(path, u64::MAX)?.0,
    };
    let total = bytes.len();
    let (bytes, _) = resolved(path, bytes, total)?;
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

/// `bytes` (the first part of a file of `total` bytes, as dicom-rs reads it) with its UN values
/// resolved as the standard says ([`resolve_un`]: explicit VR little endian data sets only), and
/// how many bytes longer that made them.
fn resolved(path: &Path, bytes: Vec<u8>, total: usize) -> Result<(Vec<u8>, usize)> {
    let Some((start, syntax)) = meta_group(path, &bytes, total)? else {
        return Ok((bytes, 0));
    };
    // Big endian and implicit VR data sets hold no explicit UN; a deflated one is refused.
    let explicit_little =
        !["1.2.840.10008.1.2", "1.2.840.10008.1.2.2", DEFLATED, ""].contains(&syntax.as_str());
    match explicit_little.then(|| resolve_un(&bytes, start)).flatten() {
        Some(rewritten) => {
            let grown = rewritten.len() - bytes.len();
            Ok((rewritten, grown))
        }
        None => Ok((bytes, 0)),
    }
}

pub(super) fn compressed_syntax(path: &Path, syntax: &str) -> Error {
    Error::format(
        path,
        format!(
            "transfer syntax {syntax} is not supported (JPEG-LS, deflate and others; RLE, JPEG and JPEG 2000 are read): decompress first (e.g. gdcmconv --raw)"
        ),
    )
}

/// An error and its causes, joined: dicom-rs puts the useful part in the sources.
pub(super) fn chain(e: &dyn std::error::Error) -> String {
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
pub(super) fn slice_header(path: &Path) -> Result<Found> {
    let obj = open(path, true)?;
    let syntax = obj
        .meta()
        .transfer_syntax()
        .trim_end_matches(['\0', ' '])
        .to_string();
    let f = Fields {
        obj: &obj,
        path,
        frame: None,
    };
    // Enhanced (and Legacy Converted Enhanced) CT and MR: each frame placed by its functional
    // groups, not by top-level attributes.
    let grouped = f.is_present(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE);
    let class = f
        .text(tags::SOP_CLASS_UID, "SOPClassUID")?
        .unwrap_or_default();
    let enhanced = grouped && ENHANCED_CLASSES.contains(&class.as_str());
    if grouped && !enhanced {
        return Ok(Found::Other(
            "multi-frame objects other than enhanced CT, MR and PET (segmentations, parametric \
             maps, tomosynthesis)",
        ));
    }
    if let Some(kind) = not_a_slice(&f, enhanced)? {
        return Ok(Found::Other(kind));
    }
    // Without a SeriesInstanceUID (some anonymisers drop it) a slice is of the series "", as
    // ITK groups it.
    let series = f
        .text(tags::SERIES_INSTANCE_UID, "SeriesInstanceUID")?
        .unwrap_or_default();
    let format = PixelFormat::of(&f)?;
    let inverted = f
        .text(
            tags::PHOTOMETRIC_INTERPRETATION,
            "PhotometricInterpretation",
        )?
        .is_some_and(|p| p == "MONOCHROME1");
    let slice = Slice {
        path: path.to_path_buf(),
        frame: None,
        frames: 1,
        series,
        description: f
            .text(tags::SERIES_DESCRIPTION, "SeriesDescription")?
            .unwrap_or_default(),
        modality: f.text(tags::MODALITY, "Modality")?.unwrap_or_default(),
        position: [0.0; 3],
        orientation: [0.0; 6],
        pixel_spacing: [0.0; 2],
        size: [format.columns as usize, format.rows as usize],
        bits_allocated: format.bits_allocated as u16,
        bits_stored: format.bits_stored as u16,
        signed: format.signed,
        inverted,
        slope: 1.0,
        intercept: 0.0,
        spacing_between: None,
        syntax,
    };
    if enhanced {
        return super::frames::frames(&f, slice).map(Found::Slices);
    }
    Ok(Found::Slices(vec![placed([&f; 4], slice)?]))
}

/// `slice` placed and rescaled by the attributes in `position` (ImagePositionPatient),
/// `orientation` (ImageOrientationPatient), `measures` (PixelSpacing, SpacingBetweenSlices) and
/// `values` (RescaleSlope, RescaleIntercept): the slice's own data set, or a frame's functional
/// groups.
pub(super) fn placed(
    [position, orientation, measures, values]: [&Fields; 4],
    mut slice: Slice,
) -> Result<Slice> {
    let [p, o, spacing] = placement(position, orientation, measures)?;
    slice.position = [p[0], p[1], p[2]];
    slice.orientation = std::array::from_fn(|i| o[i]);
    slice.pixel_spacing = [spacing[0], spacing[1]];
    slice.slope = values
        .floats(tags::RESCALE_SLOPE, "RescaleSlope", 1)?
        .map_or(1.0, |v| v[0]);
    slice.intercept = values
        .floats(tags::RESCALE_INTERCEPT, "RescaleIntercept", 1)?
        .map_or(0.0, |v| v[0]);
    slice.spacing_between = measures
        .floats(tags::SPACING_BETWEEN_SLICES, "SpacingBetweenSlices", 1)
        .ok()
        .flatten()
        .map(|v| v[0]);
    Ok(slice)
}

/// A slice's header elements, read with errors that name the file and the element.
pub(super) struct Fields<'a> {
    pub(super) obj: &'a dicom_object::InMemDicomObject,
    pub(super) path: &'a Path,
    /// The frame (from 0) whose functional groups these are, named in errors.
    pub(super) frame: Option<usize>,
}

impl Fields<'_> {
    pub(super) fn missing(&self, tag: &str) -> Error {
        Error::format(self.path, format!("{}has no {tag}", self.at()))
    }

    pub(super) fn bad(&self, tag: &str, why: String) -> Error {
        Error::format(self.path, format!("{}{tag}: {why}", self.at()))
    }

    /// "frame N: " for a frame's functional groups (counting from 1, as DICOM does).
    fn at(&self) -> String {
        self.frame
            .map_or(String::new(), |i| format!("frame {}: ", i + 1))
    }

    pub(super) fn is_present(&self, tag: dicom_core::Tag) -> bool {
        matches!(self.obj.element_opt(tag), Ok(Some(_)))
    }

    pub(super) fn text(&self, tag: dicom_core::Tag, name: &str) -> Result<Option<String>> {
        match self.obj.element_opt(tag) {
            Ok(Some(e)) => e
                .to_str()
                .map(|s| Some(s.trim_end_matches(['\0', ' ']).trim().to_string()))
                .map_err(|e| self.bad(name, e.to_string())),
            Ok(None) => Ok(None),
            Err(e) => Err(self.bad(name, e.to_string())),
        }
    }

    pub(super) fn floats(
        &self,
        tag: dicom_core::Tag,
        name: &str,
        n: usize,
    ) -> Result<Option<Vec<f64>>> {
        match self.obj.element_opt(tag) {
            Ok(Some(e)) => {
                let v = e
                    .to_multi_float64()
                    .map_err(|e| self.bad(name, e.to_string()))?;
                if v.len() != n || v.iter().any(|x| !x.is_finite()) {
                    return Err(self.bad(name, format!("expected {n} finite numbers, got {v:?}")));
                }
                Ok(Some(v))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(self.bad(name, e.to_string())),
        }
    }

    pub(super) fn uint(&self, tag: dicom_core::Tag, name: &str) -> Result<Option<u32>> {
        match self.obj.element_opt(tag) {
            Ok(Some(e)) => e
                .to_int::<u32>()
                .map(Some)
                .map_err(|e| self.bad(name, e.to_string())),
            Ok(None) => Ok(None),
            Err(e) => Err(self.bad(name, e.to_string())),
        }
    }
}

/// The SOP classes read frame by frame from their functional groups: Enhanced and Legacy
/// Converted Enhanced CT, MR and PET images.
const ENHANCED_CLASSES: [&str; 6] = [
    "1.2.840.10008.5.1.4.1.1.2.1",
    "1.2.840.10008.5.1.4.1.1.2.2",
    "1.2.840.10008.5.1.4.1.1.4.1",
    "1.2.840.10008.5.1.4.1.1.4.4",
    "1.2.840.10008.5.1.4.1.1.130",
    "1.2.840.10008.5.1.4.1.1.128.1",
];

/// How `vicinity info` and the "no image slices" error count Siemens MOSAIC images.
pub(super) const MOSAIC: &str =
    "Siemens MOSAIC images (slices tiled in one image, not read: convert them with dcm2niix)";

/// What kind of object, that is not a slice of a volume, this is: skipped (not refused), as a
/// study export holds them.
fn not_a_slice(f: &Fields, enhanced: bool) -> Result<Option<&'static str>> {
    if !f.is_present(tags::ROWS) {
        return Ok(Some(
            "objects without an image (reports, RT, presentation states)",
        ));
    }
    // Colour first: a colour capture has no position either, and is best named as colour.
    let photometric = f.text(
        tags::PHOTOMETRIC_INTERPRETATION,
        "PhotometricInterpretation",
    )?;
    let grey = matches!(
        photometric.as_deref(),
        None | Some("MONOCHROME1" | "MONOCHROME2")
    );
    if f.uint(tags::SAMPLES_PER_PIXEL, "SamplesPerPixel")?
        .unwrap_or(1)
        != 1
        || !grey
    {
        // RGB and YBR, and PALETTE COLOR: one sample a pixel, an index into a colour table.
        return Ok(Some("colour images"));
    }
    let positioned =
        f.is_present(tags::IMAGE_POSITION_PATIENT) && f.is_present(tags::IMAGE_ORIENTATION_PATIENT);
    if !enhanced && !positioned {
        return Ok(Some("images without a position (secondary captures)"));
    }
    let image_type = f.text(tags::IMAGE_TYPE, "ImageType")?.unwrap_or_default();
    if image_type.to_ascii_uppercase().contains("LOCALIZER") {
        return Ok(Some("localizers (scouts)"));
    }
    // A Siemens MOSAIC tiles a volume's slices in one image (fMRI, diffusion); stacked as it
    // is, it would be a wrong volume. Not unpacked here: dcm2niix does it.
    if image_type
        .split('\\')
        .any(|t| t.trim().eq_ignore_ascii_case("MOSAIC"))
    {
        return Ok(Some(MOSAIC));
    }
    if !enhanced
        && f.uint(tags::NUMBER_OF_FRAMES, "NumberOfFrames")?
            .unwrap_or(1)
            != 1
    {
        return Ok(Some(
            "multi-frame images without per-frame functional groups (dose grids, cine)",
        ));
    }
    Ok(None)
}

/// How a slice stores its pixels.
pub(super) struct PixelFormat {
    rows: u32,
    columns: u32,
    bits_allocated: u32,
    bits_stored: u32,
    signed: bool,
}

impl PixelFormat {
    fn of(f: &Fields) -> Result<PixelFormat> {
        let rows = f
            .uint(tags::ROWS, "Rows")?
            .ok_or_else(|| f.missing("Rows"))?;
        let columns = f
            .uint(tags::COLUMNS, "Columns")?
            .ok_or_else(|| f.missing("Columns"))?;
        if rows == 0 || columns == 0 {
            return Err(Error::format(
                f.path,
                format!("is {columns}×{rows}: empty slice"),
            ));
        }
        let bits_allocated = f
            .uint(tags::BITS_ALLOCATED, "BitsAllocated")?
            .ok_or_else(|| f.missing("BitsAllocated"))?;
        if ![8, 16, 32].contains(&bits_allocated) {
            return Err(f.bad(
                "BitsAllocated",
                format!("{bits_allocated}: only 8, 16 and 32 are read"),
            ));
        }
        let bits_stored = f
            .uint(tags::BITS_STORED, "BitsStored")?
            .unwrap_or(bits_allocated);
        if !(1..=bits_allocated).contains(&bits_stored) {
            return Err(f.bad(
                "BitsStored",
                format!("{bits_stored} with BitsAllocated {bits_allocated}"),
            ));
        }
        let signed = f
            .uint(tags::PIXEL_REPRESENTATION, "PixelRepresentation")?
            .unwrap_or(0)
            == 1;
        Ok(PixelFormat {
            rows,
            columns,
            bits_allocated,
            bits_stored,
            signed,
        })
    }
}

/// ImagePositionPatient (from `position`), ImageOrientationPatient (from `orientation`, checked
/// orthonormal) and PixelSpacing (from `measures`, checked positive).
fn placement(position: &Fields, orientation: &Fields, measures: &Fields) -> Result<[Vec<f64>; 3]> {
    let f = orientation;
    let position = position
        .floats(tags::IMAGE_POSITION_PATIENT, "ImagePositionPatient", 3)?
        .ok_or_else(|| position.missing("ImagePositionPatient"))?;
    let orientation = f
        .floats(
            tags::IMAGE_ORIENTATION_PATIENT,
            "ImageOrientationPatient",
            6,
        )?
        .ok_or_else(|| f.missing("ImageOrientationPatient"))?;
    let (row, col) = (
        [orientation[0], orientation[1], orientation[2]],
        [orientation[3], orientation[4], orientation[5]],
    );
    // Written to 3 decimals (as some scanners and anonymisers write it), each cosine is off by
    // up to 5e-4: a norm or dot product then by up to 1.7e-3, which ITK accepts (and
    // normalises); the series' axes are made orthonormal from it (`Directory::read`).
    const ROUNDING: f64 = 4e-3;
    if (dot(row, row) - 1.0).abs() > ROUNDING
        || (dot(col, col) - 1.0).abs() > ROUNDING
        || dot(row, col).abs() > ROUNDING
    {
        return Err(f.bad(
            "ImageOrientationPatient",
            "the row and column directions are not orthonormal".into(),
        ));
    }
    let pixel_spacing = measures
        .floats(tags::PIXEL_SPACING, "PixelSpacing", 2)?
        .ok_or_else(|| measures.missing("PixelSpacing"))?;
    if pixel_spacing.iter().any(|&s| s <= 0.0) {
        return Err(measures.bad("PixelSpacing", format!("{pixel_spacing:?} is not positive")));
    }
    Ok([position, orientation, pixel_spacing])
}
