//! A pre-check of every declared value length in a DICOM file against the bytes present,
//! before dicom-rs sees it (see [`check_lengths`]).

use std::path::Path;

use dicom_core::dictionary::{DataDictionary, DataDictionaryEntry};
use dicom_core::{Tag, VR};
use dicom_dictionary_std::StandardDataDictionary;

use super::compressed_syntax;
use crate::error::{Error, Result};

/// Refuses an element whose declared length runs past the end of the file, before dicom-rs
/// sees it: dicom-parser allocates a value's declared length (up to 4 GiB) before reading it,
/// so a 1 KiB file could otherwise ask for gigabytes (found by `scripts/fuzz.sh`).
///
/// A flat walk over element headers (explicit or implicit VR, little or big endian): sequences
/// and items are entered rather than skipped, so nested lengths are checked too. Where the walk
/// cannot follow the encoding (an undefined-length UN, an unknown transfer syntax), it stops and
/// leaves the rest to dicom-rs; it refuses only a length it has read for certain. Transfer
/// syntaxes other than the native ones are refused here, before any decoding.
/// `bytes` may be the first part of a file of `total` bytes (a header-only read): lengths are
/// checked against what the whole file holds, and the walk stops where `bytes` ends. Returns
/// where the last PixelData value seen ends (for a large file: how far its pixels go).
pub(super) fn check_lengths(path: &Path, bytes: &[u8], total: usize) -> Result<Option<usize>> {
    let Some((at, syntax)) = meta_group(path, bytes, total)? else {
        return Ok(None);
    };
    let (explicit, big) = match syntax.as_str() {
        "1.2.840.10008.1.2" => (false, false),
        "1.2.840.10008.1.2.1" => (true, false),
        "1.2.840.10008.1.2.2" => (true, true),
        // Encapsulated (JPEG, RLE, …): the data set is explicit VR little endian up to the
        // pixels, whose fragments are not elements. Such a slice is refused when its series is
        // read (see `Directory::read`); its header is read so that it can be listed and skipped.
        s if s != DEFLATED => return lie_in(path, bytes, total, at, true, false, true, true),
        "" => {
            return Err(Error::format(
                path,
                "has no TransferSyntaxUID in its file meta group",
            ))
        }
        // Refused here, before dicom-rs would inflate (and allocate for) a data set we cannot use.
        _ => return Err(compressed_syntax(path, &syntax)),
    };
    lie_in(path, bytes, total, at, explicit, big, true, false)
}

/// The file meta group (explicit VR little endian), read as dicom-rs reads it: the group length
/// first, then whole elements until that many bytes are consumed. Returns where the data set
/// starts and the TransferSyntaxUID ("" where there is none); None where the walk cannot follow
/// it (dicom-rs refuses that itself, allocating nothing) or leaves `bytes`.
pub(super) fn meta_group(
    path: &Path,
    bytes: &[u8],
    total: usize,
) -> Result<Option<(usize, String)>> {
    if !(bytes.len() >= 132 && &bytes[128..132] == b"DICM") {
        return Ok(None);
    }
    let Some(first) = element_header(bytes, 132, true, false) else {
        return Ok(None);
    };
    if first.tag != (0x0002, 0x0000) || first.len != 4 || first.body + 4 > bytes.len() {
        return Ok(None);
    }
    let group_length = u32::from_le_bytes(bytes[first.body..first.body + 4].try_into().unwrap());
    let mut at = first.body + 4;
    let mut consumed: u64 = 0;
    let mut syntax = String::new();
    while consumed < u64::from(group_length) {
        let Some(h) = element_header(bytes, at, true, false) else {
            return Ok(None);
        };
        if h.len == u32::MAX {
            return Ok(None);
        }
        if h.len as usize > total - h.body {
            return Err(lie(path, total, at, h.len.into(), h.tag));
        }
        if h.body + h.len as usize > bytes.len() {
            return Ok(None); // beyond what was read: dicom-rs will find the end itself
        }
        if h.tag == (0x0002, 0x0010) {
            let text = String::from_utf8_lossy(&bytes[h.body..h.body + h.len as usize]);
            syntax = text.trim_end_matches(['\0', ' ']).to_string();
        }
        consumed += (h.body - at) as u64 + u64::from(h.len);
        at = h.body + h.len as usize;
    }
    Ok(Some((at, syntax)))
}

