//! `embed`'s classes that need ONNX Runtime: non-finite and zero model output, resume
//! integrity (a changed image or changed partial rows are never continued), the store lock
//! against a second writer and after a killed one, and kills at random moments.

use super::{
    assert_ok, assert_refused, plant_stale_lock, race, run_argv, s, second_while_first_runs,
    snapshot,
};
use crate::common::{reefscout, rng, tempdir};
use crate::embed::{fixture, have_onnxruntime, write_images};
use rand::Rng;
use reefscout::embed::{integrity::fingerprint, list_images};
use reefscout::store::file::{
    partial_path, progress_path, PartialStore, StoreDtype, StoreFile, StoreJob, StoreMeta,
};
use reefscout::util::hash::file_sha256;
use reefscout::util::lock::{lock_path, OutputLock};
use std::path::Path;
use std::process::Output;

fn embed(model: &str, images: &Path, out: &Path, extra: &[&str]) -> Output {
    let model = fixture(model);
    let mut args = vec![
        "embed",
        "--model",
        s(&model),
        "--images",
        s(images),
        "--out",
        s(out),
    ];
    args.extend_from_slice(&["--size", "28"]);
    args.extend_from_slice(extra);
    reefscout(&args)
}

#[test]
fn nan_in_the_model_output_is_refused_naming_the_image_and_row() {
    if !have_onnxruntime("nan_in_the_model_output_is_refused_naming_the_image_and_row") {
        return;
    }
    let tmp = tempdir();
    let imgs = tmp.path().join("imgs");
    // tokens_log takes the log of each patch's channel means: NaN for a dark patch. Bright
    // images first, then one whose lower half is black.
    std::fs::create_dir_all(&imgs).unwrap();
    for i in 0..2 {
        image::RgbImage::from_pixel(28, 28, image::Rgb([250, 250, 250 - i]))
            .save(imgs.join(format!("a{i}.png")))
            .unwrap();
    }
    image::RgbImage::from_fn(28, 28, |_, y| {
        image::Rgb(if y < 14 { [250; 3] } else { [0; 3] })
    })
    .save(imgs.join("b_dark.png"))
    .unwrap();
    let out = tmp.path().join("s.safetensors");
    let before = snapshot(&imgs);
    assert_refused(
        &embed("tokens_log.onnx", &imgs, &out, &["--batch", "2"]),
        &["tokens_log.onnx", "image b_dark.png, patch row 2", "NaN"],
    );
    assert!(!out.exists() && !lock_path(&out).exists());
    assert_eq!(snapshot(&imgs), before);
}

#[test]
fn zero_vectors_in_the_model_output_get_a_warning() {
    if !have_onnxruntime("zero_vectors_in_the_model_output_get_a_warning") {
        return;
    }
    let tmp = tempdir();
    let imgs = tmp.path().join("imgs");
    write_images(&imgs, 41, 2, 28, 28);
    let out = tmp.path().join("s.safetensors");
    let notices = assert_ok(&embed("tokens_zero.onnx", &imgs, &out, &[]));
    assert!(
        notices.contains(
            "8 patch vectors of the output are all zero (first: image img_00.png, patch row 0)"
        ),
        "{notices}"
    );
    assert!(StoreFile::open(&out).is_ok());
}

/// A partial store for `imgs` as `embed --model tokens_p.onnx --size 28` would begin it,
/// holding `done` rows of made-up values (so a wrongly continued run shows in the bytes).
fn fake_partial(imgs: &Path, out: &Path, done: usize) {
    let model = fixture("tokens_p.onnx");
    let entries = list_images(imgs).unwrap();
    let job = StoreJob {
        model: "tokens_p.onnx".into(),
        model_sha256: file_sha256(&model).unwrap(),
        size: 28,
        patch_size: 14,
        images: entries.iter().map(|e| e.name.clone()).collect(),
        dtype: StoreDtype::F32,
        inference: Default::default(),
    };
    let meta = StoreMeta {
        job,
        grid_side: 2,
        dim: 6,
        cls: false,
        registers: 0,
    };
    let inputs = entries
        .iter()
        .map(|e| fingerprint(&e.path).unwrap())
        .collect();
    let mut p = PartialStore::create_with_inputs(out, meta, inputs).unwrap();
    p.append(&vec![7.0f32; done * 4 * 6]).unwrap();
}

