//! Reading volumes and writing light volumes. Every reader checks declared sizes against the
//! data actually present before allocating, and names the file in every error.

pub mod nifti;
pub mod nrrd;
pub mod raw;

use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::volume::Volume;

/// Reads a volume, choosing the format by content (NRRD magic) or extension.
pub fn read(path: &Path) -> Result<Volume> {
    let mut magic = [0u8; 4];
    let mut file = File::open(path).map_err(|e| Error::io(path, e))?;
    let got = read_up_to(&mut file, &mut magic).map_err(|e| Error::io(path, e))?;
    if &magic[..got] == b"NRRD" {
        return nrrd::read(path);
    }
    let name = path.to_string_lossy().to_ascii_lowercase();
    if name.ends_with(".nii") || name.ends_with(".nii.gz") || name.ends_with(".hdr") {
        return nifti::read(path);
    }
    if path.is_dir() {
        return Err(Error::format(path, "is a directory, not a volume file"));
    }
    Err(Error::format(
        path,
        "unrecognised format: expected NRRD (magic \"NRRD000x\") or NIfTI (.nii, .nii.gz, .hdr); for headerless data give --raw-dims and --raw-type",
    ))
}

fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

/// Inflates at most `limit` bytes of a gzip stream: a stream that lies about its size is never
/// inflated further than the caller can use.
pub(crate) fn inflate_at_most(path: &Path, compressed: &[u8], limit: usize) -> Result<Vec<u8>> {
    let mut out = Vec::with_capacity(limit.min(compressed.len().saturating_mul(64)));
    flate2::read::MultiGzDecoder::new(compressed)
        .take(limit as u64)
        .read_to_end(&mut out)
        .map_err(|e| Error::format(path, format!("corrupt gzip data: {e}")))?;
    Ok(out)
}

/// Inflates a gzip stream that must hold exactly `expected` bytes, refusing more without
/// inflating past `expected + 1`.
pub(crate) fn inflate_exact(path: &Path, compressed: &[u8], expected: usize) -> Result<Vec<u8>> {
    let out = inflate_at_most(path, compressed, expected + 1)?;
    match out.len().cmp(&expected) {
        std::cmp::Ordering::Equal => Ok(out),
        std::cmp::Ordering::Less => Err(Error::format(
            path,
            format!(
                "gzip data inflates to {} bytes, the header declares {expected}",
                out.len()
            ),
        )),
        std::cmp::Ordering::Greater => Err(Error::format(
            path,
            format!("gzip data inflates past the {expected} bytes the header declares"),
        )),
    }
}

/// Inflates the first `needed` bytes of a gzip stream that must hold at least that many (NIfTI
/// allows trailing extensions).
pub(crate) fn inflate_exact_or_more(
    path: &Path,
    compressed: &[u8],
    needed: usize,
) -> Result<Vec<u8>> {
    let out = inflate_at_most(path, compressed, needed)?;
    if out.len() < needed {
        return Err(Error::format(
            path,
            format!(
                "truncated: gzip data inflates to {} bytes, the header declares {needed}",
                out.len()
            ),
        ));
    }
    Ok(out)
}

/// Writes a file atomically: the bytes go to a temporary file beside `path`, renamed into place
/// only once complete, so a failure never leaves a partial output.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| Error::format(path, "output path has no file name"))?;
    let tmp: PathBuf = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let file = File::create(&tmp)?;
        let mut out = std::io::BufWriter::new(file);
        write(&mut out)?;
        let file = out.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}
