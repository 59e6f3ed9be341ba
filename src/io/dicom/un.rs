//! Values sent as VR UN, rewritten as the standard says they are to be read, before dicom-rs
//! sees the bytes (it reads the content of a UN sequence in the data set's own explicit VR, and
//! keeps a known attribute sent as UN as its bytes).
//!
//! PS3.5 §6.2.2: an explicit-VR data element whose VR is UN holds, where its length is
//! undefined, a sequence whose items are encoded in implicit VR little endian, up to its
//! sequence delimiter; where its length is defined, the value as the original VR encoded it (a
//! sequence: implicit VR little endian items). Routers and anonymisers that do not know an
//! attribute send it so (vendor sequences, and whole data sets of standard attributes).
//!
//! [`resolve_un`] rewrites such a data set in explicit VR little endian: a UN of undefined
//! length, or of defined length whose value is implicit VR items, becomes a sequence (SQ) whose
//! items are re-encoded in explicit VR; a defined-length UN whose tag the standard dictionary
//! knows gets the dictionary's VR (its bytes are the same: little endian either way). Every
//! sequence and item it rewrites gets an undefined length and its delimiter, since re-encoding
//! changes lengths. Where the bytes do not parse as it expects, it gives up and the original
//! bytes go on to the length check and dicom-rs, which judge them as before.

use dicom_core::dictionary::{DataDictionary, DataDictionaryEntry};
use dicom_core::Tag;
use dicom_dictionary_std::StandardDataDictionary;

use super::lengths::{element_header, short_length, vr_bytes};

const ITEM: (u16, u16) = (0xFFFE, 0xE000);
const ITEM_END: (u16, u16) = (0xFFFE, 0xE00D);
const SEQUENCE_END: (u16, u16) = (0xFFFE, 0xE0DD);
const PIXEL_DATA: (u16, u16) = (0x7FE0, 0x0010);
const UNDEFINED: u32 = u32::MAX;

/// `bytes` (a file as dicom-rs reads it, preamble and meta group included) with the explicit VR
/// little endian data set that starts at `start` rewritten so that no value is VR UN where the
/// standard says how to read it. None where nothing is to be rewritten, or the data set does not
/// parse as it should (then the bytes are judged as they are).
pub(super) fn resolve_un(bytes: &[u8], start: usize) -> Option<Vec<u8>> {
    let mut t = Transcoder {
        bytes,
        out: Vec::with_capacity(bytes.len() + 1024),
        changed: false,
    };
    t.out.extend_from_slice(bytes.get(..start)?);
    t.data_set(start, Until::End, false)?;
    t.changed.then_some(t.out)
}

struct Transcoder<'a> {
    bytes: &'a [u8],
    out: Vec<u8>,
    /// Whether a UN value was resolved (else the original bytes serve).
    changed: bool,
}

/// Where a data set ends.
#[derive(Clone, Copy, PartialEq)]
enum Until {
    /// The end of the bytes (the top level): PixelData and what follows are copied as they are.
    End,
    /// A defined-length item: this offset.
    Offset(usize),
    /// An undefined-length item: its delimiter.
    ItemEnd,
}

