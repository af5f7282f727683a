//! The readers' classes that need no ONNX Runtime: hostile image headers and non-regular
//! files before any work, names that could leave the output folder, label rasters with
//! undeclared values and a thumbnail that does not decode, non-finite store rows, and
//! one-line I/O errors.

use super::{assert_ok, assert_refused, jpeg_claiming, mkfifo, png_claiming, s, snapshot};
use crate::common::{reefscout, tempdir};
use reefscout::store::file::{partial_path, progress_path, PartialStore, StoreDtype, StoreFile};
use reefscout::store::file::{StoreJob, StoreMeta};
use std::path::{Path, PathBuf};

fn fixture_model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/models/tokens_p.onnx")
}

/// `n` small PNGs in `dir`.
fn write_pngs(dir: &Path, n: usize) {
    std::fs::create_dir_all(dir).unwrap();
    for i in 0..n {
        let img = image::RgbImage::from_fn(28, 28, |x, y| {
            image::Rgb([x as u8 * 9, y as u8 * 9, i as u8 * 40])
        });
        img.save(dir.join(format!("img_{i:02}.png"))).unwrap();
    }
}

fn embed(images: &Path, out: &Path) -> std::process::Output {
    reefscout(&[
        "embed",
        "--model",
        s(&fixture_model()),
        "--images",
        s(images),
        "--out",
        s(out),
        "--size",
        "28",
    ])
}

/// Nothing of a store at `out`: no store, partial, progress or lock file.
fn assert_no_store(out: &Path) {
    for p in [
        out.to_path_buf(),
        partial_path(out),
        progress_path(out),
        reefscout::util::lock::lock_path(out),
    ] {
        assert!(!p.exists(), "{} was left", p.display());
    }
}

#[test]
fn image_headers_claiming_a_huge_size_are_refused_before_any_work() {
    let tmp = tempdir();
    for (name, bytes) in [
        ("huge.png", png_claiming(100_000, 100_000)),
        ("wide.png", png_claiming(1 << 20, 16)),
        ("huge.jpg", jpeg_claiming(65_000, 65_000)),
    ] {
        let imgs = tmp.path().join(format!("imgs-{name}"));
        write_pngs(&imgs, 2);
        std::fs::write(imgs.join(name), &bytes).unwrap();
        let before = snapshot(&imgs);
        let out = tmp.path().join(format!("{name}.safetensors"));
        // Sizes in compact units: 100000² px is "27.9 GiB decoded", not 11 digits.
        let line = assert_refused(&embed(&imgs, &out), &[name, "header claims", "limit"]);
        assert!(
            line.contains("iB decoded") && !line.contains(" bytes"),
            "{line}"
        );
        assert_no_store(&out);
        assert_eq!(snapshot(&imgs), before, "{name}: an input changed");
        // The decoder itself refuses the claim before allocating.
        let e = reefscout::embed::preprocess::decode_bytes(Path::new(name), &bytes)
            .unwrap_err()
            .to_string();
        assert!(e.contains("header claims") && e.contains(name), "{e}");
    }
}

#[test]
fn non_regular_files_among_the_images_are_refused() {
    let tmp = tempdir();
    // A FIFO named like an image: reading it would block for ever.
    let fifo_dir = tmp.path().join("fifo");
    write_pngs(&fifo_dir, 2);
    let fifo = fifo_dir.join("pipe.png");
    mkfifo(&fifo);
    // A directory named like an image.
    let dir_dir = tmp.path().join("dir");
    write_pngs(&dir_dir, 2);
    std::fs::create_dir(dir_dir.join("folder.jpg")).unwrap();
    // A list naming a device, and a device as the list itself.
    let list_dir = tmp.path().join("list");
    write_pngs(&list_dir, 1);
    std::fs::write(list_dir.join("list.txt"), "img_00.png\n/dev/zero\n").unwrap();
    let cases: [(PathBuf, &[&str]); 4] = [
        (
            fifo_dir.clone(),
            &["pipe.png", "not a regular file", "FIFO"],
        ),
        (
            dir_dir.clone(),
            &["folder.jpg", "not a regular file", "directory"],
        ),
        (
            list_dir.join("list.txt"),
            &["/dev/zero", "character device"],
        ),
        (
            PathBuf::from("/dev/zero"),
            &["/dev/zero", "image list is not a regular file"],
        ),
    ];
    for (i, (images, fragments)) in cases.iter().enumerate() {
        let before = snapshot(tmp.path());
        let out = tmp.path().join(format!("out{i}.safetensors"));
        assert_refused(&embed(images, &out), fragments);
        assert_no_store(&out);
        assert_eq!(snapshot(tmp.path()), before, "case {i}: an input changed");
    }
}

