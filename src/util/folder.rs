//! The atomic folder writers, for outputs that are several files which only make sense
//! together (a `curves.csv` beside the `summary.json` of the same run):
//!
//! - [`StagedFolder`] builds a whole output folder (`simulate --out`, `demo --out`) under a
//!   hidden sibling name and swaps it into place with one `renameat2(RENAME_EXCHANGE)`, so
//!   the folder is the old complete one or the new complete one at every moment. It holds
//!   the folder's lock, and the next run removes what a killed run left behind.
//! - [`publish_set`] makes a set of files inside a folder that holds other things too
//!   (`evaluate`'s report beside its units) switch at once: each name is a symlink into
//!   `.NAME`, itself a symlink to the current set's hidden folder, which one rename swaps.

use super::atomic::sync_dir;
use super::lock::{lock_path, OutputLock};
use crate::{Error, Result};
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// An output folder being written: fill [`StagedFolder::path`], then [`StagedFolder::commit`].
/// Dropped uncommitted (an error), the staged files are removed and the old folder stays.
#[derive(Debug)]
pub struct StagedFolder {
    dest: PathBuf,
    staging: PathBuf,
    committed: bool,
    _lock: OutputLock,
}

/// `parent/.NAME.TAG-PID`, the hidden sibling names of a staged folder.
fn sibling(dest: &Path, tag: &str) -> PathBuf {
    let name = dest.file_name().unwrap_or_default().to_string_lossy();
    dest.with_file_name(format!(".{name}.{tag}-{}", std::process::id()))
}

impl StagedFolder {
    /// Locks the folder `dest` (its lock file is `dest.lock`, beside it), applies the
    /// recovery rule to what killed runs left (a folder moved aside is put back; staged
    /// folders are removed, each with a notice), and creates the empty staging folder.
    /// `dest` should have passed [`super::paths::check_folder_output`].
    pub fn begin(dest: &Path, notice: &mut dyn FnMut(String)) -> Result<Self> {
        let real = super::paths::resolve(dest);
        let (Some(parent), Some(name)) = (real.parent(), real.file_name()) else {
            return Err(Error::format(dest, "cannot write a whole root folder"));
        };
        std::fs::create_dir_all(parent).map_err(|e| Error::io("create directory", parent, e))?;
        let lock = OutputLock::acquire(&real, notice)?;
        recover(&real, parent, name, notice)?;
        let staging = sibling(&real, "new");
        std::fs::create_dir(&staging).map_err(|e| Error::io("create directory", &staging, e))?;
        Ok(Self {
            dest: real,
            staging,
            committed: false,
            _lock: lock,
        })
    }

    /// The staging folder, where every output of the run is written.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Where a file meant for `path` is written: inside the staging folder if `path` lies in
    /// the destination folder (so it arrives with the rest), else `path` itself.
    pub fn place(&self, path: &Path) -> PathBuf {
        match super::paths::resolve(path).strip_prefix(&self.dest) {
            Ok(rel) => self.staging.join(rel),
            Err(_) => path.to_path_buf(),
        }
    }

    /// Swaps the staged folder into place and removes the old one.
    pub fn commit(mut self) -> Result<()> {
        sync_dir(&self.staging);
        let parent = self.dest.parent().expect("checked in begin").to_path_buf();
        if self.dest.exists() {
            match exchange(&self.staging, &self.dest) {
                Ok(()) => {}
                Err(e) if matches!(e.raw_os_error(), Some(libc::EINVAL | libc::ENOSYS)) => {
                    // No RENAME_EXCHANGE on this file system: two renames, which the next
                    // run's recovery completes if a kill lands between them.
                    let aside = sibling(&self.dest, "old");
                    std::fs::rename(&self.dest, &aside)
                        .map_err(|e| Error::io("move aside", &self.dest, e))?;
                    std::fs::rename(&self.staging, &self.dest)
                        .map_err(|e| Error::io("rename folder onto", &self.dest, e))?;
                    std::fs::rename(&aside, &self.staging)
                        .map_err(|e| Error::io("rename", &aside, e))?;
                }
                Err(e) => return Err(Error::io("swap folder into", &self.dest, e)),
            }
            self.committed = true;
            sync_dir(&parent);
            // The staging name now holds the old folder.
            let _ = std::fs::remove_dir_all(&self.staging);
        } else {
            std::fs::rename(&self.staging, &self.dest)
                .map_err(|e| Error::io("rename folder onto", &self.dest, e))?;
            self.committed = true;
            sync_dir(&parent);
        }
        Ok(())
    }
}