impl Transcoder<'_> {
    /// Re-encodes a data set from `at`, read in implicit VR little endian where `implicit`, else
    /// explicit; returns where it ends.
    fn data_set(&mut self, mut at: usize, until: Until, implicit: bool) -> Option<usize> {
        loop {
            match until {
                Until::End if at == self.bytes.len() => return Some(at),
                Until::Offset(end) if at == end => return Some(at),
                Until::Offset(end) if at > end => return None,
                _ => {}
            }
            let h = element_header(self.bytes, at, !implicit, false)?;
            if h.tag == ITEM_END && until == Until::ItemEnd {
                return Some(h.body);
            }
            if h.tag.0 == 0xFFFE {
                return None; // a delimiter or item where an element belongs
            }
            if h.tag == PIXEL_DATA && until == Until::End {
                // The pixels (native or fragments) and what follows: as they are.
                self.out.extend_from_slice(&self.bytes[at..]);
                return Some(self.bytes.len());
            }
            if h.tag == PIXEL_DATA && h.len == UNDEFINED {
                // An icon's compressed pixels: fragments, not items of a data set.
                let end = self.fragments_end(h.body)?;
                self.out.extend_from_slice(&self.bytes[at..end]);
                at = end;
                continue;
            }
            let vr = h.vr.unwrap_or(*b"UN");
            let un = !implicit && vr == *b"UN";
            let known = dictionary_vr(h.tag);
            let defined_end = if h.len == UNDEFINED {
                None
            } else {
                let end = h.body.checked_add(h.len as usize)?;
                (end <= self.bytes.len()).then_some(end)?;
                Some(end)
            };
            // A UN's content is implicit VR little endian; a sequence keeps its encoding.
            let inner_implicit = implicit || un;
            let sequence = vr == *b"SQ"
                || h.len == UNDEFINED
                || (un && known == Some(*b"SQ"))
                || (un && self.starts_items(h.body, defined_end));
            if sequence {
                let mark = (self.out.len(), self.changed);
                self.changed |= un;
                self.header(h.tag, *b"SQ", UNDEFINED);
                match self.sequence(h.body, defined_end, inner_implicit) {
                    Some(end) => {
                        at = end;
                        continue;
                    }
                    // A UN whose value only looked like items (an unknown attribute's bytes):
                    // kept as bytes, as dicom-rs keeps it.
                    None if un && h.len != UNDEFINED && known != Some(*b"SQ") => {
                        self.out.truncate(mark.0);
                        self.changed = mark.1;
                    }
                    None => return None,
                }
            }
            let end = defined_end?;
            let vr = match known {
                Some(k) if un && k != *b"UN" && k != *b"SQ" => {
                    self.changed = true;
                    k
                }
                _ => vr,
            };
            self.header(h.tag, vr, h.len);
            self.out.extend_from_slice(&self.bytes[h.body..end]);
            at = end;
        }
    }

    /// Re-encodes the items of a sequence from `at` (to `end` where its length is defined, else
    /// to its delimiter), each with an undefined length; returns where it ends.
    fn sequence(&mut self, mut at: usize, end: Option<usize>, implicit: bool) -> Option<usize> {
        loop {
            if end == Some(at) {
                break;
            }
            if end.is_some_and(|e| at > e) || at + 8 > self.bytes.len() {
                return None;
            }
            let tag = (read_u16(self.bytes, at), read_u16(self.bytes, at + 2));
            let len = read_u32(self.bytes, at + 4);
            if tag == SEQUENCE_END && end.is_none() {
                at += 8;
                break;
            }
            if tag != ITEM {
                return None;
            }
            self.header(ITEM, *b"  ", UNDEFINED);
            let body = at + 8;
            at = if len == UNDEFINED {
                self.data_set(body, Until::ItemEnd, implicit)?
            } else {
                let item_end = body.checked_add(len as usize)?;
                if item_end > self.bytes.len() {
                    return None;
                }
                self.data_set(body, Until::Offset(item_end), implicit)?
            };
            self.header(ITEM_END, *b"  ", 0);
        }
        self.header(SEQUENCE_END, *b"  ", 0);
        Some(at)
    }

    /// Where the fragments of encapsulated pixel data from `at` end (after their delimiter).
    fn fragments_end(&self, mut at: usize) -> Option<usize> {
        while at + 8 <= self.bytes.len() {
            let tag = (read_u16(self.bytes, at), read_u16(self.bytes, at + 2));
            let len = read_u32(self.bytes, at + 4) as usize;
            match tag {
                SEQUENCE_END => return Some(at + 8),
                ITEM => at = at.checked_add(8 + len)?,
                _ => return None,
            }
        }
        None
    }

    /// Whether a defined-length value at `at` holds items (its first bytes an item tag).
    fn starts_items(&self, at: usize, end: Option<usize>) -> bool {
        end.is_some_and(|e| e >= at + 8)
            && read_u16(self.bytes, at) == ITEM.0
            && read_u16(self.bytes, at + 2) == ITEM.1
    }

    /// Writes an explicit VR little endian header: items and delimiters without a VR; a VR with a
    /// 16-bit length where the length fits it, else UN with a 32-bit length.
    fn header(&mut self, tag: (u16, u16), vr: [u8; 2], len: u32) {
        self.out.extend_from_slice(&tag.0.to_le_bytes());
        self.out.extend_from_slice(&tag.1.to_le_bytes());
        if tag.0 == 0xFFFE {
            self.out.extend_from_slice(&len.to_le_bytes());
        } else if short_length(vr) {
            match u16::try_from(len) {
                Ok(short) => {
                    self.out.extend_from_slice(&vr);
                    self.out.extend_from_slice(&short.to_le_bytes());
                }
                Err(_) => {
                    self.out.extend_from_slice(b"UN\0\0");
                    self.out.extend_from_slice(&len.to_le_bytes());
                }
            }
        } else {
            self.out.extend_from_slice(&vr);
            self.out.extend_from_slice(&[0, 0]);
            self.out.extend_from_slice(&len.to_le_bytes());
        }
    }
}

/// The VR the standard dictionary gives a tag (the first of several, as dicom-rs resolves an
/// implicit VR), None where it does not know the tag.
fn dictionary_vr(tag: (u16, u16)) -> Option<[u8; 2]> {
    StandardDataDictionary
        .by_tag(Tag(tag.0, tag.1))
        .map(|e| vr_bytes(e.vr().relaxed()))
}

fn read_u16(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}

fn read_u32(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}
