//! `reefscout embed` and `reefscout store info` through the built binary: the store's
//! values and metadata, directory and list inputs, f16, one-line errors that leave no store
//! (and an existing store untouched), a run killed halfway and resumed, and `score` reading
//! an embed store.

use super::{
    fixture, have_onnxruntime, patch_moments, preprocess_path, random_rgb8, save, write_images,
};
use crate::common::{reefscout, rng, tempdir};
use reefscout::store::file::{partial_path, progress_path, StoreDtype, StoreFile};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::process::Output;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn embed(model: &Path, images: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "embed",
        "--model",
        s(model),
        "--images",
        s(images),
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    reefscout(&args)
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "failed: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn sha256_hex(path: &Path) -> String {
    Sha256::digest(std::fs::read(path).unwrap())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Checks every row of `store` against the fixture model's moments of each image.
fn assert_rows_are_moments(store: &StoreFile, images: &[PathBuf], size: u32, tol: f32) {
    let all: Vec<usize> = (0..images.len()).collect();
    let ps = store.patch_store(&all).unwrap();
    for (i, path) in images.iter().enumerate() {
        let want = patch_moments(&preprocess_path(path, size), size as usize);
        for (p, token) in want.iter().enumerate() {
            let got = ps.patch(i, p);
            for k in 0..6 {
                assert!(
                    (got[k] - token[k]).abs() <= tol * token[k].abs().max(1.0),
                    "{} patch {p} dim {k}: {} vs {}",
                    path.display(),
                    got[k],
                    token[k]
                );
            }
        }
    }
}

#[test]
fn embed_writes_the_patch_tokens_and_store_info_describes_them() {
    if !have_onnxruntime("embed_writes_the_patch_tokens_and_store_info_describes_them") {
        return;
    }
    let dir = tempdir();
    let imgs = dir.path().join("imgs");
    std::fs::create_dir(&imgs).unwrap();
    let mut r = rng(21);
    // Mixed sizes and extensions (case-insensitive); a text file that must be ignored.
    let names = ["a.png", "b.PNG", "c.tif", "d.jpg", "e.jpeg"];
    for (i, n) in names.iter().enumerate() {
        save(
            &random_rgb8(&mut r, 30 + 9 * i as u32, 60 - 5 * i as u32),
            &imgs.join(n),
        );
    }
    std::fs::write(imgs.join("notes.txt"), "not an image").unwrap();
    let out = dir.path().join("store.safetensors");
    let model = fixture("tokens_reg4.onnx");
    let stdout = ok(&embed(
        &model,
        &imgs,
        &out,
        &["--size", "28", "--batch", "2"],
    ));
    assert!(stdout.contains("images/s"), "{stdout}");
    assert!(!partial_path(&out).exists() && !progress_path(&out).exists());

    let store = StoreFile::open(&out).unwrap();
    let m = store.meta();
    assert_eq!(m.job.images, names);
    assert_eq!((m.images(), m.patches(), m.dim, m.grid_side), (5, 4, 6, 2));
    assert_eq!(
        (m.cls, m.registers, m.job.size, m.job.patch_size),
        (true, 4, 28, 14)
    );
    assert_eq!(m.job.model, "tokens_reg4.onnx");
    assert_eq!(m.job.model_sha256, sha256_hex(&model));
    assert_eq!(m.job.dtype, StoreDtype::F32);
    let paths: Vec<PathBuf> = names.iter().map(|n| imgs.join(n)).collect();
    assert_rows_are_moments(&store, &paths, 28, 1e-5);

    let info = ok(&reefscout(&["store", "info", s(&out)]));
    for want in [
        "patches [5, 4, 6] F32",
        "tokens_reg4.onnx",
        &m.job.model_sha256,
        "28 px crop, 14 px patches, 2×2 grid",
        "CLS + 4 registers + 4 patches",
        "images   5: a.png, b.PNG, c.tif, d.jpg, e.jpeg",
        "reefscout-embeddings/1",
    ] {
        assert!(info.contains(want), "`{want}` missing from:\n{info}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&ok(&reefscout(&["store", "info", "--json", s(&out)]))).unwrap();
    assert_eq!(json["shape"], serde_json::json!([5, 4, 6]));
    assert_eq!(json["dtype"], "F32");
    assert_eq!(json["registers"], 4);
    assert_eq!(json["cls"], true);
    assert_eq!(json["grid_side"], 2);
    assert_eq!(json["images"], 5);
    assert_eq!(json["names"][4], "e.jpeg");
    assert_eq!(json["bytes"], std::fs::metadata(&out).unwrap().len());
}

#[test]
fn store_info_abbreviates_a_long_image_list() {
    if !have_onnxruntime("store_info_abbreviates_a_long_image_list") {
        return;
    }
    let dir = tempdir();
    write_images(&dir.path().join("imgs"), 22, 9, 28, 28);
    let out = dir.path().join("s.safetensors");
    ok(&embed(
        &fixture("tokens_p.onnx"),
        &dir.path().join("imgs"),
        &out,
        &["--size", "28"],
    ));
    let info = ok(&reefscout(&["store", "info", s(&out)]));
    assert!(
        info.contains(
            "images   9: img_00.png, img_01.png, img_02.png, …, img_06.png, img_07.png, img_08.png"
        ),
        "{info}"
    );
    assert!(info.contains("tokens   4 patches"), "{info}");
}

#[test]
fn a_list_file_names_images_relative_to_itself_in_its_order() {
    if !have_onnxruntime("a_list_file_names_images_relative_to_itself_in_its_order") {
        return;
    }
    let dir = tempdir();
    let paths = write_images(&dir.path().join("lists/sub"), 23, 3, 40, 30);
    let list = dir.path().join("lists/images.txt");
    std::fs::write(
        &list,
        "# three images\nsub/img_02.png\n\nsub/img_00.png\r\nsub/img_01.png\n",
    )
    .unwrap();
    let out = dir.path().join("s.safetensors");
    ok(&embed(
        &fixture("tokens_cls.onnx"),
        &list,
        &out,
        &["--size", "28", "--f16"],
    ));
    let store = StoreFile::open(&out).unwrap();
    assert_eq!(
        store.meta().job.images,
        ["sub/img_02.png", "sub/img_00.png", "sub/img_01.png"]
    );
    assert_eq!(store.meta().job.dtype, StoreDtype::F16);
    assert_eq!((store.meta().cls, store.meta().registers), (true, 0));
    assert_eq!(store.image_index("sub/img_00.png"), Some(1));
    let order = [paths[2].clone(), paths[0].clone(), paths[1].clone()];
    assert_rows_are_moments(&store, &order, 28, 2e-3); // f16: 11-bit mantissa
}

/// One bad input: a one-line error naming `name`, no backtrace, nothing at a fresh store
/// path, and an existing store at another path left byte for byte.
fn assert_refused(o: &Output, name: &str, fresh: &Path) {
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{name} accepted; stderr: {stderr}");
    assert_eq!(
        stderr.trim_end().lines().count(),
        1,
        "not one line:\n{stderr}"
    );
    assert!(stderr.starts_with("error: "), "{stderr}");
    assert!(stderr.contains(name), "`{name}` not named in: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!fresh.exists(), "a store was left at {}", fresh.display());
}

#[test]
fn bad_input_gets_a_one_line_error_and_never_touches_a_store() {
    if !have_onnxruntime("bad_input_gets_a_one_line_error_and_never_touches_a_store") {
        return;
    }
    let dir = tempdir();
    let good = dir.path().join("good");
    write_images(&good, 24, 3, 28, 28);
    let model = fixture("tokens_reg4.onnx");
    let existing = dir.path().join("existing.safetensors");
    ok(&embed(&model, &good, &existing, &["--size", "28"]));
    let before = std::fs::read(&existing).unwrap();

    // Each case: a folder with good images plus one bad file.
    let mut jpeg = Vec::new();
    random_rgb8(&mut rng(25), 64, 64)
        .write_to(
            &mut std::io::Cursor::new(&mut jpeg),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
    let garbage: Vec<u8> = [0xFF, 0xD8, 0xFF, 0xE0]
        .into_iter()
        .chain((0..500u32).map(|i| (i * 7 % 251) as u8))
        .collect();
    let mut tiny = Vec::new();
    random_rgb8(&mut rng(26), 40, 13)
        .write_to(
            &mut std::io::Cursor::new(&mut tiny),
            image::ImageFormat::Png,
        )
        .unwrap();
    let cases: [(&str, &[u8]); 4] = [
        ("corrupt.jpg", &garbage),
        ("truncated.jpg", &jpeg[..jpeg.len() / 3]),
        ("empty.png", b""),
        ("tiny.png", &tiny),
    ];
    for (name, bytes) in cases {
        let imgs = dir.path().join(format!("case-{name}"));
        write_images(&imgs, 27, 2, 28, 28);
        std::fs::write(imgs.join(name), bytes).unwrap();
        let fresh = dir.path().join(format!("{name}.safetensors"));
        assert_refused(
            &embed(&model, &imgs, &fresh, &["--size", "28"]),
            name,
            &fresh,
        );
        assert!(!partial_path(&fresh).exists(), "{name}: partial left");
        // The same bad input aimed at the existing store leaves it as it was.
        assert_refused(
            &embed(&model, &imgs, &existing, &["--size", "28"]),
            name,
            &fresh,
        );
        assert_eq!(std::fs::read(&existing).unwrap(), before, "{name}");
    }
    for (model, name) in [
        (fixture("bad_rank.onnx"), "bad_rank.onnx"),
        (fixture("two_inputs.onnx"), "two_inputs.onnx"),
    ] {
        let fresh = dir.path().join(format!("{name}.safetensors"));
        assert_refused(
            &embed(&model, &good, &fresh, &["--size", "28"]),
            name,
            &fresh,
        );
        assert_refused(
            &embed(&model, &good, &existing, &["--size", "28"]),
            name,
            &fresh,
        );
        assert_eq!(std::fs::read(&existing).unwrap(), before, "{name}");
    }
    let fresh = dir.path().join("size.safetensors");
    assert_refused(
        &embed(&model, &good, &fresh, &["--size", "500"]),
        "--size",
        &fresh,
    );
    assert_refused(
        &embed(&model, &good, &existing, &["--size", "500"]),
        "--size",
        &fresh,
    );
    assert_eq!(std::fs::read(&existing).unwrap(), before);
}

fn completed(progress: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(progress).ok()?;
    serde_json::from_str::<serde_json::Value>(&text).ok()?["completed"].as_u64()
}

#[test]
fn a_run_killed_halfway_resumes_to_the_same_bytes_as_one_full_run() {
    if !have_onnxruntime("a_run_killed_halfway_resumes_to_the_same_bytes_as_one_full_run") {
        return;
    }
    let dir = tempdir();
    // Large images and --batch 1, so that each image takes a visible time.
    let imgs = dir.path().join("imgs");
    let n = 16;
    write_images(&imgs, 28, n, 1400, 1100);
    let model = fixture("tokens_reg4.onnx");
    let full = dir.path().join("full.safetensors");
    ok(&embed(
        &model,
        &imgs,
        &full,
        &["--size", "112", "--batch", "1"],
    ));

    let out = dir.path().join("resumed.safetensors");
    let progress = progress_path(&out);
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
        .args([
            "embed",
            "--model",
            s(&model),
            "--images",
            s(&imgs),
            "--out",
            s(&out),
        ])
        .args(["--size", "112", "--batch", "1"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    let caught = loop {
        if let Some(k) = completed(&progress) {
            if k >= 1 {
                child.kill().unwrap(); // SIGKILL
                child.wait().unwrap();
                break k;
            }
        }
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run finished ({status}) before it could be killed; make it slower");
        }
        assert!(
            started.elapsed().as_secs() < 120,
            "no progress after 2 minutes"
        );
        std::thread::sleep(std::time::Duration::from_millis(2));
    };
    assert!(
        !out.exists(),
        "killed after {caught} images, yet a store exists"
    );
    let done = completed(&progress).unwrap();
    assert!(
        done >= 1 && done < n as u64,
        "killed with {done} of {n} done"
    );

    let o = embed(&model, &imgs, &out, &["--size", "112", "--batch", "1"]);
    ok(&o);
    let notices = String::from_utf8_lossy(&o.stderr);
    assert!(notices.contains("resuming"), "{notices}");
    assert!(!partial_path(&out).exists() && !progress.exists());
    assert!(
        std::fs::read(&out).unwrap() == std::fs::read(&full).unwrap(),
        "the resumed store differs from the full run's"
    );
}

#[test]
fn a_partial_of_another_job_is_replaced_with_a_notice() {
    if !have_onnxruntime("a_partial_of_another_job_is_replaced_with_a_notice") {
        return;
    }
    let dir = tempdir();
    let imgs = dir.path().join("imgs");
    write_images(&imgs, 29, 3, 28, 28);
    let out = dir.path().join("s.safetensors");
    std::fs::write(partial_path(&out), b"half a file").unwrap();
    std::fs::write(progress_path(&out), b"{}").unwrap();
    let o = embed(&fixture("tokens_p.onnx"), &imgs, &out, &["--size", "28"]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("starting over"));
    assert!(StoreFile::open(&out).is_ok());
    assert!(!partial_path(&out).exists() && !progress_path(&out).exists());
}

#[test]
fn score_reads_a_store_written_by_embed() {
    if !have_onnxruntime("score_reads_a_store_written_by_embed") {
        return;
    }
    let dir = tempdir();
    let imgs = dir.path().join("imgs");
    write_images(&imgs, 30, 2, 56, 56);
    let store_path = dir.path().join("s.safetensors");
    ok(&embed(
        &fixture("tokens_reg4.onnx"),
        &imgs,
        &store_path,
        &["--size", "56"],
    ));
    let store = StoreFile::open(&store_path).unwrap();
    let ps = store.patch_store(&[0, 1]).unwrap();
    // One exemplar: patch 5 of image 1. Its own cosine is 1.
    let exemplar: Vec<f32> = ps.patch(1, 5).to_vec();
    let ex_path = dir.path().join("ex.safetensors");
    let bytes = bytemuck::cast_slice::<f32, u8>(&exemplar).to_vec();
    let view =
        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![1, 6], &bytes).unwrap();
    std::fs::write(
        &ex_path,
        safetensors::serialize([("target", view)], None).unwrap(),
    )
    .unwrap();
    let scores = dir.path().join("scores.safetensors");
    ok(&reefscout(&[
        "score",
        "--patches",
        s(&store_path),
        "--exemplars",
        s(&ex_path),
        "--classes",
        "target",
        "--sigma",
        "0.3",
        "--split",
        "2",
        "--backend",
        "cpu",
        "--out",
        s(&scores),
    ]));
    let bytes = std::fs::read(&scores).unwrap();
    let t = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let score = t.tensor("score").unwrap();
    assert_eq!(score.shape(), &[2, 16]);
    let values: Vec<f32> = bytemuck::pod_collect_to_vec(score.data());
    assert!((values[16 + 5] - 1.0).abs() < 1e-5, "{}", values[16 + 5]);
    for (k, v) in values.iter().enumerate() {
        let (i, p) = (k / 16, k % 16);
        let x = ps.patch(i, p);
        let cos = x.iter().zip(&exemplar).map(|(a, b)| a * b).sum::<f32>()
            / (x.iter().map(|a| a * a).sum::<f32>().sqrt()
                * exemplar.iter().map(|a| a * a).sum::<f32>().sqrt());
        if (cos - 0.3).abs() < 1e-4 {
            continue; // either side of the threshold is right
        }
        let want = if cos >= 0.3 { cos } else { 0.0 };
        assert!(
            (v - want).abs() < 1e-4,
            "image {i} patch {p}: {v} vs {want}"
        );
    }
}

#[test]
fn a_missing_onnx_runtime_is_one_line_that_says_how_to_install_it() {
    let dir = tempdir();
    let imgs = dir.path().join("imgs");
    write_images(&imgs, 31, 1, 28, 28);
    let out = dir.path().join("s.safetensors");
    let missing = dir.path().join("no-libonnxruntime.so");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
        .args(["embed", "--model", s(&fixture("tokens_p.onnx"))])
        .args(["--images", s(&imgs), "--out", s(&out), "--size", "28"])
        .env("ORT_DYLIB_PATH", &missing)
        .output()
        .unwrap();
    assert_refused(&o, "no-libonnxruntime.so", &out);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("python3 -m pip install onnxruntime==1.31.1"),
        "{stderr}"
    );
}
