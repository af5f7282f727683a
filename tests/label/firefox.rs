//! The label page in headless Firefox ESR, driven over WebDriver BiDi by
//! `tools/firefox_check.py` (Firefox no longer speaks the DevTools protocol the Chromium
//! test uses): pointer clicks and a drag, the overlay, `s`, `u` and the arrow key, and the
//! saved file checked against the patches clicked.

use super::make_site;
use crate::common::tempdir;
use std::path::{Path, PathBuf};
use std::process::Command;

const FIREFOX: &str = "/usr/bin/firefox-esr";

#[test]
fn label_page_in_headless_firefox_clicks_drags_and_saves() {
    let websockets = Command::new("python3")
        .args(["-c", "import websockets"])
        .status()
        .is_ok_and(|s| s.success());
    if !Path::new(FIREFOX).exists() || !websockets {
        assert!(
            std::env::var_os("CI").is_none(),
            "{FIREFOX} or Python's websockets is missing; tools/setup.sh installs both"
        );
        eprintln!("skipping: {FIREFOX} or Python's websockets is missing");
        return;
    }
    let tmp = tempdir();
    let dir = make_site(tmp.path());
    let shot_dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("label");
    std::fs::create_dir_all(&shot_dir).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/firefox_check.py");
    let out = Command::new("python3")
        .arg(script)
        .args(["--reefscout", env!("CARGO_BIN_EXE_reefscout"), "--site"])
        .arg(&dir)
        .arg("--shot")
        .arg(shot_dir.join("page-firefox.png"))
        .env("HOME", tmp.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("firefox check: ok"), "{stdout}");
    let png = std::fs::read(shot_dir.join("page-firefox.png")).unwrap();
    assert!(
        image::load_from_memory(&png).is_ok(),
        "the screenshot is a PNG"
    );
}
