//! Reports turn reward curves into things people read and other tools load: a long-format
//! CSV, an aligned plain-text table for the terminal, and a PNG figure in the style of the
//! paper's reward plot. Every file is written through [`write_atomic`], so an interrupted run
//! never leaves a half-written report where a finished one used to be.

pub mod csv;
pub mod grid;
pub mod heatmap;
pub mod plot;
pub mod table;

use std::fs::{self, File, OpenOptions};
use std::io::{ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Writes one run's figures into `dir`: `reward_<site>_<species>.png`, and the heatmap and
/// scatter of [`heatmap::write_cell_figures`]. Returns the scatter's fit.
pub fn write_run_figures(
    dir: &Path,
    run: &crate::sim::SpeciesRun,
    thumbnail: Option<&image::RgbImage>,
) -> crate::Result<Option<heatmap::Fit>> {
    let path = dir.join(format!("reward_{}_{}.png", run.site, run.species));
    plot::write_reward_plot(&path, &run.curves, &run_title(run))?;
    heatmap::write_cell_figures(dir, run, thumbnail)
}

/// The title of a run's figures.
pub fn run_title(run: &crate::sim::SpeciesRun) -> String {
    format!("{} site: {}", run.site, run.species)
}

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
