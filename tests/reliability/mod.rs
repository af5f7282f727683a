//! Reliability of the readers (issue 13): bad and hostile input is refused before any work
//! with one line naming the file or field, no input is ever changed, an output is complete,
//! old or absent, and resumes and concurrent runs never mix two jobs. One test per class;
//! `props` runs the parsers the fuzz targets cover on random input, briefly.

mod embed;
mod outputs;
mod props;
mod readers;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

/// Every file under `dir` (recursively) with its bytes, to show inputs are left as they were.
pub fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let e = e.unwrap();
            let t = e.file_type().unwrap();
            if t.is_dir() {
                stack.push(e.path());
            } else if t.is_file() {
                out.insert(e.path(), std::fs::read(e.path()).unwrap());
            }
        }
    }
    out
}

/// Runs reefscout with `argv`.
pub fn run_argv(argv: &[String]) -> Output {
    crate::common::reefscout(&argv.iter().map(String::as_str).collect::<Vec<_>>())
}

/// Makes a FIFO at `path`: a reader that opened it would block for ever.
pub fn mkfifo(path: &Path) {
    let made = std::process::Command::new("mkfifo").arg(path).status();
    assert!(made.is_ok_and(|s| s.success()), "mkfifo {path:?}");
}

/// Asserts a refusal: a non-zero exit, exactly one line on stderr starting `error: ` that
/// mentions every fragment, and no panic.
pub fn assert_refused(o: &Output, fragments: &[&str]) -> String {
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "exit code; stderr: {stderr}");
    assert_eq!(
        stderr.trim_end().lines().count(),
        1,
        "not one line:\n{stderr}"
    );
    assert!(stderr.starts_with("error: "), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    for f in fragments {
        assert!(stderr.contains(f), "{f:?} not in: {stderr}");
    }
    stderr
}

/// Writes `out`'s lock file as a killed run would leave it: holding the pid of a process
/// that has exited. Returns that pid.
pub fn plant_stale_lock(out: &std::path::Path) -> u32 {
    let mut dead = std::process::Command::new("true").spawn().unwrap();
    let dead_pid = dead.id();
    dead.wait().unwrap();
    std::fs::write(
        reefscout::util::lock::lock_path(out),
        format!("{dead_pid}\n"),
    )
    .unwrap();
    dead_pid
}

/// Asserts success and returns stderr (the notices).
pub fn assert_ok(o: &Output) -> String {
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        o.status.success(),
        "failed: {}{stderr}",
        String::from_utf8_lossy(&o.stdout)
    );
    stderr
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// CRC-32 (IEEE), for hand-made PNG chunks.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// A PNG whose IHDR claims `w`×`h` RGB8 pixels, followed by a few bytes of IDAT and IEND:
/// a hostile header whose pixels were never there.
pub fn png_claiming(w: u32, h: u32) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = |kind: &[u8], data: &[u8]| {
        out.extend((data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend_from_slice(data);
        out.extend_from_slice(&body);
        out.extend(crc32(&body).to_be_bytes());
    };
    let mut ihdr = Vec::new();
    ihdr.extend(w.to_be_bytes());
    ihdr.extend(h.to_be_bytes());
    ihdr.extend([8, 2, 0, 0, 0]);
    chunk(b"IHDR", &ihdr);
    chunk(b"IDAT", &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]);
    chunk(b"IEND", &[]);
    out
}

/// A valid JPEG whose SOF0 header is patched to claim `w`×`h` pixels.
pub fn jpeg_claiming(w: u16, h: u16) -> Vec<u8> {
    let img = image::RgbImage::from_pixel(32, 32, image::Rgb([90, 120, 200]));
    let mut bytes = Vec::new();
    image::DynamicImage::ImageRgb8(img)
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
    let sof = bytes
        .windows(2)
        .position(|m| m == [0xFF, 0xC0])
        .expect("a baseline JPEG has SOF0");
    // FF C0, length (2), precision (1), height (2), width (2).
    bytes[sof + 5..sof + 7].copy_from_slice(&h.to_be_bytes());
    bytes[sof + 7..sof + 9].copy_from_slice(&w.to_be_bytes());
    bytes
}

/// A reefscout process started with `args`, its output captured.
fn spawn(args: &[String]) -> std::process::Child {
    std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
        .args(args)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start the reefscout binary")
}

/// Two real writers: starts `args`, waits until its lock file `lock` appears, then runs
/// `args` again while the first holds it. One must be refused, naming the lock
/// (`lock_name`) and the other's pid, and the other succeed; `check` then sees the output.
/// The second is almost always the one refused, but the file appears just before it is
/// locked, so in that instant the second can take it first. And the second's own start-up
/// (loading inputs) can outlast a short first run, so that it runs after it: no refusal to
/// see, so that attempt is checked the same way and repeated, up to `attempts` times.
pub fn second_while_first_runs(
    args: &[String],
    lock: &Path,
    lock_name: &str,
    attempts: usize,
    mut check: impl FnMut(),
) {
    for _ in 0..attempts {
        let first = spawn(args);
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while !lock.exists() {
            assert!(
                std::time::Instant::now() < deadline,
                "no lock {lock:?} within 60 s"
            );
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        let refused = judge([first, spawn(args)], lock_name);
        check();
        if refused {
            return;
        }
    }
    panic!("in {attempts} attempts the second run never started while the first held {lock:?}");
}

/// Two real writers started at the same moment, `rounds` times. Each round either one is
/// refused naming `lock_name` and the other's pid, or (where one ran before the other
/// began) both succeed in turn; `check` then sees the output. Returns the rounds in which
/// one was refused.
pub fn race(args: &[String], lock_name: &str, rounds: usize, mut check: impl FnMut()) -> usize {
    let mut refused = 0;
    for _ in 0..rounds {
        refused += usize::from(judge([spawn(args), spawn(args)], lock_name));
        check();
    }
    refused
}

/// Waits for two writers of one output. Both may succeed (one ran after the other), or one
/// is refused naming `lock_name` and the winner's pid while the winner succeeds: then true.
fn judge(runs: [std::process::Child; 2], lock_name: &str) -> bool {
    let pids = runs.each_ref().map(|c| c.id());
    let outs = runs.map(|c| c.wait_with_output().unwrap());
    let Some(loser) = outs.iter().position(|o| !o.status.success()) else {
        return false;
    };
    assert_ok(&outs[1 - loser]);
    let by = format!("locked by pid {}", pids[1 - loser]);
    assert_refused(&outs[loser], &[lock_name, &by]);
    true
}
