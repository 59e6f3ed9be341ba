//! Finding a folder's slices: every file (or a `DICOMDIR`'s references), sorted into series,
//! with the images that belong to no volume (scouts at another orientation) set aside.

use super::*;

/// The DICOM slices of `dir` (files with the DICM magic; others are counted and skipped).
pub(super) fn scan(dir: &Path) -> Result<Directory> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let (mut paths, mut folders): (Vec<PathBuf>, Vec<String>) = (Vec::new(), Vec::new());
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let path = entry.path();
        if path.is_file() {
            paths.push(path);
        } else if path.is_dir() {
            folders.push(entry.file_name().to_string_lossy().into_owned());
        }
    }
    if paths.is_empty() && !folders.is_empty() {
        folders.sort();
        let shown: Vec<&str> = folders.iter().take(5).map(String::as_str).collect();
        let more = if folders.len() > 5 { ", …" } else { "" };
        return Err(Error::format(
            dir,
            format!(
                "holds no files, only {} folder{} ({}{more}): give the folder of one series, or \
                 the one holding the export's DICOMDIR",
                folders.len(),
                if folders.len() == 1 { "" } else { "s" },
                shown.join(", ")
            ),
        ));
    }
    paths.sort();
    // A DICOMDIR index and no slices beside it (they are in its subfolders): the files it
    // references.
    let index = dir.join("DICOMDIR");
    let dicomdir = paths.contains(&index);
    let mut unreadable = Vec::new();
    if dicomdir && paths.len() == 1 {
        let missing;
        (paths, missing) = referenced_files(&index)?;
        unreadable.extend(missing);
    }
    let mut slices = Vec::new();
    let mut skipped = 0;
    let mut others: BTreeMap<&'static str, usize> = BTreeMap::new();
    for path in paths {
        if path.file_name().is_some_and(|n| n == "DICOMDIR") {
            skipped += 1;
            continue;
        }
        // Whatever is wrong with one file (unreadable, truncated, corrupt, a syntax we do not
        // read) fails only its own series' read: set aside with the series it names, if any.
        match has_dicm_magic(&path).map(|dicom| dicom.then(|| slice_header(&path))) {
            Ok(None) => skipped += 1,
            Ok(Some(Ok(Found::Slices(found)))) => slices.extend(found),
            Ok(Some(Ok(Found::Other(kind)))) => *others.entry(kind).or_default() += 1,
            Ok(Some(Err(error))) | Err(error) => unreadable.push(Unreadable {
                series: series_of_unreadable(&path),
                path,
                error,
            }),
        }
    }
    let scouts = drop_other_orientations(&mut slices);
    if scouts > 0 {
        *others.entry(OTHER_ORIENTATION).or_default() += scouts;
    }
    if slices.is_empty() && !unreadable.is_empty() {
        // Nothing else to read: the first unreadable file says why.
        return Err(unreadable.swap_remove(0).error);
    }
    if slices.is_empty() {
        let found = if !others.is_empty() {
            format!(
                "holds no image slices of a volume, only {}",
                others
                    .iter()
                    .map(|(k, n)| format!("{k}: {}", files(*n)))
                    .collect::<Vec<_>>()
                    .join("; ")
            )
        } else if dicomdir {
            "holds a DICOMDIR index whose records reference no image slices".to_string()
        } else {
            format!("holds no DICOM files (no \"DICM\" at byte 128 in any of its {skipped} files)")
        };
        return Err(Error::format(dir, found));
    }
    Ok(Directory {
        path: dir.to_path_buf(),
        slices,
        skipped,
        others,
        unreadable,
    })
}

/// The SeriesInstanceUID a file that could not be read as a slice names, where its bytes show
/// it (see [`top_level_text`]; a deflated data set is inflated as far as the header prefix).
fn series_of_unreadable(path: &Path) -> Option<String> {
    let (bytes, _) = read_dicom_prefix(path, HEADER_PREFIX).ok()?;
    let (at, syntax) = meta_group(path, &bytes, bytes.len()).ok()??;
    let series = (0x0020, 0x000E);
    let uid = match syntax.as_str() {
        "1.2.840.10008.1.2" => top_level_text(&bytes, at, false, false, series),
        "1.2.840.10008.1.2.2" => top_level_text(&bytes, at, true, true, series),
        DEFLATED => {
            use std::io::Read;
            let mut inflated = Vec::new();
            let mut decoder = flate2::read::DeflateDecoder::new(&bytes[at..]).take(HEADER_PREFIX);
            // A stream cut short still gives what it inflated.
            let _ = decoder.read_to_end(&mut inflated);
            top_level_text(&inflated, 0, true, false, series)
        }
        "" => None,
        _ => top_level_text(&bytes, at, true, false, series),
    };
    uid.filter(|uid| !uid.is_empty())
}

/// "1 file", "2 files".
pub fn files(n: usize) -> String {
    format!("{n} file{}", if n == 1 { "" } else { "s" })
}

/// How [`Directory::others`] counts slices dropped by [`drop_other_orientations`].
pub(super) const OTHER_ORIENTATION: &str =
    "images at another orientation than their series (scouts)";