const SITE_TOML: &str = r#"name = "tiny"
[grid]
origin = [0.0, 0.0]
cell_size = 1.0
cols = 4
rows = 4
[images]
cameras = "cameras.csv"
dir = "images"
[ground_truth]
labels = "labels.png"
[ground_truth.species]
gorgonia = 1
[ground_truth.habitats]
sand = 10
"#;

/// A 4×4-cell site with one camera and an 8×8 label raster of `labels`.
fn tiny_site(dir: &Path, toml: &str, labels: &[u8]) {
    std::fs::create_dir_all(dir.join("images")).unwrap();
    std::fs::write(dir.join("site.toml"), toml).unwrap();
    std::fs::write(
        dir.join("cameras.csv"),
        "image,x,y,footprint_m\na.jpg,2.0,2.0,4.0\n",
    )
    .unwrap();
    image::GrayImage::from_raw(8, 8, labels.to_vec())
        .unwrap()
        .save(dir.join("labels.png"))
        .unwrap();
    std::fs::write(dir.join("images/a.jpg"), b"").unwrap();
}

fn clean_labels() -> Vec<u8> {
    (0..64).map(|i| if i % 9 == 0 { 1 } else { 10 }).collect()
}

#[test]
fn names_that_could_leave_the_output_folder_are_refused_at_load() {
    let tmp = tempdir();
    let cases: [(&str, &str, &str); 5] = [
        ("name = \"tiny\"", "name = \"../../etc\"", "field name"),
        ("name = \"tiny\"", "name = \"a/b\"", "path separator"),
        (
            "name = \"tiny\"",
            "name = \"two\\nlines\"",
            "control character",
        ),
        ("gorgonia = 1", "\"gor/gonia\" = 1", "ground_truth.species"),
        ("sand = 10", "\"..\" = 10", "ground_truth.habitats"),
    ];
    for (i, (from, to, fragment)) in cases.iter().enumerate() {
        let dir = tmp.path().join(format!("site{i}"));
        tiny_site(&dir, &SITE_TOML.replace(from, to), &clean_labels());
        let before = snapshot(&dir);
        let msg = assert_refused(
            &reefscout(&["site", "check", s(&dir)]),
            &["site.toml", fragment],
        );
        assert!(msg.contains("names output files"), "{msg}");
        assert_eq!(snapshot(&dir), before);
    }
    // Commas and quotes are fine: the CSV quotes them.
    let dir = tmp.path().join("ok");
    tiny_site(
        &dir,
        &SITE_TOML.replace("name = \"tiny\"", "name = 'reef, \"north\"'"),
        &clean_labels(),
    );
    assert_ok(&reefscout(&["site", "check", s(&dir)]));
}

#[test]
fn undeclared_label_values_and_an_undecodable_thumbnail_warn_with_counts() {
    let tmp = tempdir();
    let dir = tmp.path().join("site");
    // A lossy mask: 1 and 10 as declared, plus stray 2 (3 px) and 11 (5 px).
    let mut labels = clean_labels();
    labels[1..4].fill(2);
    labels[20..25].fill(11);
    let toml = SITE_TOML.replace(
        "dir = \"images\"",
        "dir = \"images\"\nthumbnail = \"thumb.png\"",
    );
    tiny_site(&dir, &toml, &labels);
    std::fs::write(dir.join("thumb.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let before = snapshot(&dir);
    let o = reefscout(&["site", "check", s(&dir), "--json"]);
    assert_ok(&o);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let warnings: Vec<&str> = v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_str().unwrap())
        .collect();
    let stray = warnings
        .iter()
        .find(|w| w.contains("does not declare"))
        .unwrap_or_else(|| panic!("no label warning in {warnings:?}"));
    assert!(
        stray.contains("8 of 64 pixels")
            && stray.contains("2 (3 px)")
            && stray.contains("11 (5 px)"),
        "{stray}"
    );
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("thumb.png") && w.contains("cannot decode")),
        "{warnings:?}"
    );
    assert_eq!(snapshot(&dir), before);
    // A clean mask gives no such warning.
    let clean = tmp.path().join("clean");
    tiny_site(&clean, SITE_TOML, &clean_labels());
    let o = reefscout(&["site", "check", s(&clean), "--json"]);
    assert_ok(&o);
    assert!(!String::from_utf8_lossy(&o.stdout).contains("does not declare"));

    // The same mask saved as a JPEG, the usual way a mask gets lossy: its stray values,
    // counted here from the decoded bytes, are what the warning reports.
    let jpeg = tmp.path().join("jpeg");
    tiny_site(&jpeg, SITE_TOML, &clean_labels());
    // 5 px a label pixel, so edges fall inside the JPEG's 8×8 blocks and ring.
    let big: Vec<u8> = (0..40 * 40)
        .map(|i| clean_labels()[(i / 40 / 5) * 8 + (i % 40) / 5])
        .collect();
    let mut bytes = Vec::new();
    image::GrayImage::from_raw(40, 40, big)
        .unwrap()
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
    std::fs::write(jpeg.join("labels.png"), &bytes).unwrap();
    let decoded = image::load_from_memory(&bytes).unwrap().to_luma8();
    let stray = decoded
        .pixels()
        .filter(|p| ![0, 1, 10].contains(&p.0[0]))
        .count();
    assert!(stray > 0, "the JPEG kept every value");
    let o = reefscout(&["site", "check", s(&jpeg), "--json"]);
    assert_ok(&o);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains(&format!("{stray} of 1600 pixels")),
        "{stray}: {out}"
    );
}

