//! Finding a shared library that is loaded at run time (ONNX Runtime, oneDNN): one lookup
//! order for all of them, so each says the same thing where it is missing.

use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// How to look for one library.
pub struct Library {
    /// The library's file name stem, e.g. `libonnxruntime.so`; versioned names
    /// (`stem.X.Y`) match too, the plain one first, then the highest-sorting.
    pub stem: &'static str,
    /// An environment variable that names the file and overrides the search.
    pub env: &'static str,
    /// A python3 snippet that prints a folder to look in (a wheel's files), and what to
    /// call it in the error.
    pub python: &'static str,
    pub python_what: &'static str,
    /// The one-line install hint.
    pub hint: &'static str,
}

/// System folders searched after python3's.
const SYSTEM_DIRS: [&str; 3] = ["/usr/lib", "/usr/local/lib", "/usr/lib/x86_64-linux-gnu"];

impl Library {
    /// The library: the environment variable (which must then name a file), the python3
    /// folder, the system folders, then `ldconfig -p`.
    pub fn find(&self) -> Result<PathBuf> {
        if let Some(path) = std::env::var_os(self.env).filter(|p| !p.is_empty()) {
            let path = PathBuf::from(path);
            if path.is_file() {
                return Ok(path);
            }
            return Err(Error::Runtime(format!(
                "{}={} is not a file; {}",
                self.env,
                path.display(),
                self.hint
            )));
        }
        let python = python_dir(self.python);
        let dirs = python
            .iter()
            .map(PathBuf::as_path)
            .chain(SYSTEM_DIRS.iter().map(Path::new));
        for dir in dirs {
            if let Some(found) = self.in_dir(dir) {
                return Ok(found);
            }
        }
        if let Some(found) = self.in_ldconfig() {
            return Ok(found);
        }
        Err(Error::Runtime(format!(
            "{} not found (looked at {}, {}, {} and ldconfig -p); {}",
            self.stem,
            self.env,
            self.python_what,
            SYSTEM_DIRS.join(", "),
            self.hint
        )))
    }

    fn matches(&self, name: &str) -> bool {
        name == self.stem
            || name
                .strip_prefix(self.stem)
                .is_some_and(|v| v.starts_with('.'))
    }

    /// The plain name in `dir`, else the highest-sorting versioned one.
    fn in_dir(&self, dir: &Path) -> Option<PathBuf> {
        let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
            .ok()?
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| self.matches(n))
                    && p.is_file()
            })
            .collect();
        found.sort();
        let plain = dir.join(self.stem);
        if found.contains(&plain) {
            return Some(plain);
        }
        found.pop()
    }

    fn in_ldconfig(&self) -> Option<PathBuf> {
        let out = std::process::Command::new("ldconfig")
            .arg("-p")
            .stderr(std::process::Stdio::null())
            .output()
            .ok()?;
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .find_map(|line| {
                let (name, path) = line.split_once("=>")?;
                self.matches(name.split_whitespace().next()?)
                    .then(|| PathBuf::from(path.trim()))
            })
    }
}

/// The folder a python3 snippet prints, if python3 runs it.
fn python_dir(snippet: &str) -> Option<PathBuf> {
    let out = std::process::Command::new("python3")
        .args(["-c", snippet])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let dir = String::from_utf8(out.stdout).ok()?;
    let dir = dir.trim();
    (!dir.is_empty()).then(|| PathBuf::from(dir))
}
