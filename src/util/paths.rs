//! The checks that keep an output from destroying an input or failing after the work: every
//! command runs them on its output paths before it starts. An output that resolves, through
//! any spelling or symlink, to one of the command's inputs (or, for a folder, holds one) is
//! refused; so is an output of the wrong kind (a device, a FIFO, a directory where a file is
//! wanted and the reverse), and one whose folder cannot be written.

use crate::{Error, Result};
use std::path::{Component, Path, PathBuf};

/// `path` made absolute with every symlink of its existing part resolved, and the rest
/// (not there yet, so no symlink) normalised lexically. Two spellings of one place give the
/// same result.
pub fn resolve(path: &Path) -> PathBuf {
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut out = PathBuf::new();
    let mut exists = true;
    for c in abs.components() {
        match c {
            Component::Prefix(_) | Component::RootDir => out.push(c),
            Component::CurDir => {}
            // `out` has no symlinks left, so its parent is the lexical one.
            Component::ParentDir => {
                out.pop();
            }
            Component::Normal(name) => {
                out.push(name);
                if exists {
                    match std::fs::canonicalize(&out) {
                        Ok(real) => out = real,
                        Err(_) => exists = false,
                    }
                }
            }
        }
    }
    out
}

/// What a path names ("a directory", "a FIFO", …), for messages.
pub fn file_kind(meta: &std::fs::Metadata) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    let t = meta.file_type();
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_symlink() {
        "a symbolic link"
    } else if t.is_file() {
        "a file"
    } else {
        "not a regular file"
    }
}

/// Refuses the file output `out` (given as `flag`) before any work: it exists and is not a
/// regular file; it is one of `inputs`; or its folder is missing or cannot be written.
pub fn check_file_output(flag: &str, out: &Path, inputs: &[&Path]) -> Result<()> {
    check_file_target(flag, out, inputs)?;
    let refuse = |why: String| Error::config(flag, out.display(), why);
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if !parent.is_dir() {
        return Err(refuse(format!(
            "its folder {} does not exist",
            parent.display()
        )));
    }
    probe_writable(parent).map_err(|e| refuse(format!("its folder cannot be written ({e})")))
}

/// The part of [`check_file_output`] that needs no folder yet (for a file that goes into an
/// output folder the run creates): `out` exists and is not a regular file, or is an input.
pub fn check_file_target(flag: &str, out: &Path, inputs: &[&Path]) -> Result<()> {
    let refuse = |why: String| Error::config(flag, out.display(), why);
    if let Ok(meta) = std::fs::metadata(out) {
        if !meta.is_file() {
            return Err(refuse(format!("is {}; name a file", file_kind(&meta))));
        }
    }
    let real = resolve(out);
    match inputs.iter().find(|i| resolve(i) == real) {
        Some(input) => Err(refuse(format!(
            "is the input {}; writing it would destroy it",
            input.display()
        ))),
        None => Ok(()),
    }
}

/// Refuses the output folder `out` (given as `flag`) before any work: it exists and is not a
/// directory; it is, or holds, one of `inputs`; or it cannot be created or written.
pub fn check_folder_output(flag: &str, out: &Path, inputs: &[&Path]) -> Result<()> {
    let refuse = |why: String| Error::config(flag, out.display(), why);
    if let Ok(meta) = std::fs::metadata(out) {
        if !meta.is_dir() {
            return Err(refuse(format!("is {}; name a folder", file_kind(&meta))));
        }
    }
    let real = resolve(out);
    if let Some(input) = inputs.iter().find(|i| resolve(i).starts_with(&real)) {
        let how = if resolve(input) == real {
            "is"
        } else {
            "holds"
        };
        return Err(refuse(format!(
            "{how} the input {}; writing it would destroy it",
            input.display()
        )));
    }
    // The nearest folder that exists is where this run creates things first.
    let mut base = real.as_path();
    while !base.exists() {
        base = base.parent().unwrap_or(Path::new("/"));
    }
    if !base.is_dir() {
        return Err(refuse(format!("{} is not a folder", base.display())));
    }
    probe_writable(base).map_err(|e| refuse(format!("cannot be written ({e})")))
}

