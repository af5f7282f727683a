//! The one lock of every output (a store, a `simulate`/`demo` folder, an `evaluate` folder):
//! a lock file, `PATH.lock` beside the output unless the caller names another, held with an
//! advisory lock (`flock`) for as long as the writer runs, and naming the holder's pid. The
//! kernel drops the lock when its holder dies, so a lock file left by a killed run is stale
//! exactly when it can be locked again; it is then taken over, with a notice naming the dead
//! pid. Shared holders (the shards of one `evaluate`) may run together; an exclusive holder
//! excludes everyone.

use crate::{Error, Result};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// A held lock; dropping an exclusive one removes the lock file and releases the lock.
#[derive(Debug)]
pub struct OutputLock {
    path: PathBuf,
    file: File,
    mode: LockMode,
}

/// How a lock is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockMode {
    /// One holder; its pid is written in the lock file.
    Exclusive,
    /// Any number of holders together, none exclusive; the file names no pid.
    Shared,
}

/// `PATH.lock`, the lock file of the output `path`.
pub fn lock_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".lock");
    PathBuf::from(s)
}

/// Locks the output file `out` (the flag `flag`) before any work, for as long as the lock
/// is held: its lock file is `OUT.lock` beside the file's real path (so every spelling of it
/// shares one), a second writer is refused naming it, and a stale one is replaced with a
/// notice.
/// A lock file that would be one of `inputs` is refused, since taking it would overwrite it.
pub fn lock_output(
    flag: &str,
    out: &Path,
    inputs: &[&Path],
    notice: &mut dyn FnMut(String),
) -> Result<OutputLock> {
    let real = crate::util::paths::resolve(out);
    let lock = lock_path(&real);
    if let Some(input) = inputs
        .iter()
        .find(|i| crate::util::paths::resolve(i) == lock)
    {
        return Err(Error::config(
            flag,
            out.display(),
            format!(
                "its lock file {} is the input {}; taking it would destroy it",
                lock.display(),
                input.display()
            ),
        ));
    }
    OutputLock::acquire(&real, notice)
}

impl OutputLock {
    /// Takes the lock of `output`. A live holder is refused in one line naming the lock
    /// file and its pid; a stale lock file (its holder gone) is replaced, and `notice`
    /// hears about it.
    pub fn acquire(output: &Path, notice: &mut dyn FnMut(String)) -> Result<Self> {
        Self::acquire_file(lock_path(output), output, LockMode::Exclusive, notice)
    }

    /// Takes the lock file `path` that guards `output` in `mode`, as [`Self::acquire`] does.
    pub fn acquire_file(
        path: PathBuf,
        output: &Path,
        mode: LockMode,
        notice: &mut dyn FnMut(String),
    ) -> Result<Self> {
        // A holder may remove the file between our open and our lock; then the lock we got
        // is on a file nobody else sees, so open again until the locked file is the one at
        // the path.
        for _ in 0..8 {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(|e| Error::io("open lock file", &path, e))?;
            let tried = match mode {
                LockMode::Exclusive => file.try_lock(),
                LockMode::Shared => file.try_lock_shared(),
            };
            match tried {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => {
                    let holder = holder_pid(&mut file)
                        .map_or_else(|| "other runs (shards)".to_string(), |p| format!("pid {p}"));
                    return Err(Error::format(
                        &path,
                        format!(
                            "locked by {holder}, which is writing {} now; wait for it to finish",
                            output.display()
                        ),
                    ));
                }
                Err(TryLockError::Error(e)) => return Err(Error::io("lock", &path, e)),
            }
            let same = match (file.metadata(), std::fs::metadata(&path)) {
                (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
                _ => false,
            };
            if !same {
                continue;
            }
            if let Some(pid) = read_pid(&mut file).filter(|&p| p != std::process::id()) {
                notice(format!(
                    "{}: replaced a stale lock left by pid {pid}, which is no longer running",
                    path.display()
                ));
            }
            // Shared holders leave the file empty: no one pid speaks for them all.
            let mine = match mode {
                LockMode::Exclusive => format!("{}\n", std::process::id()),
                LockMode::Shared => String::new(),
            };
            if mode == LockMode::Exclusive || file.metadata().is_ok_and(|m| m.len() > 0) {
                file.set_len(0)
                    .and_then(|()| file.seek(SeekFrom::Start(0)))
                    .and_then(|_| file.write_all(mine.as_bytes()))
                    .map_err(|e| Error::io("write lock file", &path, e))?;
            }
            return Ok(Self { path, file, mode });
        }
        Err(Error::format(
            &path,
            "the lock file keeps being replaced by other runs; try again",
        ))
    }

    /// The lock file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // Remove first, then release: a waiter that opened the old file finds it unlinked
        // and opens the path afresh. A shared holder keeps the file: others may hold it.
        if self.mode == LockMode::Exclusive {
            let _ = std::fs::remove_file(&self.path);
        }
        let _ = self.file.unlock();
    }
}

