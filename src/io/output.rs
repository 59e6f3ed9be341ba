//! Writing outputs without ever losing or corrupting a file.
//!
//! - Every output goes to a temporary file created exclusively, under an unpredictable name, in
//!   the output's folder (the `tempfile` crate), synced, then renamed into place: a failure or a
//!   concurrent run never leaves a partial or mixed file, and a link planted under a guessable name
//!   cannot redirect the write. A temporary file is removed when its write fails.
//! - A two-file output (a MetaImage `.mhd` header and its data file) is published as a pair: both
//!   are written first; then, holding an advisory lock on the folder so concurrent publishers take
//!   turns, the data file is renamed into place (what was there kept aside) and the header after
//!   it. If the header cannot be placed, the new data file is removed and the old one restored.
//! - [`check_not_input`] refuses an output that is one of the run's input files, before any work.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The folder and file name of an output path.
fn split(path: &Path) -> Result<(&Path, String)> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| Error::format(path, "output path has no file name"))?;
    Ok((dir, name.to_string_lossy().into_owned()))
}

/// A complete, synced temporary file beside `path` holding what `write` wrote; removed when
/// dropped unless persisted.
fn staged(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<tempfile::NamedTempFile> {
    let (dir, name) = split(path)?;
    let mut tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        .tempfile_in(dir)
        .map_err(|e| Error::io(path, e))?;
    (|| {
        let mut out = std::io::BufWriter::new(tmp.as_file_mut());
        write(&mut out)?;
        out.flush()?;
        drop(out);
        tmp.as_file().sync_all()
    })()
    .map_err(|e| Error::io(path, e))?;
    Ok(tmp)
}

/// Writes a file atomically: see the module docs.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let tmp = staged(path, write)?;
    tmp.persist(path).map_err(|e| Error::io(path, e.error))?;
    Ok(())
}

/// Publishes `header` and its data file `data` (in the same folder) as a pair: see the module
/// docs.
pub fn write_pair(
    header: &Path,
    header_bytes: &[u8],
    data: &Path,
    data_bytes: &[u8],
) -> Result<()> {
    let new_data = staged(data, |w| w.write_all(data_bytes))?;
    let new_header = staged(header, |w| w.write_all(header_bytes))?;
    let (dir, _) = split(header)?;
    let folder = std::fs::File::open(dir).map_err(|e| Error::io(dir, e))?;
    folder.lock().map_err(|e| Error::io(dir, e))?;
    // What is at `data` now is kept aside until the header is in place.
    let kept = match std::fs::symlink_metadata(data) {
        Ok(_) => {
            let (_, name) = split(data)?;
            let aside = tempfile::Builder::new()
                .prefix(&format!(".{name}."))
                .suffix(".old")
                .tempfile_in(dir)
                .map_err(|e| Error::io(data, e))?
                .into_temp_path();
            std::fs::rename(data, &aside).map_err(|e| Error::io(data, e))?;
            Some(aside)
        }
        Err(_) => None,
    };
    let restore = |kept: Option<tempfile::TempPath>| {
        if let Some(aside) = kept {
            let _ = aside.persist(data);
        }
    };
    if let Err(e) = new_data.persist(data) {
        restore(kept);
        return Err(Error::io(data, e.error));
    }
    if let Err(e) = new_header.persist(header) {
        let _ = std::fs::remove_file(data);
        restore(kept);
        return Err(Error::io(header, e.error));
    }
    // Dropping the kept file's path removes it: the pair is the new one.
    drop(kept);
    Ok(())
}

/// Identity of an existing file: (device, inode) where the platform has them, else its
/// canonical path.
#[derive(Debug, PartialEq, Eq)]
enum Identity {
    #[cfg(unix)]
    Inode(u64, u64),
    #[cfg(not(unix))]
    Path(PathBuf),
}

fn identity(path: &Path) -> Option<Identity> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let m = std::fs::metadata(path).ok()?;
        Some(Identity::Inode(m.dev(), m.ino()))
    }
    #[cfg(not(unix))]
    {
        Some(Identity::Path(std::fs::canonicalize(path).ok()?))
    }
}

/// Refuses `outputs` (the files a write would create or replace) when any of them is one of
/// `inputs` (every file a reader opened: see [`super::read_with_sources`]), comparing the files
/// themselves, so a link, `..` or a hard link to an input is caught too.
pub fn check_not_input(outputs: &[PathBuf], inputs: &[PathBuf]) -> Result<()> {
    for out in outputs {
        let Some(id) = identity(out) else { continue };
        if let Some(input) = inputs.iter().find(|i| identity(i).as_ref() == Some(&id)) {
            return Err(Error::format(
                out,
                format!(
                    "is an input of this run ({}); writing it would destroy the input, choose another output name",
                    input.display()
                ),
            ));
        }
    }
    Ok(())
}