/// Deflated explicit VR little endian: the whole data set is compressed.
pub(super) const DEFLATED: &str = "1.2.840.10008.1.2.1.99";

/// The error for an element at `at` declaring `len` bytes past the end of a `total`-byte file.
fn lie(path: &Path, total: usize, at: usize, len: u64, tag: (u16, u16)) -> Error {
    Error::format(
        path,
        format!(
            "truncated or corrupt: element ({:04X},{:04X}) at byte {at} declares {len} bytes, {} remain",
            tag.0,
            tag.1,
            total.saturating_sub(at)
        ),
    )
}

/// Walks a data set from `at` in the given encoding, refusing a length that runs past the end
/// of the file (`total` bytes, of which `bytes` were read). With `branch`, an element that
/// dicom-rs could read two ways is checked both ways. With `encapsulated`, the walk ends at a
/// PixelData of undefined length (compressed fragments follow). Returns where the last
/// PixelData ends.
#[allow(clippy::too_many_arguments)]
fn lie_in(
    path: &Path,
    bytes: &[u8],
    total: usize,
    at: usize,
    explicit: bool,
    big: bool,
    branch: bool,
    encapsulated: bool,
) -> Result<Option<usize>> {
    // Entered regions of implicit VR little endian: an explicit-VR UN of undefined length holds
    // its content so, up to its sequence delimiter. Each entry counts the undefined-length
    // sequences open inside it, and keeps the encoding to return to.
    let mut regions: Vec<(usize, bool, bool)> = Vec::new();
    let mut pixel_end = None;
    let (mut at, mut explicit, mut big) = (at, explicit, big);
    while let Some(h) = element_header(bytes, at, explicit, big) {
        if h.tag == (0xFFFE, 0xE0DD) {
            if let Some(region) = regions.last_mut() {
                if region.0 == 0 {
                    (explicit, big) = (region.1, region.2);
                    regions.pop();
                } else {
                    region.0 -= 1;
                }
            }
        }
        if h.len == u32::MAX {
            if encapsulated && h.tag == (0x7FE0, 0x0010) {
                // The fragments, then the walk goes on after them: elements may follow.
                match fragments(path, bytes, total, h.body)? {
                    Some(end) => {
                        pixel_end = Some(end);
                        at = end;
                        continue;
                    }
                    None => return Ok(pixel_end),
                }
            }
            if h.tag.0 != 0xFFFE {
                if explicit && h.vr == Some(*b"UN") {
                    regions.push((0, explicit, big));
                    (explicit, big) = (false, false);
                } else if let Some(region) = regions.last_mut() {
                    region.0 += 1;
                }
            }
            // Undefined length: a sequence or item; walk into it.
            at = h.body;
            continue;
        }
        if h.len as usize > total - h.body {
            return Err(lie(path, total, at, h.len.into(), h.tag));
        }
        if h.tag == (0x7FE0, 0x0010) {
            // Where the pixels end: all a reader needs of the file. (The walk goes on: an icon's
            // PixelData inside a sequence comes before the image's own.)
            pixel_end = Some(h.body + h.len as usize);
        }
        if h.body + h.len as usize > bytes.len() {
            return Ok(pixel_end);
        }
        let starts_item = |i: usize| {
            i + 4 <= bytes.len()
                && read_u16(bytes, i, big) == 0xFFFE
                && read_u16(bytes, i + 2, big) == 0xE000
        };
        // An unknown VR holding an item tag: dicom-rs may read it as a sequence, or skip it as
        // bytes. Both readings are checked: the main walk enters it, and a second walk goes on
        // from its end as if it were skipped (a fuzzed VR made dicom-rs skip one and meet a
        // 2.4 GB length our walk, inside it, never saw). That second walk skips such values.
        let ambiguous = h.vr == Some(*b"UN") && h.len >= 8 && starts_item(h.body);
        if ambiguous && branch {
            lie_in(
                path,
                bytes,
                total,
                h.body + h.len as usize,
                explicit,
                big,
                false,
                encapsulated,
            )?;
        }
        let enters = h.vr == Some(*b"SQ") || h.tag == (0xFFFE, 0xE000) || (ambiguous && branch);
        // dicom-rs reads whole numbers of a numeric VR's values and moves on from there.
        let unit = h.vr.map_or(1, value_unit);
        at = if enters {
            h.body
        } else {
            h.body + (h.len as usize - h.len as usize % unit)
        };
    }
    Ok(pixel_end)
}

