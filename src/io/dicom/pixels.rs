//! A series' pixels: each slice's PixelData as stored (or, when compressed, decoded by
//! [`super::codecs`]: RLE, JPEG baseline, extended (8-bit) and lossless, JPEG 2000), sign-extended
//! from BitsStored, MONOCHROME1 inverted, then RescaleSlope/RescaleIntercept (Hounsfield units for
//! CT).

use dicom_dictionary_std::tags;

use super::Slice;
use dicom_object::DefaultDicomObject;

/// A data element of a slice as dicom-object holds it.
type DicomElement = dicom_object::mem::InMemElement<dicom_dictionary_std::StandardDataDictionary>;
use crate::error::{Error, Result};
use crate::volume::Samples;

/// The stored values with each slice's rescale applied, in the narrowest exact type: i16 or i32
/// when slope and intercept are integers and the results fit, float32 when it holds every
/// result exactly, float64 otherwise.
pub(super) fn rescale(slices: &[Slice], per_slice: usize, raw: Vec<i64>) -> Samples {
    // Stored values have at most 32 bits: with |slope|, |intercept| ≤ 2^30 the integer rescale
    // cannot overflow i64.
    let small = |x: f64| x.fract() == 0.0 && x.abs() <= (1u64 << 30) as f64;
    let integral = slices.iter().all(|s| small(s.slope) && small(s.intercept));
    if integral {
        let rescaled = || {
            raw.chunks(per_slice).zip(slices).flat_map(|(chunk, s)| {
                let (m, b) = (s.slope as i64, s.intercept as i64);
                chunk.iter().map(move |&v| v * m + b)
            })
        };
        let (lo, hi) = rescaled().fold((i64::MAX, i64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
        if lo >= i16::MIN as i64 && hi <= i16::MAX as i64 {
            return Samples::I16(rescaled().map(|v| v as i16).collect());
        }
        if lo >= i32::MIN as i64 && hi <= i32::MAX as i64 {
            return Samples::I32(rescaled().map(|v| v as i32).collect());
        }
    }
    let values: Vec<f64> = raw
        .chunks(per_slice)
        .zip(slices)
        .flat_map(|(chunk, s)| chunk.iter().map(move |&v| v as f64 * s.slope + s.intercept))
        .collect();
    // A slope like 0.5 (or 2.1079…, with few stored values) can give values float32 holds
    // exactly: float32 then, half the memory, as exact.
    if values.iter().all(|&v| (v as f32) as f64 == v) {
        return Samples::F32(values.into_iter().map(|v| v as f32).collect());
    }
    Samples::F64(values)
}

/// Appends one slice's stored values (masked to BitsStored, sign-extended when signed), from
/// `obj`, its file opened whole; a frame's from its place among the file's frames.
pub(super) fn read_pixels(
    s: &Slice,
    obj: &DefaultDicomObject,
    per_slice: usize,
    out: &mut Vec<i64>,
) -> Result<()> {
    let element = obj
        .element(tags::PIXEL_DATA)
        .map_err(|_| Error::format(&s.path, "has no PixelData"))?;
    let decoded;
    // Native frames follow each other in one value: this frame's samples start here.
    let mut skip = s.frame.unwrap_or(0) * per_slice;
    let value = match (s.is_native(), element.value().primitive()) {
        (true, Some(value)) => value,
        (false, None) => {
            decoded = decode(s, element, per_slice)?;
            skip = 0;
            &decoded
        }
        (native, _) => {
            return Err(Error::format(
                &s.path,
                if native {
                    "PixelData is encapsulated (compressed) under an uncompressed transfer syntax"
                } else {
                    "PixelData is not encapsulated under a compressed transfer syntax"
                },
            ))
        }
    };
    let bits = u32::from(s.bits_stored);
    let mask: i64 = (1i64 << bits) - 1;
    // MONOCHROME1 is inverted within BitsStored (a bitwise not: 2^bits − 1 − v unsigned,
    // −v − 1 signed), before the rescale, as ITK (GDCM) reads it.
    let extend = |v: i64| {
        let v = v & mask;
        let v = if s.signed && v >> (bits - 1) & 1 == 1 {
            v - (1i64 << bits)
        } else {
            v
        };
        match (s.inverted, s.signed) {
            (false, _) => v,
            (true, false) => mask - v,
            (true, true) => -v - 1,
        }
    };
    use dicom_core::PrimitiveValue as P;
    let before = out.len();
    match (s.bits_allocated, value) {
        (8, P::U8(v)) => out.extend(
            v.iter()
                .skip(skip)
                .take(per_slice)
                .map(|&x| extend(x as i64)),
        ),
        // 8-bit samples in an OW value: two a word, the first in its low byte.
        (8, P::U16(v)) => out.extend(
            v.iter()
                .flat_map(|w| w.to_le_bytes())
                .skip(skip)
                .take(per_slice)
                .map(|x| extend(x as i64)),
        ),
        (16, P::U16(v)) => out.extend(
            v.iter()
                .skip(skip)
                .take(per_slice)
                .map(|&x| extend(x as i64)),
        ),
        (16, P::I16(v)) => out.extend(
            v.iter()
                .skip(skip)
                .take(per_slice)
                .map(|&x| extend(x as u16 as i64)),
        ),
        (16, P::U8(v)) => out.extend(
            v.chunks_exact(2)
                .skip(skip)
                .take(per_slice)
                .map(|b| extend(u16::from_le_bytes([b[0], b[1]]) as i64)),
        ),
        (32, P::U32(v)) => out.extend(
            v.iter()
                .skip(skip)
                .take(per_slice)
                .map(|&x| extend(x as i64)),
        ),
        // 32-bit samples in an OW value (as a parser hands over native OW): two words a
        // sample, the low word first (little endian).
        (32, P::U16(v)) => out.extend(
            v.chunks_exact(2)
                .skip(skip)
                .take(per_slice)
                .map(|w| extend((w[0] as u32 | (w[1] as u32) << 16) as i64)),
        ),
        (32, P::I32(v)) => out.extend(
            v.iter()
                .skip(skip)
                .take(per_slice)
                .map(|&x| extend(x as u32 as i64)),
        ),
        (32, P::U8(v)) => out.extend(
            v.chunks_exact(4)
                .skip(skip)
                .take(per_slice)
                .map(|b| extend(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as i64)),
        ),
        (b, _) => {
            return Err(Error::format(
                &s.path,
                format!("PixelData of {b}-bit samples in an unexpected encoding"),
            ))
        }
    }
    let got = out.len() - before;
    if got < per_slice {
        return Err(s.error(format!(
            "truncated: PixelData holds {got} of the {per_slice} samples a {}×{} slice needs",
            s.size[0], s.size[1]
        )));
    }
    Ok(())
}

/// Most a compressed slice may expand: RLE reaches 64:1 and lossless JPEG 16:1 on 16-bit
/// samples; a file claiming more pixels than this is refused before the decoder allocates them.
const MAX_RATIO: u64 = 1024;

/// The pixels of an encapsulated (compressed) slice, decoded (see [`super::codecs`]), as stored
/// values of BitsAllocated bits in little-endian bytes.
fn decode(
    s: &Slice,
    element: &DicomElement,
    per_slice: usize,
) -> Result<dicom_core::PrimitiveValue> {
    let fragments = element
        .value()
        .fragments()
        .ok_or_else(|| Error::format(&s.path, "PixelData is neither native nor encapsulated"))?;
    let stream = frame_stream(s, fragments, element.value().offset_table())?;
    let bytes = super::codecs::decode(&s.path, &s.syntax, &stream, s.size, s.bits_allocated)?;
    debug_assert!(bytes.len() == per_slice * usize::from(s.bits_allocated / 8));
    Ok(dicom_core::PrimitiveValue::U8(bytes.into()))
}

/// The compressed stream of a slice's frame: a single frame's fragments all, in order; of a
/// multi-frame file, its own fragment where there is one a frame, else the fragments the Basic
/// Offset Table gives it (offsets count each fragment's 8-byte item header).
fn frame_stream(s: &Slice, fragments: &[Vec<u8>], offsets: Option<&[u32]>) -> Result<Vec<u8>> {
    let Some(frame) = s.frame else {
        return Ok(fragments.concat());
    };
    let frames = s.frames.max(1);
    if frames == 1 {
        return Ok(fragments.concat());
    }
    if fragments.len() == frames {
        return Ok(fragments[frame].clone());
    }
    let offsets = offsets.filter(|o| o.len() == frames).ok_or_else(|| {
        s.error(format!(
            "{} compressed fragments for {frames} frames and no offset table to share them out",
            fragments.len()
        ))
    })?;
    let (start, end) = (
        u64::from(offsets[frame]),
        offsets.get(frame + 1).map_or(u64::MAX, |&o| u64::from(o)),
    );
    let mut at = 0u64;
    let mut stream = Vec::new();
    for fragment in fragments {
        if (start..end).contains(&at) {
            stream.extend_from_slice(fragment);
        }
        at += 8 + fragment.len() as u64;
    }
    if stream.is_empty() {
        return Err(s.error("the offset table gives this frame no fragment"));
    }
    Ok(stream)
}

/// Each slice's file must be able to hold its `size` pixels before 8 bytes a voxel are reserved
/// for them (a 500 KB slice claiming 32768² rows and columns asked for 8 GiB).
pub(super) fn check_fit(slices: &[Slice], [columns, rows]: [usize; 2]) -> Result<()> {
    let per_slice = columns * rows;
    for s in slices {
        let pixels = per_slice as u64 * u64::from(s.bits_allocated).div_ceil(8);
        let len = std::fs::metadata(&s.path)
            .map_err(|e| Error::io(&s.path, e))?
            .len();
        if !s.is_native() {
            if pixels > len.saturating_mul(MAX_RATIO) {
                return Err(Error::format(
                    &s.path,
                    format!(
                        "claims {columns}×{rows} pixels of {} bits from {len} compressed bytes: more than {MAX_RATIO}:1",
                        s.bits_allocated
                    ),
                ));
            }
            continue;
        }
        // A frame's pixels follow those of the frames before it.
        let pixels = pixels * (s.frame.unwrap_or(0) as u64 + 1);
        if len < pixels {
            return Err(Error::format(
                &s.path,
                format!(
                    "truncated: {columns}×{rows} pixels of {} bits need {pixels} bytes, the file holds {len}",
                    s.bits_allocated
                ),
            ));
        }
    }
    Ok(())
}