#[test]
fn a_non_finite_store_row_is_refused_naming_the_image_and_row() {
    let tmp = tempdir();
    let out = tmp.path().join("s.safetensors");
    for dtype in [StoreDtype::F32, StoreDtype::F16] {
        let job = StoreJob {
            model: "m.onnx".into(),
            model_sha256: "0".repeat(64),
            size: 28,
            patch_size: 14,
            images: vec!["a.jpg".into(), "b.jpg".into(), "c.jpg".into()],
            dtype,
            inference: Default::default(),
        };
        let meta = StoreMeta {
            job,
            grid_side: 2,
            dim: 3,
            cls: false,
            registers: 0,
        };
        let mut w = PartialStore::create(&out, meta).unwrap();
        let mut rows = vec![0.5f32; 3 * 4 * 3];
        rows[12 + 2 * 3 + 1] = f32::INFINITY; // image b.jpg, patch 2, dim 1
        w.append(&rows).unwrap();
        w.finish().unwrap();
        let store = StoreFile::open(&out).unwrap();
        for order in [vec![0, 1, 2], vec![2, 1]] {
            let e = store.patch_store(&order).unwrap_err().to_string();
            assert!(
                e.contains("s.safetensors")
                    && e.contains("image b.jpg (row 1)")
                    && e.contains("patch 2, dim 1"),
                "{dtype:?} {order:?}: {e}"
            );
        }
        assert!(store.patch_store(&[0, 2]).is_ok());
    }
}

#[test]
fn an_io_error_prints_the_os_error_once() {
    let tmp = tempdir();
    let missing = tmp.path().join("nowhere");
    let msg = assert_refused(&reefscout(&["site", "check", s(&missing)]), &["site.toml"]);
    let os = std::io::Error::from_raw_os_error(2).to_string();
    let os = os.split(" (os error").next().unwrap();
    assert_eq!(msg.matches(os).count(), 1, "{msg}");
    // A file where a folder should be (ENOTDIR), and an experiment file that is missing.
    let file = tmp.path().join("a_file");
    std::fs::write(&file, b"x").unwrap();
    let msg = assert_refused(
        &reefscout(&["site", "check", s(&file.join("sub"))]),
        &["sub"],
    );
    let os = std::io::Error::from_raw_os_error(20).to_string();
    let os = os.split(" (os error").next().unwrap();
    assert_eq!(msg.matches(os).count(), 1, "{msg}");
    let exp = tmp.path().join("none.toml");
    let out = tmp.path().join("out");
    let msg = assert_refused(
        &reefscout(&["evaluate", s(&exp), "--out", s(&out)]),
        &["none.toml"],
    );
    assert_eq!(msg.matches("No such file or directory").count(), 1, "{msg}");
    assert!(!out.exists());
}

