//! Files on the ground floor: reading inputs (regular files only, each recorded so that no
//! output overwrites one) and writing outputs without ever losing or corrupting a file. Every
//! reader, writer, transfer-function loader and figure goes through here.
//!
//! - Inputs are read through [`read_file`] or [`read_prefix`], which refuse anything but a
//!   regular file and record it while [`collecting_sources`] is.
//! - Every output goes to a temporary file created exclusively, under an unpredictable name, in
//!   the output's folder (the `tempfile` crate), synced, then renamed into place: a failure or a
//!   concurrent run never leaves a partial or mixed file, and a link planted under a guessable name
//!   cannot redirect the write. A temporary file is removed when its write fails.
//! - A two-file output (a MetaImage `.mhd` header and its data file) is published so that one
//!   rename commits it ([`publish_pair`]): the data file is written and synced first, then, holding
//!   an advisory lock on the folder so concurrent publishers take turns, it is renamed to the first
//!   free name (`o.raw`, `o.1.raw`, …: never over a file), the folder synced, the header written
//!   naming it and renamed over the old header, the folder synced again, and only then the old
//!   header's data file removed. At every instant, a kill included, the header at the output path
//!   names a whole data file: the old pair's or the new one's. A kill can leave behind only files
//!   no header names (a `.NAME.*.tmp` temporary, a data file placed but not yet named, an old data
//!   file not yet removed).
//! - [`check_not_input`] refuses an output that is one of the run's input files, before any work.
//! - Temporary files in flight are registered, so that [`remove_temporaries`] (the CLI calls it on
//!   SIGINT, SIGTERM and SIGHUP) removes them; it waits for a publish in progress to finish first,
//!   so an interrupt never leaves a pair half-renamed or an old data file set aside.

