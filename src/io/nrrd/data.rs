//! Where a NRRD's data lies and how much of it there is: line and byte skips, raw lengths
//! (checked from the file's length before reading), and inflating past a byte skip.

use std::path::Path;

use super::{Encoding, Header};
use crate::error::{Error, Result};

/// For raw data after `start` in a file of `len` bytes: take_raw's "more data than declared"
/// error, decided from the length alone. Other encodings and layouts are left to the reader.
pub(super) fn refuse_long_raw(path: &Path, header: &Header, len: u64, start: u64) -> Result<()> {
    let (Some(ty), Some(sizes), Some(Encoding::Raw)) = (header.ty, &header.sizes, header.encoding)
    else {
        return Ok(());
    };
    if header.line_skip != 0 || header.byte_skip < 0 {
        return Ok(());
    }
    let needed = sizes
        .iter()
        .try_fold(ty.size() as u64, |n, &s| n.checked_mul(s as u64));
    let data = len.saturating_sub(start + header.byte_skip as u64);
    match needed {
        Some(needed) if data > needed => Err(Error::format(
            path,
            format!(
                "holds {data} bytes of data, more than the {needed} that sizes and type declare"
            ),
        )),
        _ => Ok(()),
    }
}

pub(super) fn skip_lines<'a>(path: &Path, data: &'a [u8], lines: usize) -> Result<&'a [u8]> {
    let mut rest = data;
    for i in 0..lines {
        let nl = rest.iter().position(|&b| b == b'\n').ok_or_else(|| {
            Error::format(
                path,
                format!("\"line skip: {lines}\" but the data ends after {i} lines"),
            )
        })?;
        rest = &rest[nl + 1..];
    }
    Ok(rest)
}

pub(super) fn take_raw<'a>(
    path: &Path,
    data: &'a [u8],
    byte_skip: i64,
    needed: usize,
) -> Result<&'a [u8]> {
    let data = if byte_skip == -1 {
        if data.len() < needed {
            return Err(short(path, data.len(), needed));
        }
        &data[data.len() - needed..]
    } else {
        let skip = byte_skip as usize;
        if data.len() < skip {
            return Err(Error::format(
                path,
                format!("\"byte skip: {skip}\" passes the end of the data"),
            ));
        }
        &data[skip..]
    };
    match data.len().cmp(&needed) {
        std::cmp::Ordering::Equal => Ok(data),
        std::cmp::Ordering::Less => Err(short(path, data.len(), needed)),
        std::cmp::Ordering::Greater => Err(Error::format(
            path,
            format!(
                "holds {} bytes of data, more than the {needed} that sizes and type declare",
                data.len()
            ),
        )),
    }
}

pub(super) fn short(path: &Path, got: usize, needed: usize) -> Error {
    Error::format(
        path,
        format!("truncated: {got} bytes of data, sizes and type declare {needed}"),
    )
}

pub(super) fn skip_bytes_then_inflate(
    path: &Path,
    data: &[u8],
    byte_skip: i64,
    needed: usize,
) -> Result<Vec<u8>> {
    if byte_skip == -1 {
        return Err(Error::format(
            path,
            "\"byte skip: -1\" is only defined for raw encoding",
        ));
    }
    // The skipped bytes are inflated and dropped as they come, never held.
    crate::io::inflate_exact_after(
        path,
        data,
        byte_skip as usize,
        needed,
        crate::io::Codec::Gzip,
    )
}
