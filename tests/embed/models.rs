//! Token layouts with the fixture models (`tools/make_models.py`): each gives patch (r, c)
//! the token [m0, m1, m2, q0, q1, q2] (channel means and means of squares over the patch of
//! its input), after CLS = 1000s and register i = −1000 − i, so slicing is checked against
//! moments computed here from the preprocessed tensor. Plus the models the runner refuses.

use super::{fixture, have_onnxruntime, patch_moments, random_rgb8};
use crate::common::rng;
use reefscout::embed::onnx::{Model, TokenLayout};
use reefscout::embed::preprocess::preprocess_image;

const SIZE: usize = 42; // 3×3 patches

/// Three random images of different shapes, preprocessed, padded with one zero image.
fn batch() -> (Vec<f32>, usize) {
    let mut r = rng(11);
    let per = 3 * SIZE * SIZE;
    let mut pixels = vec![0f32; 4 * per];
    for (i, (w, h)) in [(42u32, 42u32), (90, 50), (44, 120)]
        .into_iter()
        .enumerate()
    {
        let img = random_rgb8(&mut r, w, h);
        preprocess_image(&img, SIZE as u32, &mut pixels[i * per..(i + 1) * per]).unwrap();
    }
    (pixels, 3)
}

#[test]
fn patch_tokens_are_sliced_for_every_layout() {
    if !have_onnxruntime("patch_tokens_are_sliced_for_every_layout") {
        return;
    }
    let (pixels, images) = batch();
    let per = 3 * SIZE * SIZE;
    for (name, cls, registers) in [
        ("tokens_p.onnx", false, 0),
        ("tokens_cls.onnx", true, 0),
        ("tokens_reg4.onnx", true, 4),
        ("single_output.onnx", true, 4),
    ] {
        let mut model = Model::open(&fixture(name), SIZE, 14).unwrap();
        let got = model.run(&pixels, images).unwrap();
        assert_eq!(
            got.layout,
            TokenLayout {
                cls,
                registers,
                patches: 9
            },
            "{name}"
        );
        assert_eq!(
            (got.dim, got.images, got.values.len()),
            (6, 3, 3 * 9 * 6),
            "{name}"
        );
        for i in 0..images {
            let want = patch_moments(&pixels[i * per..(i + 1) * per], SIZE);
            for (p, token) in want.iter().enumerate() {
                let start = (i * 9 + p) * 6;
                let row = &got.values[start..start + 6];
                for k in 0..6 {
                    assert!(
                        (row[k] - token[k]).abs() < 1e-5,
                        "{name} image {i} patch {p} dim {k}: {} vs {}",
                        row[k],
                        token[k]
                    );
                }
            }
        }
    }
}

#[test]
fn token_layouts_follow_the_token_count() {
    let l = |t| TokenLayout::from_tokens(t, 1369);
    assert_eq!(l(1369).map(|x| (x.cls, x.registers)), Some((false, 0)));
    assert_eq!(l(1370).map(|x| (x.cls, x.registers)), Some((true, 0)));
    assert_eq!(l(1374).map(|x| (x.cls, x.registers)), Some((true, 4)));
    assert_eq!(l(1368), None);
    assert_eq!(l(1374).unwrap().skip(), 5);
    assert_eq!(
        l(1374).unwrap().describe(),
        "CLS + 4 registers + 1369 patches"
    );
}

#[test]
fn models_with_a_wrong_interface_are_refused_in_one_line() {
    if !have_onnxruntime("models_with_a_wrong_interface_are_refused_in_one_line") {
        return;
    }
    for (name, must) in [
        ("bad_rank.onnx", ["rank 2", "last_hidden_state"]),
        ("two_inputs.onnx", ["pixel_values", "pixel_mask"]),
    ] {
        let err = Model::open(&fixture(name), SIZE, 14)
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