use std::fs::File;
use std::io::{Read, Write};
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

    /// Renames it to `path` only if nothing is there (the caller holds [`PUBLISH`]); on failure
    /// gives it back, still staged.
    fn persist_new(mut self, path: &Path) -> std::result::Result<(), (Staged, std::io::Error)> {
        let file = self.0.take().expect("a staged file");
        let tmp = file.path().to_path_buf();
        match file.persist_noclobber(path) {
            Ok(_) => {
                live().retain(|p| *p != tmp);
                Ok(())
            }
            Err(e) => {
                self.0 = Some(e.file);
                Err((self, e.error))
            }
        }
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

/// A new temporary file beside `path`, created exclusively as `.NAME.XXXXXX{suffix}`, with the
/// mode any new file gets (0666 less the umask: 0644 under the usual 022), which it keeps when
/// renamed into place (tempfile's own 0600 made every output unreadable to anyone else).
fn temp_beside(path: &Path, suffix: &str) -> Result<tempfile::NamedTempFile> {
    let (dir, name) = split(path)?;
    let prefix = format!(".{name}.");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(suffix);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    builder.tempfile_in(dir).map_err(|e| Error::io(path, e))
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

/// A two-file output: a header naming its data file, whose name is chosen as it is published.
pub(crate) struct Pair<'a> {
    pub header: &'a Path,
    /// The names to try for the data file, in order; the first that is free is taken.
    pub data_names: &'a dyn Fn(usize) -> PathBuf,
    /// The header's bytes, given the data file's name.
    pub header_bytes: &'a dyn Fn(&str) -> Vec<u8>,
    /// The data file that the header now at `header` names, where this writer made it: removed
    /// once the new pair is in place.
    pub replaced: &'a dyn Fn() -> Option<PathBuf>,
}

/// How many data file names [`publish_pair`] tries before giving up.
const DATA_NAMES: usize = 1000;

/// Publishes `pair` with `data` as its data file's bytes; see the module docs. The one rename
/// that commits is the header's: until it, the old header (if any) names its old, untouched data
/// file; after it, the new header names a data file that was already complete and synced.
pub(crate) fn publish_pair(pair: &Pair, data: &Payload) -> Result<()> {
    let header = pair.header;
    let mut new_data = staged(&(pair.data_names)(0), |w| data.copy_to(w))?;
    let (dir, _) = split(header)?;
    let folder = std::fs::File::open(dir).map_err(|e| Error::io(dir, e))?;
    folder.lock().map_err(|e| Error::io(dir, e))?;
    let _publish = publishing();
    let replaced = (pair.replaced)();
    // The data file goes in under a name nothing holds (never replacing a file).
    let mut placed = None;
    for i in 0..DATA_NAMES {
        let name = (pair.data_names)(i);
        match new_data.persist_new(&name) {
            Ok(()) => {
                placed = Some(name);
                break;
            }
            Err((file, e)) if e.kind() == std::io::ErrorKind::AlreadyExists => new_data = file,
            Err((_, e)) => return Err(Error::io(&name, e)),
        }
    }
    let data_path = placed.ok_or_else(|| {
        Error::format(
            header,
            format!("no free name for its data file among {DATA_NAMES} tried"),
        )
    })?;
    let file_name = data_path.file_name().unwrap_or_default().to_string_lossy();
    let place_header = || -> Result<()> {
        folder.sync_all().map_err(|e| Error::io(dir, e))?;
        let new_header = staged(header, |w| w.write_all(&(pair.header_bytes)(&file_name)))?;
        new_header.persist(header).map_err(|e| Error::io(header, e))
    };
    if let Err(e) = place_header() {
        // Nothing names the new data file: the old pair stands as it was.
        let _ = std::fs::remove_file(&data_path);
        return Err(e);
    }
    folder.sync_all().map_err(|e| Error::io(dir, e))?;
    if let Some(old) = replaced.filter(|old| *old != data_path) {
        let _ = std::fs::remove_file(old);
    }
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
/// `inputs` (every file a reader opened: see [`crate::io::read_with_sources`]), comparing the files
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

std::thread_local! {
    /// The files read since [`read_with_sources`] started collecting (None: not collecting).
    static SOURCES: std::cell::RefCell<Option<Vec<PathBuf>>> = const { std::cell::RefCell::new(None) };
}

/// Reads a whole input file: only a regular file (a device or FIFO would be read forever or
/// block), recorded for [`collecting_sources`]. Every reader reads its files through this.
pub fn read_file(path: &Path) -> Result<Vec<u8>> {
    read_prefix(path, u64::MAX)
}

/// An input that exists but cannot be read is bad input, like a malformed one (exit 2); a
/// missing one stays an I/O error of kind NotFound (also exit 2 in the CLI).
pub(crate) fn input_error(path: &Path, e: std::io::Error) -> Error {
    match e.kind() {
        std::io::ErrorKind::PermissionDenied => Error::format(path, format!("cannot be read: {e}")),
        _ => Error::io(path, e),
    }
}

/// As [`read_file`], reading at most the first `limit` bytes: for a reader that knows from the
/// header how much of a file it needs (a 10 GiB file declaring 8³ voxels is not loaded whole).
pub(crate) fn read_prefix(path: &Path, limit: u64) -> Result<Vec<u8>> {
    regular(path)?;
    SOURCES.with(|s| {
        if let Some(list) = s.borrow_mut().as_mut() {
            list.push(path.to_path_buf());
        }
    });
    let file = File::open(path).map_err(|e| input_error(path, e))?;
    let len = file.metadata().map_err(|e| input_error(path, e))?.len();
    let mut out = Vec::with_capacity(len.min(limit) as usize);
    file.take(limit)
        .read_to_end(&mut out)
        .map_err(|e| input_error(path, e))?;
    Ok(out)
}

/// The length of an input file.
pub(crate) fn file_len(path: &Path) -> Result<u64> {
    Ok(std::fs::metadata(path)
        .map_err(|e| input_error(path, e))?
        .len())
}

/// Refuses anything but a regular file (following links) as data.
pub(crate) fn regular(path: &Path) -> Result<()> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if meta.is_file() {
        Ok(())
    } else if meta.is_dir() {
        Err(Error::format(path, "is a folder, not a data file"))
    } else {
        Err(Error::format(
            path,
            "is not a regular file (a device, FIFO or socket cannot be read as data)",
        ))
    }
}

/// Runs `read`, also returning every file it read through [`read_file`] and [`read_prefix`]
/// (starting with `path`): what an output must not overwrite ([`check_not_input`]).
pub(crate) fn collecting_sources<T>(
    path: &Path,
    read: impl FnOnce() -> Result<T>,
) -> Result<(T, Vec<PathBuf>)> {
    SOURCES.with(|s| *s.borrow_mut() = Some(vec![path.to_path_buf()]));
    let out = read();
    let sources = SOURCES.with(|s| s.borrow_mut().take()).unwrap_or_default();
    out.map(|v| (v, sources))
}
