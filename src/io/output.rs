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
//! - Temporary files in flight are registered, so that [`remove_temporaries`] (the CLI calls it on
//!   SIGINT, SIGTERM and SIGHUP) removes them; it waits for a publish in progress to finish first,
//!   so an interrupt never leaves a pair half-renamed or an old data file set aside.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::error::{Error, Result};

/// Temporary files being written, by every thread.
static LIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
/// Held while files are renamed into place (and while [`remove_temporaries`] runs).
static PUBLISH: Mutex<()> = Mutex::new(());

fn live() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    LIVE.lock().unwrap_or_else(|e| e.into_inner())
}

fn publishing() -> std::sync::MutexGuard<'static, ()> {
    PUBLISH.lock().unwrap_or_else(|e| e.into_inner())
}

/// Removes every temporary file still being written, after any publish in progress: for a
/// signal handler that is about to end the process. Returns how many it removed.
pub fn remove_temporaries() -> usize {
    let _publish = publishing();
    let mut live = live();
    let n = live.len();
    for path in live.drain(..) {
        let _ = std::fs::remove_file(path);
    }
    n
}

/// A temporary file registered in [`LIVE`] while it exists.
struct Staged(Option<tempfile::NamedTempFile>);

impl Staged {
    fn new(file: tempfile::NamedTempFile) -> Staged {
        live().push(file.path().to_path_buf());
        Staged(Some(file))
    }

    fn file(&mut self) -> &mut tempfile::NamedTempFile {
        self.0.as_mut().expect("a staged file")
    }

    /// Renames it to `path` (the caller holds [`PUBLISH`]).
    fn persist(mut self, path: &Path) -> std::io::Result<()> {
        let file = self.0.take().expect("a staged file");
        let tmp = file.path().to_path_buf();
        let result = file.persist(path).map(|_| ()).map_err(|e| e.error);
        // Persisted or removed by the failed persist's drop: no longer in flight either way.
        live().retain(|p| *p != tmp);
        result
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if let Some(file) = self.0.take() {
            let tmp = file.path().to_path_buf();
            drop(file);
            live().retain(|p| *p != tmp);
        }
    }
}

/// The folder and file name of an output path.
pub(crate) fn split(path: &Path) -> Result<(&Path, String)> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| Error::format(path, "output path has no file name"))?;
    Ok((dir, name.to_string_lossy().into_owned()))
}

/// A new temporary file beside `path`, created exclusively as `.NAME.XXXXXX{suffix}`.
fn temp_beside(path: &Path, suffix: &str) -> Result<tempfile::NamedTempFile> {
    let (dir, name) = split(path)?;
    tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(suffix)
        .tempfile_in(dir)
        .map_err(|e| Error::io(path, e))
}

/// A complete, synced temporary file beside `path` holding what `write` wrote; removed when
/// dropped unless persisted.
fn staged(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<Staged> {
    let mut tmp = Staged::new(temp_beside(path, ".tmp")?);
    (|| {
        let mut out = std::io::BufWriter::new(tmp.file().as_file_mut());
        write(&mut out)?;
        out.flush()?;
        drop(out);
        tmp.file().as_file().sync_all()
    })()
    .map_err(|e| Error::io(path, e))?;
    Ok(tmp)
}

/// Checks that `path` can be written, before the work that produces it: its folder exists and
/// takes a temporary file of the name a write would use (a missing or read-only folder, or a name
/// too long for the temporary file, is found now, not after the computation).
pub fn probe_output(path: &Path) -> Result<()> {
    split(path)?;
    if std::fs::metadata(path).is_ok_and(|m| m.is_dir()) {
        return Err(Error::format(path, "is a folder; name an output file"));
    }
    temp_beside(path, ".tmp").map(drop)
}

/// Writes a file atomically: see the module docs.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let tmp = staged(path, write)?;
    let _publish = publishing();
    tmp.persist(path).map_err(|e| Error::io(path, e))
}

/// Publishes `header` and its data file `data` (in the same folder) as a pair: see the module
/// docs.
pub fn write_pair(
    header: &Path,
    header_bytes: &[u8],
    data: &Path,
    data_bytes: &[u8],
) -> Result<()> {
    publish_pair(header, header_bytes, data, &Payload::Bytes(data_bytes))
}

/// The sample bytes a writer puts after its header: in memory, or the first `len` bytes of a
/// file (a bricked run's output, [`super::bricked::BrickedOutput`]).
pub(crate) enum Payload<'a> {
    Bytes(&'a [u8]),
    File(&'a std::fs::File, u64),
}

impl Payload<'_> {
    pub(crate) fn len(&self) -> u64 {
        match self {
            Payload::Bytes(b) => b.len() as u64,
            Payload::File(_, len) => *len,
        }
    }

    /// Writes the bytes to `out`, reading a file's from its start.
    pub(crate) fn copy_to(&self, out: &mut dyn Write) -> std::io::Result<()> {
        match self {
            Payload::Bytes(b) => out.write_all(b),
            Payload::File(file, len) => {
                use std::io::{Read, Seek};
                let mut file: &std::fs::File = file;
                file.seek(std::io::SeekFrom::Start(0))?;
                let copied = std::io::copy(&mut file.take(*len), out)?;
                if copied == *len {
                    Ok(())
                } else {
                    Err(std::io::Error::new(
                        std::io::ErrorKind::UnexpectedEof,
                        format!("staged data ended after {copied} of {len} bytes"),
                    ))
                }
            }
        }
    }
}

/// As [`write_pair`], the data file's bytes from `data_bytes`.
pub(crate) fn publish_pair(
    header: &Path,
    header_bytes: &[u8],
    data: &Path,
    data_bytes: &Payload,
) -> Result<()> {
    let new_data = staged(data, |w| data_bytes.copy_to(w))?;
    let new_header = staged(header, |w| w.write_all(header_bytes))?;
    let (dir, _) = split(header)?;
    let folder = std::fs::File::open(dir).map_err(|e| Error::io(dir, e))?;
    folder.lock().map_err(|e| Error::io(dir, e))?;
    let _publish = publishing();
    // What is at `data` now is kept aside until the header is in place.
    let kept = match std::fs::symlink_metadata(data) {
        Ok(_) => {
            let aside = temp_beside(data, ".old")?.into_temp_path();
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
        return Err(Error::io(data, e));
    }
    if let Err(e) = new_header.persist(header) {
        let _ = std::fs::remove_file(data);
        restore(kept);
        return Err(Error::io(header, e));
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