/// Walks the items of encapsulated pixel data from `at` (the offset table, then one item per
/// fragment), refusing a length that runs past the end of the file, to the sequence delimiter:
/// where it ends (None where the walk leaves the bytes read).
fn fragments(path: &Path, bytes: &[u8], total: usize, mut at: usize) -> Result<Option<usize>> {
    while at + 8 <= bytes.len() {
        let tag = (read_u16(bytes, at, false), read_u16(bytes, at + 2, false));
        let len = read_u32(bytes, at + 4, false);
        match tag {
            (0xFFFE, 0xE0DD) => return Ok(Some(at + 8)),
            (0xFFFE, 0xE000) if len as usize <= total - (at + 8) => at += 8 + len as usize,
            (0xFFFE, 0xE000) => return Err(lie(path, total, at, len.into(), tag)),
            _ => {
                return Err(Error::format(
                    path,
                    format!(
                        "corrupt compressed PixelData: ({:04X},{:04X}) at byte {at} where a fragment item belongs",
                        tag.0, tag.1
                    ),
                ))
            }
        }
    }
    Ok(None)
}

/// An element header as dicom-rs decodes it.
pub(super) struct ElementHeader {
    pub(super) tag: (u16, u16),
    pub(super) vr: Option<[u8; 2]>,
    pub(super) len: u32,
    /// Where the value starts.
    pub(super) body: usize,
}

fn read_u16(b: &[u8], i: usize, big: bool) -> u16 {
    let a = [b[i], b[i + 1]];
    if big {
        u16::from_be_bytes(a)
    } else {
        u16::from_le_bytes(a)
    }
}

fn read_u32(b: &[u8], i: usize, big: bool) -> u32 {
    let a = [b[i], b[i + 1], b[i + 2], b[i + 3]];
    if big {
        u32::from_be_bytes(a)
    } else {
        u32::from_le_bytes(a)
    }
}

pub(super) fn vr_bytes(vr: VR) -> [u8; 2] {
    let s = vr.to_string().as_bytes();
    [s[0], s[1]]
}

/// Bytes per value of the numeric VRs, as dicom-rs decodes them; 1 for the rest.
fn value_unit(vr: [u8; 2]) -> usize {
    match &vr {
        b"US" | b"OW" | b"SS" => 2,
        b"AT" | b"FL" | b"OF" | b"SL" | b"OL" | b"UL" => 4,
        b"FD" | b"OD" | b"SV" | b"OV" | b"UV" => 8,
        _ => 1,
    }
}

/// Whether an explicit VR has a 16-bit length (PS3.5 table 7.1-2).
pub(super) fn short_length(vr: [u8; 2]) -> bool {
    matches!(
        &vr,
        b"AE"
            | b"AS"
            | b"AT"
            | b"CS"
            | b"DA"
            | b"DS"
            | b"DT"
            | b"FL"
            | b"FD"
            | b"IS"
            | b"LO"
            | b"LT"
            | b"PN"
            | b"SH"
            | b"SL"
            | b"SS"
            | b"ST"
            | b"TM"
            | b"UI"
            | b"UL"
            | b"US"
    )
}