/// Refuses the output folder `out` (given as `flag`) of a command that adds files to a folder
/// that may hold other things (`evaluate`): it exists and is not a directory; it is one of
/// `inputs`; an input lies at or under a path `writes(relative path)` says the command writes;
/// or it cannot be created or written.
pub fn check_folder_writes(
    flag: &str,
    out: &Path,
    inputs: &[&Path],
    writes: &dyn Fn(&Path) -> bool,
) -> Result<()> {
    let refuse = |why: String| Error::config(flag, out.display(), why);
    let real = resolve(out);
    for input in inputs {
        let r = resolve(input);
        if r == real {
            return Err(refuse(format!(
                "is the input {}; writing it would destroy it",
                input.display()
            )));
        }
        let Ok(rel) = r.strip_prefix(&real) else {
            continue;
        };
        let hit = rel
            .ancestors()
            .filter(|a| !a.as_os_str().is_empty())
            .any(writes);
        if hit {
            return Err(refuse(format!(
                "would write over the input {}",
                input.display()
            )));
        }
    }
    check_folder_output(flag, out, &[])
}

/// Creates and removes a probe file in `dir`: the one sure test that it can be written.
fn probe_writable(dir: &Path) -> std::io::Result<()> {
    let probe = dir.join(format!(".reefscout-probe-{}.tmp", std::process::id()));
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)?;
    std::fs::remove_file(&probe)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolve_sees_through_spellings_and_symlinks() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::create_dir(d.join("a")).unwrap();
        std::fs::write(d.join("a/f"), b"x").unwrap();
        std::os::unix::fs::symlink(d.join("a"), d.join("l")).unwrap();
        let want = resolve(&d.join("a/f"));
        assert_eq!(resolve(&d.join("l/f")), want);
        assert_eq!(resolve(&d.join("a/./../l/f")), want);
        assert_eq!(resolve(&d.join("a/new/../f")), want);
        assert_eq!(resolve(&d.join("l/x/y")), resolve(&d.join("a")).join("x/y"));
    }

    #[test]
    fn outputs_over_inputs_and_of_the_wrong_kind_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::create_dir(d.join("site")).unwrap();
        let input = d.join("site/store.safetensors");
        std::fs::write(&input, b"x").unwrap();
        let e = check_file_output(
            "--out",
            &d.join("site/../site/store.safetensors"),
            &[&input],
        );
        assert!(e.unwrap_err().to_string().contains("is the input"));
        let e = check_file_output("--out", &d.join("site"), &[]).unwrap_err();
        assert!(e.to_string().contains("is a directory; name a file"), "{e}");
        let e = check_file_output("--out", &d.join("none/x"), &[]).unwrap_err();
        assert!(e.to_string().contains("does not exist"), "{e}");
        let e = check_folder_output("--out", &d.join("site"), &[&input]).unwrap_err();
        assert!(e.to_string().contains("holds the input"), "{e}");
        let e = check_folder_output("--out", &input, &[]).unwrap_err();
        assert!(e.to_string().contains("name a folder"), "{e}");
        check_folder_output("--out", &d.join("new/deeper"), &[&input]).unwrap();
        let units = |p: &Path| p == Path::new("units") || p == Path::new("results.csv");
        check_folder_writes("--out", d, &[&input], &units).unwrap();
        std::fs::create_dir_all(d.join("units/x")).unwrap();
        let e = check_folder_writes("--out", d, &[&d.join("units/x")], &units).unwrap_err();
        assert!(e.to_string().contains("would write over the input"), "{e}");
        let e = check_folder_writes("--out", &d.join("site"), &[&d.join("site")], &units);
        assert!(e.unwrap_err().to_string().contains("is the input"));
        check_file_output("--out", &d.join("site/other.csv"), &[&input]).unwrap();
    }
}