#[test]
fn a_resume_never_continues_over_changed_images_or_changed_rows() {
    if !have_onnxruntime("a_resume_never_continues_over_changed_images_or_changed_rows") {
        return;
    }
    let tmp = tempdir();
    let imgs = tmp.path().join("imgs");
    write_images(&imgs, 42, 4, 28, 28);
    let full = tmp.path().join("full.safetensors");
    assert_ok(&embed("tokens_p.onnx", &imgs, &full, &[]));
    let full_bytes = std::fs::read(&full).unwrap();

    // The control: an intact partial is continued (its made-up rows stay).
    let out = tmp.path().join("resume.safetensors");
    fake_partial(&imgs, &out, 2);
    let notices = assert_ok(&embed("tokens_p.onnx", &imgs, &out, &[]));
    assert!(
        notices.contains("resuming") && notices.contains("2 of 4"),
        "{notices}"
    );
    assert_ne!(std::fs::read(&out).unwrap(), full_bytes);
    std::fs::remove_file(&out).unwrap();

    // An image rewritten since the partial began: start over, giving the full run's bytes.
    fake_partial(&imgs, &out, 2);
    write_images(&tmp.path().join("other"), 43, 1, 28, 28);
    let changed = imgs.join("img_01.png");
    let original = std::fs::read(&changed).unwrap();
    std::fs::copy(tmp.path().join("other/img_00.png"), &changed).unwrap();
    let new_full = tmp.path().join("new_full.safetensors");
    assert_ok(&embed("tokens_p.onnx", &imgs, &new_full, &[]));
    let notices = assert_ok(&embed("tokens_p.onnx", &imgs, &out, &[]));
    assert!(
        notices.contains("image img_01.png (row 1) changed since it was begun")
            && notices.contains("starting over"),
        "{notices}"
    );
    assert_eq!(
        std::fs::read(&out).unwrap(),
        std::fs::read(&new_full).unwrap()
    );
    std::fs::write(&changed, &original).unwrap();
    std::fs::remove_file(&out).unwrap();

    // Completed rows whose bytes changed on disk: start over.
    fake_partial(&imgs, &out, 2);
    let partial = partial_path(&out);
    let mut bytes = std::fs::read(&partial).unwrap();
    let last_done = bytes.len() - 2 * 4 * 6 * 4 - 1; // a byte of row 1
    bytes[last_done] ^= 0x40;
    std::fs::write(&partial, &bytes).unwrap();
    let notices = assert_ok(&embed("tokens_p.onnx", &imgs, &out, &[]));
    assert!(
        notices.contains("the bytes of row 1 (img_01.png) no longer match its progress file"),
        "{notices}"
    );
    assert_eq!(std::fs::read(&out).unwrap(), full_bytes);
    assert!(!partial.exists() && !progress_path(&out).exists());
    std::fs::remove_file(&out).unwrap();

    // A partial cut short on disk (a full disk, a copy that stopped): start over.
    fake_partial(&imgs, &out, 2);
    let bytes = std::fs::read(&partial).unwrap();
    std::fs::write(&partial, &bytes[..bytes.len() - 37]).unwrap();
    let notices = assert_ok(&embed("tokens_p.onnx", &imgs, &out, &[]));
    let said = format!(
        "{}: its header is not a valid store header; starting over",
        s(&partial)
    );
    assert!(notices.contains(&said), "{notices}");
    assert_eq!(std::fs::read(&out).unwrap(), full_bytes);
    assert!(!partial.exists() && !progress_path(&out).exists());
}

#[test]
fn a_second_writer_is_refused_naming_the_lock_and_a_stale_lock_is_replaced() {
    if !have_onnxruntime("a_second_writer_is_refused_naming_the_lock_and_a_stale_lock_is_replaced")
    {
        return;
    }
    let tmp = tempdir();
    let imgs = tmp.path().join("imgs");
    write_images(&imgs, 44, 3, 28, 28);
    let out = tmp.path().join("s.safetensors");
    assert_ok(&embed("tokens_p.onnx", &imgs, &out, &[]));
    let before = std::fs::read(&out).unwrap();
    let inputs = snapshot(&imgs);

    // This test process holds the lock, as a running embed would.
    let held = OutputLock::acquire(&out, &mut |n| panic!("{n}")).unwrap();
    let pid = std::process::id().to_string();
    assert_refused(
        &embed("tokens_p.onnx", &imgs, &out, &[]),
        &["s.safetensors.lock", &format!("locked by pid {pid}")],
    );
    assert_eq!(std::fs::read(&out).unwrap(), before);
    assert!(!partial_path(&out).exists());
    drop(held);

    // A lock file left by a process that is gone is replaced, with a notice.
    let dead_pid = plant_stale_lock(&out);
    let notices = assert_ok(&embed("tokens_p.onnx", &imgs, &out, &[]));
    assert!(
        notices.contains(&format!("replaced a stale lock left by pid {dead_pid}")),
        "{notices}"
    );
    assert!(!lock_path(&out).exists());
    assert_eq!(std::fs::read(&out).unwrap(), before);
    assert_eq!(snapshot(&imgs), inputs);

    // An output whose lock file would be an input (here the images folder) is refused.
    let imgs_lock = tmp.path().join("t.lock");
    write_images(&imgs_lock, 44, 3, 28, 28);
    let lock_inputs = snapshot(&imgs_lock);
    assert_refused(
        &embed("tokens_p.onnx", &imgs_lock, &tmp.path().join("t"), &[]),
        &["--out", "its lock file", "is the input"],
    );
    assert_eq!(snapshot(&imgs_lock), lock_inputs);
    assert!(!tmp.path().join("t").exists());
}