/// The header at `at`, or None where the bytes end first.
pub(super) fn element_header(
    b: &[u8],
    at: usize,
    explicit: bool,
    big: bool,
) -> Option<ElementHeader> {
    if at + 8 > b.len() {
        return None;
    }
    let tag = (read_u16(b, at, big), read_u16(b, at + 2, big));
    // Items and delimiters have no VR.
    if tag.0 == 0xFFFE {
        return Some(ElementHeader {
            tag,
            vr: None,
            len: read_u32(b, at + 4, big),
            body: at + 8,
        });
    }
    // Implicit VR: the dictionary's, as dicom-rs resolves it.
    if !explicit {
        let vr = if tag == (0x7FE0, 0x0010) || (tag.0 >> 8 == 0x60 && tag.1 == 0x3000) {
            *b"OW"
        } else {
            StandardDataDictionary
                .by_tag(Tag(tag.0, tag.1))
                .map_or(*b"UN", |e| vr_bytes(e.vr().relaxed()))
        };
        return Some(ElementHeader {
            tag,
            vr: Some(vr),
            len: read_u32(b, at + 4, big),
            body: at + 8,
        });
    }
    let mut vr = [b[at + 4], b[at + 5]];
    if VR::from_binary(vr).is_none() {
        vr = *b"UN";
    }
    // These VRs have a 16-bit length; every other, an unknown VR included (read as UN), has
    // two reserved bytes and a 32-bit length.
    let short = short_length(vr);
    if short {
        return Some(ElementHeader {
            tag,
            vr: Some(vr),
            len: read_u16(b, at + 6, big).into(),
            body: at + 8,
        });
    }
    if at + 12 > b.len() {
        return None;
    }
    Some(ElementHeader {
        tag,
        vr: Some(vr),
        len: read_u32(b, at + 8, big),
        body: at + 12,
    })
}

/// The text of the top-level element `tag` (a SeriesInstanceUID, say) of a data set that dicom-rs
/// cannot read, starting at `at` in `bytes` in the given encoding, found by walking element
/// headers as far as the bytes allow: sequences are stepped through (a UN of undefined length
/// as implicit VR), and nothing is allocated. None where the walk meets the end of the bytes, a
/// length that runs past them or a later top-level tag first.
pub(super) fn top_level_text(
    bytes: &[u8],
    mut at: usize,
    mut explicit: bool,
    big: bool,
    tag: (u16, u16),
) -> Option<String> {
    // Open sequences and undefined-length items; for each UN of undefined length entered, the
    // depth it was entered at (its content is implicit VR until its delimiter).
    let (mut depth, mut regions) = (0usize, Vec::new());
    loop {
        let h = element_header(bytes, at, explicit, big)?;
        match h.tag {
            (0xFFFE, 0xE000) if h.len == u32::MAX => {
                depth += 1;
                at = h.body;
            }
            (0xFFFE, 0xE000) => at = h.body.checked_add(h.len as usize)?,
            (0xFFFE, 0xE00D) | (0xFFFE, 0xE0DD) => {
                depth = depth.checked_sub(1)?;
                if regions.last() == Some(&depth) && h.tag == (0xFFFE, 0xE0DD) {
                    // Entered only from explicit VR: back to it.
                    regions.pop();
                    explicit = true;
                }
                at = h.body;
            }
            _ if depth == 0 && h.tag > tag => return None,
            _ if h.len == u32::MAX => {
                if explicit && h.vr == Some(*b"UN") {
                    regions.push(depth);
                    explicit = false;
                }
                depth += 1;
                at = h.body;
            }
            _ => {
                let end = h.body.checked_add(h.len as usize)?;
                if end > bytes.len() {
                    return None;
                }
                if depth == 0 && h.tag == tag {
                    let text = String::from_utf8_lossy(&bytes[h.body..end]);
                    return Some(text.trim_end_matches(['\0', ' ']).trim().to_string());
                }
                at = end;
            }
        }
    }
}