/// Drops, per series, the slices whose ImageOrientationPatient differs from that of most of the
/// series (scouts filed in the series they locate): only where most is more than half and at
/// least two slices, so a series split evenly between orientations is still refused by name
/// when read. Returns how many were dropped.
pub(super) fn drop_other_orientations(slices: &mut Vec<Slice>) -> usize {
    let before = slices.len();
    let mut keep = vec![true; before];
    let series: std::collections::BTreeSet<String> =
        slices.iter().map(|s| s.series.clone()).collect();
    for uid in &series {
        let members: Vec<usize> = (0..before).filter(|&i| &slices[i].series == uid).collect();
        let alike =
            |i: usize, j: usize| close(&slices[i].orientation, &slices[j].orientation, 1e-4);
        let count = |i: usize| members.iter().filter(|&&j| alike(i, j)).count();
        let Some(&most) = members.iter().max_by_key(|&&i| count(i)) else {
            continue;
        };
        let n = count(most);
        if n < members.len() && n >= 2 && 2 * n > members.len() {
            for &i in &members {
                keep[i] = alike(i, most);
            }
        }
    }
    let mut flags = keep.into_iter();
    slices.retain(|_| flags.next().unwrap_or(true));
    before - slices.len()
}

/// The files a DICOMDIR's directory records reference (ReferencedFileID: path components
/// relative to the DICOMDIR's folder), in record order, each once; a reference that leaves the
/// folder is refused. A referenced file that is not there (a folder left off a copy) is
/// returned apart, as unreadable in the series of the SERIES record before it, so that it
/// fails only that series' read.
pub(super) fn referenced_files(index: &Path) -> Result<(Vec<PathBuf>, Vec<Unreadable>)> {
    let obj = open(index, false)?;
    let root = index.parent().unwrap_or(Path::new("."));
    let records = obj
        .element_opt(tags::DIRECTORY_RECORD_SEQUENCE)
        .ok()
        .flatten()
        .and_then(|e| e.items())
        .ok_or_else(|| Error::format(index, "has no DirectoryRecordSequence"))?;
    let (mut files, mut seen) = (Vec::new(), std::collections::HashSet::new());
    let (mut missing, mut series) = (Vec::new(), None);
    let text = |record: &dicom_object::InMemDicomObject, tag| {
        let e = record.element_opt(tag).ok().flatten()?;
        let s = e.to_str().ok()?;
        Some(s.trim_end_matches(['\0', ' ']).trim().to_string())
    };
    for record in records {
        if text(record, tags::DIRECTORY_RECORD_TYPE).as_deref() == Some("SERIES") {
            series = text(record, tags::SERIES_INSTANCE_UID).filter(|s| !s.is_empty());
        }
        let Some(id) = record.element_opt(tags::REFERENCED_FILE_ID).ok().flatten() else {
            continue; // patient, study and series records reference no file
        };
        let parts = id
            .to_multi_str()
            .map_err(|e| Error::format(index, format!("ReferencedFileID: {e}")))?;
        let mut path = root.to_path_buf();
        for part in parts.iter().map(|p| p.trim_end_matches(['\0', ' ']).trim()) {
            if part.is_empty() || part == "." || part == ".." || part.contains(['/', '\\']) {
                return Err(Error::format(
                    index,
                    format!("ReferencedFileID {parts:?} does not name a file below its folder"),
                ));
            }
            path.push(part);
        }
        if !seen.insert(path.clone()) {
            continue;
        }
        if path.is_file() {
            files.push(path);
        } else {
            missing.push(Unreadable {
                error: Error::format(
                    &path,
                    format!("is referenced by {}, but is not there", index.display()),
                ),
                path,
                series: series.clone(),
            });
        }
    }
    Ok((files, missing))
}

pub(super) fn has_dicm_magic(path: &Path) -> Result<bool> {
    let mut head = [0u8; 132];
    let mut file = std::fs::File::open(path).map_err(|e| crate::io::input_error(path, e))?;
    let got = crate::io::read_up_to(&mut file, &mut head).map_err(|e| Error::io(path, e))?;
    Ok(missing_prefix(&head[..got]).is_some())
}

/// How many bytes a DICOM file lacks before what dicom-rs reads (a 128-byte preamble, then
/// "DICM"): 0 for a standard file; 128 for one that starts with "DICM"; 132 for one that starts
/// with its file meta group, (0002,0000) UL. SimpleITK (GDCM) reads both kinds. None: not a
/// DICOM file with a file meta group.
pub(super) fn missing_prefix(head: &[u8]) -> Option<usize> {
    if head.len() >= 132 && &head[128..132] == b"DICM" {
        Some(0)
    } else if head.starts_with(b"DICM") {
        Some(128)
    } else if head.starts_with(&[0x02, 0x00, 0x00, 0x00, b'U', b'L']) {
        Some(132)
    } else {
        None
    }
}

/// The first `limit` bytes of `path` as dicom-rs expects them, with the preamble (and magic)
/// the file lacks put in front, and how many bytes were put there.
pub(super) fn read_dicom_prefix(path: &Path, limit: u64) -> Result<(Vec<u8>, usize)> {
    let bytes = crate::io::read_prefix(path, limit)?;
    let missing = missing_prefix(&bytes).unwrap_or(0);
    if missing == 0 {
        return Ok((bytes, 0));
    }
    let mut out = vec![0u8; 128];
    if missing == 132 {
        out.extend_from_slice(b"DICM");
    }
    out.extend_from_slice(&bytes);
    Ok((out, missing))
}
