//! `embed --runtime openvino [--precision bf16]`: the same preprocessing, interface check
//! and token slicing as ONNX Runtime (the fixture models' exact moments, and the same
//! refusals), bf16 stores against the f32 store by mean patch cosine on a rendered site and
//! on the real photos, the runtime and precision in the store and in `store info`, a resume
//! with other flags refused, and the one-line install hint where the library is missing.
//!
//! The bundled descriptor is held to the issue's 0.999 too. OpenVINO runs every operation in
//! bf16, not only the products, so a feature computed as a difference of large values loses
//! its digits: the descriptor once took √(E[x²] − E[x]²), centred log energies after the log
//! and expanded its colour distances into a cancelling 1×1 conv, and measured about 0.995.
//! It now centres each feature where it is computed (`tools/descriptor.py`). Where the CPU
//! has no bf16 unit OpenVINO runs f32 and says so, and the bf16 tests say they checked f32;
//! `tools/bf16_emulate.py` then stands in: it rounds every op's output and the Conv/MatMul
//! weights to bf16, as OpenVINO does, more often than its fused kernels do, and ONNX Runtime
//! runs the result. It measured the old descriptor at 0.9946 / 0.9941 (OpenVINO on AMX:
//! 0.995 / 0.994) and measures the bundled one at 0.9997 / 0.9996 (rendered site / photos).
//! A small random ViT (`tools/make_vit_random.py`, built by the test) is held to 0.999 as
//! well. Each test prints what it measured.
//!
//! Tests that need OpenVINO find it the way the binary does; where it is missing they print
//! a notice and pass, except under CI (`CI` set), where they fail.

use super::{fixture, have_onnxruntime, patch_moments, preprocess_path, write_images};
use crate::common::{reefscout, tempdir};
use reefscout::embed::openvino::{find_openvino, Model, INSTALL_HINT};
use reefscout::store::file::{partial_path, PartialStore, StoreFile, StoreJob, StoreMeta};
use reefscout::store::provenance::{Inference, Precision, Runtime};
use std::path::{Path, PathBuf};
use std::process::Output;