/// `embed` of `imgs` into `out` with a model that keeps register tokens, one image a batch
/// at 112 px: writing the rows takes most of a run.
fn embed_rows_argv(imgs: &Path, out: &Path) -> Vec<String> {
    let model = fixture("tokens_reg4.onnx");
    [
        "embed",
        "--model",
        s(&model),
        "--images",
        s(imgs),
        "--out",
        s(out),
    ]
    .into_iter()
    .chain(["--size", "112", "--batch", "1"])
    .map(String::from)
    .collect()
}

#[test]
fn embed_killed_at_random_moments_leaves_the_store_complete_old_or_absent() {
    if !have_onnxruntime("embed_killed_at_random_moments_leaves_the_store_complete_old_or_absent") {
        return;
    }
    let tmp = tempdir();
    let imgs = tmp.path().join("imgs");
    // Large images and --batch 1, so that writing the rows takes most of a run.
    write_images(&imgs, 45, 16, 1400, 1100);
    let inputs = snapshot(&imgs);
    let args = |out: &Path| embed_rows_argv(&imgs, out);
    let full = tmp.path().join("full.safetensors");
    let t0 = std::time::Instant::now();
    assert_ok(&run_argv(&args(&full)));
    let full_ms = t0.elapsed().as_millis().max(50) as u64;
    let want = std::fs::read(&full).unwrap();

    // An old, different store sits at the output first: after each kill it must be that
    // old store or the new complete one, never anything else.
    let out = tmp.path().join("s.safetensors");
    let old = b"an old complete store".to_vec();
    std::fs::write(&out, &old).unwrap();
    let mut r = rng(46);
    // Kills that caught a run with some rows written: the case that matters most.
    let mut mid_rows = 0;
    for _ in 0..10 {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_reefscout"))
            .args(args(&out))
            .env("XDG_RUNTIME_DIR", std::env::temp_dir())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(r.random_range(0..full_ms)));
        let _ = child.kill(); // SIGKILL, or nothing if it already finished
        let status = child.wait().unwrap();
        let now = std::fs::read(&out).unwrap();
        assert!(
            now == old || now == want,
            "after a kill the store is neither old nor new"
        );
        if !status.success() && progress_path(&out).exists() {
            mid_rows += 1;
        }
        if status.success() {
            assert!(!lock_path(&out).exists() && !partial_path(&out).exists());
        }
    }
    assert!(
        mid_rows >= 1,
        "no kill landed while rows were being written"
    );
    assert_ok(&run_argv(&args(&out)));
    assert_eq!(std::fs::read(&out).unwrap(), want);
    assert!(!partial_path(&out).exists() && !progress_path(&out).exists());
    assert!(!lock_path(&out).exists());
    assert_eq!(snapshot(&imgs), inputs);
}

#[test]
fn two_real_embeds_of_one_store_leave_one_whole_store_and_the_second_is_told_the_lock() {
    if !have_onnxruntime(
        "two_real_embeds_of_one_store_leave_one_whole_store_and_the_second_is_told_the_lock",
    ) {
        return;
    }
    let tmp = tempdir();
    let imgs = tmp.path().join("imgs");
    write_images(&imgs, 47, 40, 1400, 1100);
    let inputs = snapshot(&imgs);
    let out = tmp.path().join("s.safetensors");
    let args = embed_rows_argv(&imgs, &out);
    let lone = tmp.path().join("lone.safetensors");
    assert_ok(&run_argv(&embed_rows_argv(&imgs, &lone)));
    let whole = std::fs::read(&lone).unwrap();
    let check = || {
        assert_eq!(
            std::fs::read(&out).unwrap(),
            whole,
            "never a mix of two runs"
        );
        assert!(!partial_path(&out).exists() && !progress_path(&out).exists());
        assert!(!lock_path(&out).exists());
    };
    second_while_first_runs(&args, &lock_path(&out), "s.safetensors.lock", 5, || {
        check();
        std::fs::remove_file(&out).unwrap();
    });
    race(&args, "s.safetensors.lock", 2, check);
    assert_eq!(snapshot(&imgs), inputs);
}