impl Drop for StagedFolder {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// Swaps two paths atomically (Linux `renameat2` with `RENAME_EXCHANGE`).
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| {
        std::ffi::CString::new(p.as_os_str().as_bytes())
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))
    };
    let (ca, cb) = (c(a)?, c(b)?);
    // SAFETY: both are valid NUL-terminated paths; AT_FDCWD resolves them as given.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The recovery rule, run while holding the folder's lock (so no live run owns what is
/// found): a folder moved aside by a run killed inside the two-rename fallback goes back
/// if the destination is missing; every other staged or moved-aside folder is removed.
fn recover(
    dest: &Path,
    parent: &Path,
    name: &std::ffi::OsStr,
    notice: &mut dyn FnMut(String),
) -> Result<()> {
    let name = name.to_string_lossy();
    let (new, old) = (format!(".{name}.new-"), format!(".{name}.old-"));
    let mut leftovers: Vec<(OsString, bool)> = std::fs::read_dir(parent)
        .map_err(|e| Error::io("list", parent, e))?
        .flatten()
        .filter_map(|e| {
            let n = e.file_name();
            let s = n.to_string_lossy();
            // Exactly `.NAME.TAG-PID`: not another output's staged folder.
            let pid = |prefix: &str| {
                s.strip_prefix(prefix)
                    .is_some_and(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()))
            };
            if pid(&old) {
                Some((n, true))
            } else if pid(&new) {
                Some((n, false))
            } else {
                None
            }
        })
        .collect();
    leftovers.sort();
    for (n, aside) in leftovers {
        let path = parent.join(&n);
        if aside && !dest.exists() {
            std::fs::rename(&path, dest).map_err(|e| Error::io("restore", &path, e))?;
            notice(format!(
                "{}: restored the folder a killed run had moved aside",
                dest.display()
            ));
            continue;
        }
        std::fs::remove_dir_all(&path).map_err(|e| Error::io("remove", &path, e))?;
        notice(format!(
            "{}: removed the unfinished output of a killed run",
            path.display()
        ));
    }
    Ok(())
}

/// The lock file of the folder `dest` (as [`StagedFolder::begin`] takes it).
pub fn folder_lock_path(dest: &Path) -> PathBuf {
    lock_path(&super::paths::resolve(dest))
}