/// Whether OpenVINO can be found; prints a notice when it cannot (and fails under CI).
pub fn have_openvino(test: &str) -> bool {
    match find_openvino() {
        Ok(_) => true,
        Err(e) if std::env::var_os("CI").is_some() => panic!("{test}: {e}"),
        Err(e) => {
            eprintln!("skipping {test}: {e}");
            false
        }
    }
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn descriptor() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/descriptor.onnx")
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

const BF16: [&str; 4] = ["--runtime", "openvino", "--precision", "bf16"];

/// The mean and the smallest cosine between the same patch of two stores of the same
/// images.
fn patch_cosines(a: &Path, b: &Path) -> (f64, f64) {
    let (a, b) = (StoreFile::open(a).unwrap(), StoreFile::open(b).unwrap());
    assert_eq!(a.meta().job.images, b.meta().job.images);
    let (n, p) = (a.meta().images(), a.meta().patches());
    let all: Vec<usize> = (0..n).collect();
    let (pa, pb) = (a.patch_store(&all).unwrap(), b.patch_store(&all).unwrap());
    let (mut sum, mut min) = (0f64, f64::MAX);
    for i in 0..n {
        for k in 0..p {
            let (x, y) = (pa.patch(i, k), pb.patch(i, k));
            let dot: f64 = x.iter().zip(y).map(|(u, v)| *u as f64 * *v as f64).sum();
            let nx: f64 = x.iter().map(|u| (*u as f64).powi(2)).sum::<f64>().sqrt();
            let ny: f64 = y.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
            let c = dot / (nx * ny).max(1e-30);
            sum += c;
            min = min.min(c);
        }
    }
    (sum / (n * p) as f64, min)
}

/// The mean patch cosine a bf16 store of the bundled descriptor must reach against its f32
/// store, in OpenVINO and in the emulation.
const DESCRIPTOR_BF16_BAR: f64 = 0.999;

/// Embeds `images` with the bundled descriptor on ONNX Runtime f32 and on OpenVINO bf16,
/// and checks the mean patch cosine between the stores, printing it.
fn bf16_against_f32(what: &str, images: &Path) {
    let dir = tempdir();
    let (f32_store, bf16_store) = (dir.path().join("f32.st"), dir.path().join("bf16.st"));
    ok(&embed(&descriptor(), images, &f32_store, &[]));
    ok(&embed(&descriptor(), images, &bf16_store, &BF16));
    let m = StoreFile::open(&bf16_store).unwrap().meta().clone();
    assert_eq!(m.job.inference.runtime, Runtime::OpenVino);
    let (mean, min) = patch_cosines(&f32_store, &bf16_store);
    eprintln!(
        "{what}: OpenVINO {} against ONNX Runtime f32, {} images × {} patches: mean patch cosine {mean:.6}, smallest {min:.6}",
        m.job.inference.precision.name(),
        m.images(),
        m.patches()
    );
    if m.job.inference.precision != Precision::Bf16 {
        eprintln!(
            "{what}: this CPU has no bf16 unit, so OpenVINO ran f32 and the bf16 bar was checked on f32 only; the emulated bf16 test stands in"
        );
    }
    assert!(
        mean >= DESCRIPTOR_BF16_BAR,
        "{what}: mean patch cosine {mean}"
    );
    // OpenVINO in f32 is ONNX Runtime's store to rounding: only the runtime differs.
    let ov_f32 = dir.path().join("ov-f32.st");
    ok(&embed(
        &descriptor(),
        images,
        &ov_f32,
        &["--runtime", "openvino"],
    ));
    let (mean, min) = patch_cosines(&f32_store, &ov_f32);
    eprintln!("{what}: OpenVINO f32 against ONNX Runtime f32: mean patch cosine 1 − {:.1e}, smallest 1 − {:.1e}", 1.0 - mean, 1.0 - min);
    assert!(
        min >= 0.99999,
        "{what}: OpenVINO f32 smallest patch cosine {min}"
    );
}

#[test]
fn bf16_embeddings_match_f32_on_a_rendered_site() {
    if !have_onnxruntime("bf16_embeddings_match_f32_on_a_rendered_site")
        || !have_openvino("bf16_embeddings_match_f32_on_a_rendered_site")
    {
        return;
    }
    let dir = tempdir();
    bf16_against_f32("rendered site", &rendered_site(dir.path()));
}

/// A 4×4 rendered sparse site in `dir`; returns its images folder.
fn rendered_site(dir: &Path) -> PathBuf {
    let site = dir.join("site");
    ok(&reefscout(&[
        "synth",
        "--site",
        "sparse",
        "--out",
        s(&site),
        "--grid",
        "4",
        "--image-px",
        "252",
    ]));
    site.join("images")
}

/// The real photos, or `None` with a notice where the folder is absent.
fn coral_photos(what: &str) -> Option<PathBuf> {
    let photos = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/coral-photos");
    if photos.join("quadrat_05.jpg").is_file() {
        return Some(photos);
    }
    eprintln!("skipping {what}: {} is absent", photos.display());
    None
}

#[test]
fn bf16_embeddings_match_f32_on_the_coral_photos() {
    let test = "bf16_embeddings_match_f32_on_the_coral_photos";
    let Some(photos) = coral_photos(test) else {
        return;
    };
    if !have_onnxruntime(test) || !have_openvino(test) {
        return;
    }
    bf16_against_f32("coral photos", &photos);
}

/// Writes `tools/bf16_emulate.py`'s rewrite of the bundled descriptor into `dir`, or returns
/// `None` with a notice where python3 or its onnx package is missing (a failure under CI).
fn emulated_descriptor(test: &str, dir: &Path) -> Option<PathBuf> {
    let out = dir.join("descriptor-bf16-emulated.onnx");
    let tool = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/bf16_emulate.py");
    let made = std::process::Command::new("python3")
        .arg(&tool)
        .args(["--model", s(&descriptor()), "--out", s(&out)])
        .output();
    match made {
        Ok(o) if o.status.success() => Some(out),
        other => {
            let why = format!("{test}: {} did not run: {other:?}", tool.display());
            if std::env::var_os("CI").is_some() {
                panic!("{why}");
            }
            eprintln!("skipping {why}");
            None
        }
    }
}

/// Embeds `images` with the bundled descriptor and with its bf16 emulation, both on ONNX
/// Runtime, and checks the mean patch cosine between the stores, printing it.
fn emulated_against_f32(test: &str, what: &str, images: &Path, dir: &Path) {
    let Some(model) = emulated_descriptor(test, dir) else {
        return;
    };
    let (f32_store, emulated) = (dir.join("f32.st"), dir.join("emulated.st"));
    ok(&embed(&descriptor(), images, &f32_store, &[]));
    ok(&embed(&model, images, &emulated, &[]));
    let (mean, min) = patch_cosines(&f32_store, &emulated);
    let m = StoreFile::open(&emulated).unwrap().meta().clone();
    eprintln!(
        "{what}: emulated bf16 (tools/bf16_emulate.py) against f32, {} images × {} patches: mean patch cosine {mean:.6}, smallest {min:.6}",
        m.images(),
        m.patches()
    );
    assert!(
        mean >= DESCRIPTOR_BF16_BAR,
        "{what}: emulated bf16 mean patch cosine {mean}"
    );
    // bf16 rounding moves every token: a cosine of 1 would mean nothing was rounded.
    assert!(
        mean < 1.0 - 1e-6,
        "{what}: the emulation rounded nothing ({mean})"
    );
}

#[test]
fn the_descriptor_in_emulated_bf16_matches_f32_on_a_rendered_site() {
    let test = "the_descriptor_in_emulated_bf16_matches_f32_on_a_rendered_site";
    if !have_onnxruntime(test) {
        return;
    }
    let dir = tempdir();
    let images = rendered_site(dir.path());
    emulated_against_f32(test, "rendered site", &images, dir.path());
}

#[test]
fn the_descriptor_in_emulated_bf16_matches_f32_on_the_coral_photos() {
    let test = "the_descriptor_in_emulated_bf16_matches_f32_on_the_coral_photos";
    let Some(photos) = coral_photos(test) else {
        return;
    };
    if !have_onnxruntime(test) {
        return;
    }
    let dir = tempdir();
    emulated_against_f32(test, "coral photos", &photos, dir.path());
}

/// A random-weight ViT/14 (`tools/make_vit_random.py`) at 112 px, d = 64, 2 blocks: a
/// transformer, where bf16 holds up as it does for DINOv2 (ViT-B/14 at 518 px measured
/// 0.99999), unlike the descriptor's cancelling features.
#[test]
fn bf16_embeddings_of_a_small_vit_reach_0_999() {
    let test = "bf16_embeddings_of_a_small_vit_reach_0_999";
    if !have_onnxruntime(test) || !have_openvino(test) {
        return;
    }
    let dir = tempdir();
    let model = dir.path().join("vit.onnx");
    let tool = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/make_vit_random.py");
    let made = std::process::Command::new("python3")
        .arg(&tool)
        .args(["--out", s(&model), "--batch-dynamic", "--size", "112"])
        .args([
            "--dim", "64", "--depth", "2", "--heads", "4", "--mlp", "256",
        ])
        .output();
    match made {
        Ok(o) if o.status.success() => {}
        other => {
            let why = format!("{test}: {} did not run: {other:?}", tool.display());
            if std::env::var_os("CI").is_some() {
                panic!("{why}");
            }
            eprintln!("skipping {why}");
            return;
        }
    }
    let imgs = dir.path().join("imgs");
    write_images(&imgs, 46, 6, 120, 100);
    let (f32_store, bf16_store) = (dir.path().join("f32.st"), dir.path().join("bf16.st"));
    ok(&embed(&model, &imgs, &f32_store, &["--size", "112"]));
    ok(&embed(
        &model,
        &imgs,
        &bf16_store,
        &[&["--size", "112"][..], &BF16].concat(),
    ));
    let (mean, min) = patch_cosines(&f32_store, &bf16_store);
    eprintln!(
        "small ViT: OpenVINO bf16 against ONNX Runtime f32: mean patch cosine {mean:.6}, smallest {min:.6}"
    );
    assert!(mean >= 0.999, "mean patch cosine {mean}");
}

#[test]
fn openvino_f32_reads_the_tokens_exactly_as_onnx_runtime() {
    if !have_onnxruntime("openvino_f32_reads_the_tokens_exactly_as_onnx_runtime")
        || !have_openvino("openvino_f32_reads_the_tokens_exactly_as_onnx_runtime")
    {
        return;
    }
    let dir = tempdir();
    let imgs = dir.path().join("imgs");
    let paths = write_images(&imgs, 41, 5, 40, 30);
    // CLS + registers, CLS only and patches only: the shared slicing picks the patches.
    for name in ["tokens_reg4.onnx", "tokens_cls.onnx", "tokens_p.onnx"] {
        let (ort, ov) = (dir.path().join("ort.st"), dir.path().join("ov.st"));
        let _ = std::fs::remove_file(&ort);
        let _ = std::fs::remove_file(&ov);
        ok(&embed(
            &fixture(name),
            &imgs,
            &ort,
            &["--size", "28", "--batch", "2"],
        ));
        let stdout = ok(&embed(
            &fixture(name),
            &imgs,
            &ov,
            &["--size", "28", "--batch", "2", "--runtime", "openvino"],
        ));
        assert!(stdout.contains("openvino f32"), "{stdout}");
        let (a, b) = (
            StoreFile::open(&ort).unwrap(),
            StoreFile::open(&ov).unwrap(),
        );
        let (ma, mb) = (a.meta(), b.meta());
        assert_eq!(
            (ma.dim, ma.cls, ma.registers, &ma.job.images),
            (mb.dim, mb.cls, mb.registers, &mb.job.images),
            "{name}"
        );
        assert_eq!(
            mb.job.inference,
            Inference::new(Runtime::OpenVino, Precision::F32)
        );
        let all: Vec<usize> = (0..paths.len()).collect();
        let pb = b.patch_store(&all).unwrap();
        for (i, path) in paths.iter().enumerate() {
            let want = patch_moments(&preprocess_path(path, 28), 28);
            for (p, token) in want.iter().enumerate() {
                let got = pb.patch(i, p);
                for k in 0..6 {
                    assert!(
                        (got[k] - token[k]).abs() <= 1e-5 * token[k].abs().max(1.0),
                        "{name} {} patch {p} dim {k}: {} vs {}",
                        path.display(),
                        got[k],
                        token[k]
                    );
                }
            }
        }
    }
}

#[test]
fn openvino_refuses_the_same_wrong_interfaces_in_one_line() {
    if !have_openvino("openvino_refuses_the_same_wrong_interfaces_in_one_line") {
        return;
    }
    for (name, must) in [
        ("bad_rank.onnx", ["rank 2", "last_hidden_state"]),
        ("two_inputs.onnx", ["pixel_values", "pixel_mask"]),
    ] {
        let err = Model::open(&fixture(name), 28, 14, 2, Precision::F32)
            .err()
            .unwrap()
            .to_string();
        assert!(!err.contains('\n'), "{name}: {err}");
        assert!(err.contains(name), "{name}: {err}");
        for m in must {
            assert!(err.contains(m), "{name}: `{m}` missing from: {err}");
        }
    }
}

#[test]
fn the_store_records_the_runtime_and_precision_and_store_info_prints_them() {
    if !have_onnxruntime("the_store_records_the_runtime_and_precision_and_store_info_prints_them")
        || !have_openvino("the_store_records_the_runtime_and_precision_and_store_info_prints_them")
    {
        return;
    }
    let dir = tempdir();
    let imgs = dir.path().join("imgs");
    write_images(&imgs, 42, 2, 28, 28);
    let (ort, ov) = (dir.path().join("ort.st"), dir.path().join("ov.st"));
    let model = fixture("tokens_reg4.onnx");
    ok(&embed(&model, &imgs, &ort, &["--size", "28"]));
    let ov_run = embed(&model, &imgs, &ov, &[&["--size", "28"][..], &BF16].concat());
    ok(&ov_run);
    // Where the CPU has no bf16 unit OpenVINO runs f32, the run says so, and the store
    // records the precision that ran.
    let ran = if String::from_utf8_lossy(&ov_run.stderr).contains("no bf16 unit") {
        "f32"
    } else {
        "bf16"
    };

    // A default store has no new keys (byte-identical to one made before they existed)
    // and reads as ort/f32; the OpenVINO one records both.
    let header = |p: &Path| {
        let b = std::fs::read(p).unwrap();
        let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
        String::from_utf8(b[8..8 + n].to_vec()).unwrap()
    };
    assert!(!header(&ort).contains("runtime"), "{}", header(&ort));
    assert!(!header(&ort).contains("precision"), "{}", header(&ort));
    assert!(
        header(&ov).contains(r#""runtime":"openvino""#),
        "{}",
        header(&ov)
    );
    assert!(
        header(&ov).contains(&format!(r#""precision":"{ran}""#)),
        "{}",
        header(&ov)
    );

    let info = ok(&reefscout(&["store", "info", s(&ort)]));
    assert!(info.contains("runtime  ort, precision f32"), "{info}");
    let info = ok(&reefscout(&["store", "info", s(&ov)]));
    assert!(
        info.contains(&format!("runtime  openvino, precision {ran}")),
        "{info}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&ok(&reefscout(&["store", "info", "--json", s(&ov)]))).unwrap();
    assert_eq!(
        (&json["runtime"], &json["precision"]),
        (&serde_json::json!("openvino"), &serde_json::json!(ran))
    );
    let json: serde_json::Value =
        serde_json::from_str(&ok(&reefscout(&["store", "info", "--json", s(&ort)]))).unwrap();
    assert_eq!(
        (&json["runtime"], &json["precision"]),
        (&serde_json::json!("ort"), &serde_json::json!("f32"))
    );

    // An unknown runtime in the metadata is refused by key (same length, so the header
    // stays valid).
    let bytes = std::fs::read(&ov).unwrap();
    let key = br#""runtime":"openvino""#;
    let at = bytes.windows(key.len()).position(|w| w == key).unwrap();
    let mut bad = bytes.clone();
    bad[at..at + 20].copy_from_slice(br#""runtime":"openvinx""#);
    let bad_path = dir.path().join("bad.st");
    std::fs::write(&bad_path, bad).unwrap();
    let o = reefscout(&["store", "info", s(&bad_path)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("metadata runtime `openvinx`") && err.contains("bad.st"),
        "{err}"
    );
}

#[test]
fn a_partial_store_of_another_runtime_is_not_resumed_or_discarded() {
    if !have_onnxruntime("a_partial_store_of_another_runtime_is_not_resumed_or_discarded") {
        return;
    }
    let dir = tempdir();
    let imgs = dir.path().join("imgs");
    write_images(&imgs, 43, 3, 28, 28);
    let out = dir.path().join("s.st");
    let model = fixture("tokens_reg4.onnx");
    // A partial begun by `--runtime openvino --precision bf16` with one row done.
    let job = StoreJob {
        model: "tokens_reg4.onnx".into(),
        model_sha256: reefscout::util::hash::file_sha256(&model).unwrap(),
        size: 28,
        patch_size: 14,
        images: vec![
            "img_00.png".into(),
            "img_01.png".into(),
            "img_02.png".into(),
        ],
        dtype: reefscout::store::file::StoreDtype::F32,
        inference: Inference::new(Runtime::OpenVino, Precision::Bf16),
    };
    let meta = StoreMeta {
        grid_side: 2,
        dim: 6,
        cls: true,
        registers: 4,
        job,
    };
    let mut partial = PartialStore::create(&out, meta).unwrap();
    partial.append(&[0.5f32; 4 * 6]).unwrap();
    drop(partial);
    let before = std::fs::read(partial_path(&out)).unwrap();

    let o = embed(&model, &imgs, &out, &["--size", "28"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("s.st.partial")
            && err.contains("--runtime openvino --precision bf16")
            && err.contains("ort f32"),
        "{err}"
    );
    assert_eq!(std::fs::read(partial_path(&out)).unwrap(), before);
    assert!(!out.exists());
}

#[test]
fn bf16_on_onnx_runtime_is_refused_before_any_work() {
    let dir = tempdir();
    let imgs = dir.path().join("imgs");
    write_images(&imgs, 44, 1, 28, 28);
    let out = dir.path().join("s.st");
    let o = embed(
        &fixture("tokens_p.onnx"),
        &imgs,
        &out,
        &["--size", "28", "--precision", "bf16"],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("--precision") && err.contains("--runtime openvino"),
        "{err}"
    );
    assert!(!out.exists() && !partial_path(&out).exists());
}

#[test]
fn a_missing_openvino_gives_the_one_line_install_hint() {
    let dir = tempdir();
    let imgs = dir.path().join("imgs");
    write_images(&imgs, 45, 1, 28, 28);
    let out = dir.path().join("s.st");
    let missing = dir.path().join("no/libopenvino_c.so");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
        .args(["embed", "--model", s(&fixture("tokens_p.onnx"))])
        .args(["--images", s(&imgs), "--out", s(&out), "--size", "28"])
        .args(BF16)
        .env("OPENVINO_DYLIB_PATH", &missing)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("OPENVINO_DYLIB_PATH") && err.contains(s(&missing)),
        "{err}"
    );
    assert!(err.contains(INSTALL_HINT), "{err}");
    assert!(!out.exists() && !partial_path(&out).exists());
}