#[test]
fn help_shows_list_defaults_in_the_syntax_the_parser_accepts() {
    let o = reefscout(&["score", "--help"]);
    let help = String::from_utf8_lossy(&o.stdout);
    assert!(help.contains("[default: 0.3,0.1]"), "{help}");
    assert!(help.contains("[default: target,context]"), "{help}");
    let o = reefscout(&["bench", "--help"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("[default: cpu,gpu]"));
}

#[test]
fn an_embed_output_that_is_an_input_or_not_a_file_is_refused() {
    let tmp = tempdir();
    let imgs = tmp.path().join("imgs");
    write_pngs(&imgs, 2);
    let link = tmp.path().join("link.safetensors");
    std::os::unix::fs::symlink(imgs.join("img_01.png"), &link).unwrap();
    let model_copy = tmp.path().join("m.onnx");
    std::fs::copy(fixture_model(), &model_copy).unwrap();
    let before = snapshot(tmp.path());
    let spelled = imgs.join("../imgs/./img_00.png");
    for (out, fragments) in [
        (spelled, vec!["--out", "is the input", "img_00.png"]),
        (link.clone(), vec!["--out", "is the input", "img_01.png"]),
        (
            PathBuf::from("/dev/null"),
            vec!["--out", "character device"],
        ),
        (
            PathBuf::from("/proc/reefscout.safetensors"),
            vec!["--out", "its folder cannot be written"],
        ),
    ] {
        assert_refused(&embed(&imgs, &out), &fragments);
        assert_eq!(snapshot(tmp.path()), before, "{}", out.display());
    }
    // The model as the output.
    let o = reefscout(&[
        "embed",
        "--model",
        s(&model_copy),
        "--images",
        s(&imgs),
        "--out",
        s(&model_copy),
        "--size",
        "28",
    ]);
    assert_refused(&o, &["--out", "is the input", "m.onnx"]);
    assert_eq!(snapshot(tmp.path()), before);
    assert!(!std::fs::metadata("/dev/null").unwrap().is_file());
}

#[test]
fn list_defaults_parse_to_the_values_shown() {
    // `--help` shows each list default in the syntax the parser takes back.
    let help = |args: &[&str]| {
        let o = crate::common::reefscout(args);
        assert!(o.status.success());
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let score = help(&["score", "--help"]);
    assert!(score.contains("[default: 0.3,0.1]"), "{score}");
    assert!(score.contains("[default: target,context]"), "{score}");
    let bench = help(&["bench", "--help"]);
    assert!(bench.contains("[default: cpu,gpu]"), "{bench}");
    // And those texts parse: the refusal is about the shape, not the flags.
    let o = crate::common::reefscout(&["bench", "--backends", "cpu,gpu", "--shapes", "nope"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("nope"), "{err}");
    assert!(!err.contains("--backends"), "{err}");
}

#[test]
fn size_flags_whose_buffers_cannot_fit_in_memory_are_refused_before_any_work() {
    let tmp = tempdir();
    let imgs = tmp.path().join("imgs");
    write_pngs(&imgs, 1);
    let before = snapshot(tmp.path());
    let out = tmp.path().join("out");
    let store = tmp.path().join("s.safetensors");
    let model = fixture_model();
    // Each estimate is petabytes, past any machine's memory.
    let cases: [(Vec<&str>, &[&str]); 3] = [
        (
            vec![
                "demo",
                "--grid",
                "100000",
                "--dim",
                "4096",
                "--out",
                s(&out),
            ],
            &[
                "--grid 100000 --patch-side 37 --dim 4096",
                "embedding store",
                "of memory",
            ],
        ),
        (
            vec![
                "synth",
                "--site",
                "patchy",
                "--out",
                s(&out),
                "--grid",
                "100000",
                "--site-m",
                "2000",
                "--jitter-cm",
                "0",
            ],
            &[
                "--grid 100000 --site-m 2000 --image-px 518",
                "orthomosaic",
                "of memory",
            ],
        ),
        (
            vec![
                "embed",
                "--model",
                s(&model),
                "--images",
                s(&imgs),
                "--out",
                s(&store),
                "--batch",
                "1000000000",
            ],
            &["--batch 1000000000 --size 518", "input batch", "of memory"],
        ),
    ];
    for (args, fragments) in cases {
        let t0 = std::time::Instant::now();
        let o = reefscout(&args);
        let line = assert_refused(&o, fragments);
        assert!(line.contains("TiB"), "compact size: {line}");
        assert!(
            t0.elapsed().as_secs() < 5,
            "{args:?}: refused only after work"
        );
        assert!(!out.exists() && !store.exists(), "{args:?} wrote an output");
        assert_eq!(snapshot(tmp.path()), before, "{args:?}: an input changed");
    }
}

#[test]
fn every_default_that_help_shows_parses_back_on_every_command() {
    let commands = crate::common::every_command();
    assert!(commands.len() >= 11, "{commands:?}");
    // The control: a value the parser refuses fails even beside `--help`.
    assert!(!reefscout(&["simulate", "--trials", "abc", "--help"])
        .status
        .success());
    let mut checked = 0;
    for cmd in &commands {
        let mut args: Vec<&str> = cmd.iter().map(String::as_str).collect();
        args.push("--help");
        let help = String::from_utf8_lossy(&reefscout(&args).stdout).into_owned();
        for (flag, value) in crate::common::shown_defaults(&help) {
            // The value is parsed before `--help` is acted on: a default the parser does
            // not take back is an error here.
            let mut argv: Vec<&str> = cmd.iter().map(String::as_str).collect();
            argv.extend([flag.as_str(), value.as_str(), "--help"]);
            let o = reefscout(&argv);
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(o.status.success(), "{cmd:?} {flag} {value}: {err}");
            checked += 1;
        }
    }
    // simulate alone shows 10 or so; every command together, many more.
    assert!(checked >= 30, "only {checked} defaults found");
    eprintln!(
        "{checked} shown defaults parse back, over {} commands",
        commands.len()
    );
}