/// The pid of a lock file's live holder. An exclusive holder writes it just after taking
/// the lock, so an empty file is read again for a moment before it is taken to mean shared
/// holders (who write none).
fn holder_pid(file: &mut File) -> Option<u32> {
    for _ in 0..20 {
        if let Some(pid) = read_pid(file) {
            return Some(pid);
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    None
}

/// The pid written in a lock file, if it holds one.
fn read_pid(file: &mut File) -> Option<u32> {
    let mut text = String::new();
    file.seek(SeekFrom::Start(0)).ok()?;
    file.take(64).read_to_string(&mut text).ok()?;
    text.trim().parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn second_holder_refused_then_released() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("s.safetensors");
        let mut notes = Vec::new();
        let a = OutputLock::acquire(&out, &mut |n| notes.push(n)).unwrap();
        let text = std::fs::read_to_string(a.path()).unwrap();
        assert_eq!(text.trim(), std::process::id().to_string());
        // flock locks belong to the open file, so a second open in this process conflicts.
        let e = OutputLock::acquire(&out, &mut |n| notes.push(n))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("s.safetensors.lock") && e.contains(&format!("pid {}", std::process::id())),
            "{e}"
        );
        drop(a);
        assert!(!lock_path(&out).exists());
        let _b = OutputLock::acquire(&out, &mut |n| notes.push(n)).unwrap();
        assert!(notes.is_empty(), "{notes:?}");
    }

    #[test]
    fn shared_holders_run_together_and_exclude_an_exclusive_one() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("eval");
        let file = dir.path().join("eval.lock");
        let mut notes = Vec::new();
        let shared = |notes: &mut Vec<String>| {
            OutputLock::acquire_file(file.clone(), &out, LockMode::Shared, &mut |n| notes.push(n))
        };
        let a = shared(&mut notes).unwrap();
        let b = shared(&mut notes).unwrap();
        let e = OutputLock::acquire(&out, &mut |n| notes.push(n))
            .unwrap_err()
            .to_string();
        assert!(e.contains("eval.lock") && e.contains("other runs"), "{e}");
        drop((a, b));
        let x = OutputLock::acquire(&out, &mut |n| notes.push(n)).unwrap();
        let e = shared(&mut notes).unwrap_err().to_string();
        assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
        drop(x);
        assert!(notes.is_empty(), "{notes:?}");
    }

    #[test]
    fn stale_lock_is_replaced_with_a_notice() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("s.safetensors");
        std::fs::write(lock_path(&out), "4194301\n").unwrap();
        let mut notes = Vec::new();
        let _a = OutputLock::acquire(&out, &mut |n| notes.push(n)).unwrap();
        assert_eq!(notes.len(), 1);
        assert!(
            notes[0].contains("stale lock left by pid 4194301"),
            "{notes:?}"
        );
    }
}
