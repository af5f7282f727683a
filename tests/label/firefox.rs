//! The label page in headless Firefox ESR, driven over WebDriver BiDi by
//! `tools/firefox_check.py` (Firefox no longer speaks the DevTools protocol the Chromium
//! test uses): pointer clicks and a drag, the overlay, `s`, `u` and the arrow key, and the
//! saved file checked against the patches clicked.

use super::{make_site, make_site_as, Variant};
use crate::common::tempdir;
use std::path::{Path, PathBuf};
use std::process::Command;

const FIREFOX: &str = "/usr/bin/firefox-esr";

/// Whether Firefox and Python's websockets are here; without them the tests skip, except
/// under `CI`.
fn have_firefox() -> bool {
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
        return false;
    }
    true
}

#[test]
fn label_page_in_headless_firefox_clicks_drags_and_saves() {
    if have_firefox() {
        let tmp = tempdir();
        check(
            &make_site(tmp.path()),
            tmp.path(),
            "page-firefox.png",
            "with ground truth",
        );
    }
}

/// A new survey: TIFF images, which Firefox cannot show itself, and no ground truth.
#[test]
fn label_page_in_headless_firefox_on_a_new_survey_with_tiff_images() {
    if have_firefox() {
        let tmp = tempdir();
        let dir = make_site_as(tmp.path(), Variant::NEW_SURVEY);
        check(
            &dir,
            tmp.path(),
            "page-firefox-tiff.png",
            "without ground truth",
        );
    }
}

/// Runs `tools/firefox_check.py` on the site `dir` (HOME in `home`), saving a screenshot as
/// `shot`, and checks that it reports `truth`.
fn check(dir: &Path, home: &Path, shot: &str, truth: &str) {
    let shot_dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("label");
    std::fs::create_dir_all(&shot_dir).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/firefox_check.py");
    let out = Command::new("python3")
        .arg(script)
        .args(["--reefscout", env!("CARGO_BIN_EXE_reefscout"), "--site"])
        .arg(dir)
        .arg("--shot")
        .arg(shot_dir.join(shot))
        .env("HOME", home)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("firefox check: ok"), "{stdout}");
    assert!(stdout.contains(truth), "{stdout}");
    let png = std::fs::read(shot_dir.join(shot)).unwrap();
    assert!(
        image::load_from_memory(&png).is_ok(),
        "the screenshot is a PNG"
    );
}
