//! Compressed (encapsulated) pixels of one greyscale frame: RLE lossless (our own decoder), JPEG
//! baseline, extended (8-bit: jpeg-decoder has no 12-bit DCT, and says so) and lossless
//! (jpeg-decoder), and JPEG 2000 (jpeg2k on openjp2, a Rust port of OpenJPEG). Each stream's own header is checked against the slice's Rows, Columns and
//! BitsAllocated before anything is decoded, and every copy is bounds-checked: dicom-rs's
//! adapters for the same decoders index past their buffers on malformed streams (found by the
//! mutation test in `tests/dicom.rs`), so they are not used.

use std::path::Path;

use crate::error::{Error, Result};

/// The stored samples of a frame of `size` (columns × rows) pixels of `bits` (8 or 16, or 32
/// for RLE) bits, decoded from the concatenated fragments `stream` of transfer syntax `syntax`,
/// as little-endian bytes.
pub(super) fn decode(
    path: &Path,
    syntax: &str,
    stream: &[u8],
    size: [usize; 2],
    bits: u16,
) -> Result<Vec<u8>> {
    let bad = |m: String| Error::format(path, format!("compressed PixelData ({syntax}): {m}"));
    match syntax {
        "1.2.840.10008.1.2.5" => rle(stream, size, bits).map_err(bad),
        "1.2.840.10008.1.2.4.90" | "1.2.840.10008.1.2.4.91" => {
            jpeg2000(stream, size, bits).map_err(bad)
        }
        _ => jpeg(stream, size, bits).map_err(bad),
    }
}