/// Publishes the files `names` of `staged` (a folder directly inside `dir`) as one set
/// named `set`: `dir/.SET` becomes a symlink to `staged` in one rename, and each
/// `dir/NAME` a symlink to `.SET/NAME`. Readers of `dir/NAME` see the old set or the new,
/// never a mix. Earlier sets' folders (`.SET-*` other than `staged`) and links to names the
/// new set lacks are removed; call it holding the folder's lock.
pub fn publish_set(dir: &Path, set: &str, staged: &Path, names: &[String]) -> Result<()> {
    let target = staged
        .file_name()
        .ok_or_else(|| Error::format(staged, "not a folder name"))?;
    sync_dir(staged);
    let link = dir.join(format!(".{set}"));
    replace_with_symlink(Path::new(target), &link)?;
    for name in names {
        let want = Path::new(&format!(".{set}")).join(name);
        let path = dir.join(name);
        if std::fs::read_link(&path).ok().as_deref() != Some(want.as_path()) {
            replace_with_symlink(&want, &path)?;
        }
    }
    sync_dir(dir);
    let prefix = format!(".{set}-");
    let into = format!(".{set}/");
    for e in std::fs::read_dir(dir)
        .map_err(|e| Error::io("list", dir, e))?
        .flatten()
    {
        let n = e.file_name();
        let s = n.to_string_lossy();
        if s.starts_with(&prefix) && n != target {
            let _ = std::fs::remove_dir_all(e.path());
        } else if s.starts_with('.') && s.contains(".link-") {
            // A link a killed publish made but never renamed into place.
            let _ = std::fs::remove_file(e.path());
        } else if let Ok(to) = std::fs::read_link(e.path()) {
            if to.to_string_lossy().starts_with(&into) && !names.iter().any(|k| *k == s) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}

/// Puts a symlink to `target` at `path` in one rename (over whatever file was there).
fn replace_with_symlink(target: &Path, path: &Path) -> Result<()> {
    let tmp = sibling(path, "link");
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp).map_err(|e| Error::io("create symlink", &tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io("rename symlink onto", path, e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_staged_folder_replaces_the_old_one_whole() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("out");
        std::fs::create_dir(&dest).unwrap();
        std::fs::write(dest.join("stale.png"), b"old").unwrap();
        let f = StagedFolder::begin(&dest, &mut |n| panic!("{n}")).unwrap();
        std::fs::write(f.path().join("curves.csv"), b"new").unwrap();
        assert_eq!(f.place(&dest.join("t.csv")), f.path().join("t.csv"));
        assert_eq!(names(&dest), ["stale.png"]);
        f.commit().unwrap();
        assert_eq!(names(&dest), ["curves.csv"]);
        assert_eq!(names(dir.path()), ["out"]);
    }

    #[test]
    fn leftovers_of_a_killed_run_are_recovered() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("out");
        // A run killed between the fallback's two renames: the old folder is aside.
        std::fs::create_dir(dir.path().join(".out.old-1")).unwrap();
        std::fs::write(dir.path().join(".out.old-1/summary.json"), b"old").unwrap();
        std::fs::create_dir(dir.path().join(".out.new-2")).unwrap();
        // Another output's staged folder (`--out out.new-x`) is not this one's to remove.
        std::fs::create_dir(dir.path().join(".out.new-x.new-3")).unwrap();
        std::fs::write(lock_path(&dest), b"999999999\n").unwrap();
        let mut notes = Vec::new();
        let f = StagedFolder::begin(&dest, &mut |n| notes.push(n)).unwrap();
        assert_eq!(notes.len(), 3, "{notes:?}");
        assert_eq!(std::fs::read(dest.join("summary.json")).unwrap(), b"old");
        drop(f);
        assert_eq!(names(dir.path()), [".out.new-x.new-3", "out"]);
    }

    #[test]
    fn a_second_writer_is_refused_naming_the_lock() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("out");
        let _a = StagedFolder::begin(&dest, &mut |_| {}).unwrap();
        let e = StagedFolder::begin(&dest, &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("out.lock") && e.contains("locked by pid"), "{e}");
    }

    #[test]
    fn a_published_set_switches_at_once() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::write(d.join("results.csv"), b"legacy").unwrap();
        for (gen, files) in [
            ("1", &["results.csv", "a.png"][..]),
            ("2", &["results.csv"][..]),
        ] {
            let staged = d.join(format!(".report-{gen}"));
            std::fs::create_dir(&staged).unwrap();
            for f in files {
                std::fs::write(staged.join(f), gen).unwrap();
            }
            let names: Vec<String> = files.iter().map(|s| s.to_string()).collect();
            publish_set(d, "report", &staged, &names).unwrap();
            for f in files {
                assert_eq!(std::fs::read(d.join(f)).unwrap(), gen.as_bytes());
            }
        }
        assert_eq!(names(d), [".report", ".report-2", "results.csv"]);
    }
}
