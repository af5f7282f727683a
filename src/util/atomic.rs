//! The one atomic file writer: everything that writes a finished output goes through
//! [`write_atomic`], so an interrupted run never leaves a half-written file where a finished
//! one used to be.

use std::fs::{self, File, OpenOptions};
use std::io::{ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Distinguishes temp files of concurrent writers within one process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Writes `bytes` to `path` atomically: the bytes go to a temp file in the same directory,
/// which is flushed to disk and then renamed over `path`. Readers see either the old content
/// or the new, never a mix; on failure the temp file is removed. Errors name the path.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> crate::Result<()> {
    let file_name = path.file_name().ok_or_else(|| {
        crate::Error::io(
            "write",
            path,
            std::io::Error::new(ErrorKind::InvalidInput, "path has no file name"),
        )
    })?;
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };

    let (tmp_path, file) = create_temp(&dir, &file_name.to_string_lossy())?;
    let result = fill_and_rename(file, &tmp_path, path, bytes);
    if result.is_err() {
        // Best effort: the original error is the one worth reporting.
        let _ = fs::remove_file(&tmp_path);
        return result;
    }
    sync_dir(&dir);
    Ok(())
}

/// Removes the temp files that a [`write_atomic`] of `path` killed mid-write left beside it
/// (`.NAME.PID.N.tmp`). Call it only while holding `path`'s output lock, so that no live
/// writer owns one. Returns how many it removed.
pub fn remove_leftover_temps(path: &Path) -> usize {
    let (Some(name), Some(dir)) = (path.file_name(), path.parent()) else {
        return 0;
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let prefix = format!(".{}.", name.to_string_lossy());
    let Ok(entries) = fs::read_dir(dir) else {
        return 0;
    };
    let is_ours = |file: &str| {
        file.strip_prefix(&prefix)
            .and_then(|rest| rest.strip_suffix(".tmp"))
            .and_then(|ids| ids.split_once('.'))
            .is_some_and(|(pid, n)| {
                [pid, n]
                    .iter()
                    .all(|s| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()))
            })
    };
    entries
        .flatten()
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .filter(|e| is_ours(&e.file_name().to_string_lossy()))
        .filter(|e| fs::remove_file(e.path()).is_ok())
        .count()
}

/// Creates a fresh, exclusively owned temp file next to the destination.
fn create_temp(dir: &Path, file_name: &str) -> crate::Result<(PathBuf, File)> {
    loop {
        let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
        let tmp = dir.join(format!(".{file_name}.{}.{n}.tmp", std::process::id()));
        match OpenOptions::new().write(true).create_new(true).open(&tmp) {
            Ok(f) => return Ok((tmp, f)),
            Err(e) if e.kind() == ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(crate::Error::io("create temp file", tmp, e)),
        }
    }
}

fn fill_and_rename(mut file: File, tmp: &Path, dest: &Path, bytes: &[u8]) -> crate::Result<()> {
    file.write_all(bytes)
        .map_err(|e| crate::Error::io("write", tmp, e))?;
    file.sync_all()
        .map_err(|e| crate::Error::io("fsync", tmp, e))?;
    drop(file);
    fs::rename(tmp, dest).map_err(|e| crate::Error::io("rename temp file onto", dest, e))
}

/// Flushes the directory entry of the rename where the platform allows it (Unix). Failure
/// here does not undo a completed rename, so it is not reported.
pub(crate) fn sync_dir(dir: &Path) {
    #[cfg(unix)]
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    #[cfg(not(unix))]
    let _ = dir;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leftovers(dir: &Path) -> Vec<String> {
        fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect()
    }

    #[test]
    fn write_atomic_creates_and_replaces_without_leftovers() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curves.csv");

        write_atomic(&path, b"first version, which is longer").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"first version, which is longer");

        write_atomic(&path, b"second").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"second");

        assert!(
            leftovers(dir.path()).is_empty(),
            "{:?}",
            leftovers(dir.path())
        );
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn write_atomic_error_names_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing-dir").join("out.png");
        let err = write_atomic(&path, b"x").unwrap_err().to_string();
        assert!(err.contains("missing-dir"), "{err}");
        assert!(leftovers(dir.path()).is_empty());
    }
}