/// DICOM RLE (PS3.5 annex G): a 64-byte header (segment count, then up to 15 segment offsets),
/// then one PackBits segment per byte of a sample, most significant first.
fn rle(
    stream: &[u8],
    [columns, rows]: [usize; 2],
    bits: u16,
) -> std::result::Result<Vec<u8>, String> {
    let pixels = columns * rows;
    let bytes = usize::from(bits / 8);
    let word = |i: usize| {
        stream
            .get(4 * i..4 * i + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    let count = word(0).ok_or("shorter than the 64-byte RLE header")?;
    if count != bytes {
        return Err(format!(
            "{count} RLE segments for {bits}-bit samples (expected {bytes})"
        ));
    }
    let mut offsets: Vec<usize> = (1..=count).map(|i| word(i).unwrap_or(0)).collect();
    offsets.push(stream.len());
    let mut out = vec![0u8; pixels * bytes];
    for k in 0..count {
        let (start, end) = (offsets[k], offsets[k + 1]);
        if !(64 <= start && start <= end && end <= stream.len()) {
            return Err(format!(
                "RLE segment {k} lies at {start}..{end}, outside the stream"
            ));
        }
        let segment = unpack_bits(&stream[start..end], pixels)
            .ok_or_else(|| format!("RLE segment {k} decodes to fewer than {pixels} bytes"))?;
        // Segment 0 holds the most significant byte; the output is little-endian.
        let at = bytes - 1 - k;
        for (i, &b) in segment.iter().enumerate() {
            out[i * bytes + at] = b;
        }
    }
    Ok(out)
}

/// PackBits: a header byte n, then n + 1 literal bytes (0 ≤ n ≤ 127) or one byte repeated 1 − n
/// times (−127 ≤ n ≤ −1); −128 is nothing. The first `want` bytes, None if it holds fewer.
fn unpack_bits(segment: &[u8], want: usize) -> Option<Vec<u8>> {
    let mut out = Vec::with_capacity(want);
    let mut i = 0;
    while out.len() < want && i < segment.len() {
        let n = segment[i] as i8;
        i += 1;
        match n {
            0..=127 => {
                let run = segment.get(i..i + n as usize + 1)?;
                out.extend_from_slice(run);
                i += run.len();
            }
            -127..=-1 => {
                let b = *segment.get(i)?;
                out.extend(std::iter::repeat_n(b, (1 - n as isize) as usize));
                i += 1;
            }
            -128 => {}
        }
    }
    (out.len() >= want).then(|| {
        out.truncate(want);
        out
    })
}

/// JPEG baseline, extended (8-bit) and lossless through jpeg-decoder: one greyscale component of the
/// slice's size and sample width.
fn jpeg(
    stream: &[u8],
    [columns, rows]: [usize; 2],
    bits: u16,
) -> std::result::Result<Vec<u8>, String> {
    let mut decoder = jpeg_decoder::Decoder::new(stream);
    decoder.read_info().map_err(|e| e.to_string())?;
    let info = decoder.info().ok_or("no JPEG frame header")?;
    let (format_bits, format) = match info.pixel_format {
        jpeg_decoder::PixelFormat::L8 => (8, "8-bit grey"),
        jpeg_decoder::PixelFormat::L16 => (16, "16-bit grey"),
        _ => (0, "colour"),
    };
    if [usize::from(info.width), usize::from(info.height)] != [columns, rows] || format_bits != bits
    {
        return Err(format!(
            "the JPEG stream is {}×{} {format}, the header says {columns}×{rows} of {bits} bits",
            info.width, info.height
        ));
    }
    let bytes = columns * rows * usize::from(bits / 8);
    decoder.set_max_decoding_buffer_size(bytes.max(1 << 20));
    let mut out = decoder.decode().map_err(|e| e.to_string())?;
    if out.len() < bytes {
        return Err(format!(
            "the JPEG stream decodes to {} bytes, {columns}×{rows} of {bits} bits need {bytes}",
            out.len()
        ));
    }
    out.truncate(bytes);
    Ok(out)
}

/// Most tiles a JPEG 2000 frame may declare (a 1×1 tiling of a large image would make the
/// decoder allocate per tile for minutes).
const MAX_TILES: u64 = 1 << 16;

/// JPEG 2000 (a raw codestream, as DICOM stores it) through openjp2: its SIZ marker segment is
/// checked first (one component, the slice's size, no subsampling, a sane tiling, samples
/// that fit), then it is decoded and copied.
fn jpeg2000(
    stream: &[u8],
    [columns, rows]: [usize; 2],
    bits: u16,
) -> std::result::Result<Vec<u8>, String> {
    let siz = Siz::parse(stream)?;
    if [siz.width, siz.height] != [columns as u64, rows as u64] || siz.components != 1 {
        return Err(format!(
            "the JPEG 2000 stream is {}×{} with {} components, the header says {columns}×{rows} grey",
            siz.width, siz.height, siz.components
        ));
    }
    if siz.subsampled || siz.tiles > MAX_TILES || u32::from(siz.precision) > u32::from(bits) {
        return Err(format!(
            "the JPEG 2000 stream has {} tiles, {}-bit samples{} for {bits}-bit pixels",
            siz.tiles,
            siz.precision,
            if siz.subsampled { ", subsampled" } else { "" }
        ));
    }
    let image = jpeg2k::Image::from_bytes(stream).map_err(|e| e.to_string())?;
    let components = image.components();
    let [c] = components else {
        return Err(format!("decodes to {} components", components.len()));
    };
    let data = c.data();
    let pixels = columns * rows;
    if [c.width() as usize, c.height() as usize] != [columns, rows] || data.len() < pixels {
        return Err(format!(
            "decodes to {}×{} ({} samples), the header says {columns}×{rows}",
            c.width(),
            c.height(),
            data.len()
        ));
    }
    let bytes = usize::from(bits / 8);
    let mut out = Vec::with_capacity(pixels * bytes);
    for &v in &data[..pixels] {
        out.extend_from_slice(&v.to_le_bytes()[..bytes]);
    }
    Ok(out)
}

/// What a JPEG 2000 codestream's SIZ marker segment declares.
struct Siz {
    width: u64,
    height: u64,
    components: u16,
    precision: u8,
    subsampled: bool,
    tiles: u64,
}

impl Siz {
    /// SOC (FF4F), then SIZ (FF51): Lsiz, Rsiz, Xsiz, Ysiz, XOsiz, YOsiz, XTsiz, YTsiz, XTOsiz,
    /// YTOsiz, Csiz, then Ssiz, XRsiz, YRsiz per component (ISO 15444-1 A.5.1).
    fn parse(s: &[u8]) -> std::result::Result<Siz, String> {
        if s.get(0..4) != Some(&[0xFF, 0x4F, 0xFF, 0x51]) {
            return Err("not a JPEG 2000 codestream (no SOC and SIZ markers at its start)".into());
        }
        let u32_at = |i: usize| {
            s.get(i..i + 4)
                .map(|b| u64::from(u32::from_be_bytes([b[0], b[1], b[2], b[3]])))
                .ok_or("the SIZ marker segment is cut short")
        };
        let [x, y, x0, y0, tx, ty, tx0, ty0] = [8, 12, 16, 20, 24, 28, 32, 36].map(u32_at);
        let (x, y, x0, y0, tx, ty, tx0, ty0) = (x?, y?, x0?, y0?, tx?, ty?, tx0?, ty0?);
        let components = s
            .get(40..42)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .ok_or("the SIZ marker segment is cut short")?;
        let first = s.get(42..45).ok_or("the SIZ marker segment is cut short")?;
        if x <= x0 || y <= y0 || tx == 0 || ty == 0 || tx0 > x0 || ty0 > y0 {
            return Err(format!(
                "the SIZ marker declares an empty image or tiling ({x}×{y} from {x0},{y0}, tiles {tx}×{ty})"
            ));
        }
        let tiles = (x - tx0).div_ceil(tx) * (y - ty0).div_ceil(ty);
        Ok(Siz {
            width: x - x0,
            height: y - y0,
            components,
            precision: (first[0] & 0x7F) + 1,
            subsampled: first[1] != 1 || first[2] != 1,
            tiles,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packbits_literals_runs_and_no_ops() {
        // 2 literals, a run of 3, a no-op, 1 literal.
        let seg = [1, 10, 11, (-2i8) as u8, 7, 0x80, 0, 9];
        assert_eq!(unpack_bits(&seg, 6), Some(vec![10, 11, 7, 7, 7, 9]));
        assert_eq!(unpack_bits(&seg, 7), None);
        assert_eq!(unpack_bits(&[5, 1, 2], 3), None, "a literal run cut short");
    }

    #[test]
    fn rle_segments_are_the_sample_bytes_most_significant_first() {
        // Two 16-bit pixels 0x1234, 0xABCD: segment 0 the high bytes, segment 1 the low.
        let mut s = vec![0u8; 64];
        s[0] = 2;
        s[4] = 64;
        s[8] = 67;
        s.extend([1, 0x12, 0xAB, 1, 0x34, 0xCD]);
        assert_eq!(rle(&s, [2, 1], 16).unwrap(), vec![0x34, 0x12, 0xCD, 0xAB]);
        s[8] = 200;
        assert!(rle(&s, [2, 1], 16).unwrap_err().contains("outside"));
        s[0] = 1;
        assert!(rle(&s, [2, 1], 16).unwrap_err().contains("segments"));
    }
}
