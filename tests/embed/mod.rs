//! The embedding stage: preprocessing against independent computations, token-layout
//! slicing with the tiny fixture models, the store file and its resumable writer, the
//! `embed` and `store info` commands with their errors, an end-to-end check on real reef
//! photographs, and the OpenVINO runtime in f32 and bf16 against ONNX Runtime.
//!
//! Tests that need ONNX Runtime or OpenVINO find it the way the binary does; where it is
//! missing they print a notice and pass, except under CI (`CI` set), where they fail.

mod cli;
mod models;
#[cfg(feature = "openvino")]
mod openvino;
mod photos;
mod preprocess;
mod store;

use image::{DynamicImage, ImageBuffer, Rgb};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use reefscout::embed::preprocess::{preprocess_file, IMAGENET_MEAN, IMAGENET_STD};
use std::path::{Path, PathBuf};

/// `(v − mean_c) / std_c`, written out independently of the crate.
pub fn normalise(v: f32, c: usize) -> f32 {
    (v - IMAGENET_MEAN[c]) / IMAGENET_STD[c]
}

pub fn random_rgb8(r: &mut ChaCha8Rng, w: u32, h: u32) -> DynamicImage {
    DynamicImage::ImageRgb8(ImageBuffer::from_fn(w, h, |_, _| {
        Rgb([r.random::<u8>(), r.random::<u8>(), r.random::<u8>()])
    }))
}

/// An image as interleaved RGB f32 in [0, 1] (8-bit / 255, 16-bit / 65535).
pub fn image_to_rgb_f32(img: &DynamicImage) -> Vec<f32> {
    match img {
        DynamicImage::ImageRgb8(b) => b.as_raw().iter().map(|&v| v as f32 / 255.0).collect(),
        DynamicImage::ImageRgb16(b) => b.as_raw().iter().map(|&v| v as f32 / 65535.0).collect(),
        DynamicImage::ImageRgb32F(b) => b.as_raw().clone(),
        other => panic!(
            "test helper handles RGB images only, not {:?}",
            other.color()
        ),
    }
}

pub fn save(img: &DynamicImage, path: &Path) {
    img.save(path)
        .unwrap_or_else(|e| panic!("save {}: {e}", path.display()));
}

/// The preprocessed `[3, size, size]` tensor of an image file.
pub fn preprocess_path(path: &Path, size: u32) -> Vec<f32> {
    let mut out = vec![0f32; 3 * (size * size) as usize];
    preprocess_file(path, size, &mut out).unwrap();
    out
}

/// Whether ONNX Runtime can be found; prints a notice when it cannot (and fails under CI).
pub fn have_onnxruntime(test: &str) -> bool {
    match reefscout::embed::onnx::find_onnxruntime() {
        Ok(_) => true,
        Err(e) if std::env::var_os("CI").is_some() => panic!("{test}: {e}"),
        Err(e) => {
            eprintln!("skipping {test}: {e}");
            false
        }
    }
}

/// A tiny test model in `tests/fixtures/models/`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/models")
        .join(name)
}

/// Writes `n` random RGB8 PNGs of `w`×`h` named `img_00.png`… into `dir`.
pub fn write_images(dir: &Path, seed: u64, n: usize, w: u32, h: u32) -> Vec<PathBuf> {
    std::fs::create_dir_all(dir).unwrap();
    let mut r = crate::common::rng(seed);
    (0..n)
        .map(|i| {
            let path = dir.join(format!("img_{i:02}.png"));
            save(&random_rgb8(&mut r, w, h), &path);
            path
        })
        .collect()
}

/// The fixture models' patch token for every patch of a preprocessed image: per channel
/// the mean over the 14×14 patch, then the mean of the squares. Row-major patches.
pub fn patch_moments(pixels: &[f32], size: usize) -> Vec<[f32; 6]> {
    let side = size / 14;
    let plane = size * size;
    let mut out = Vec::with_capacity(side * side);
    for pr in 0..side {
        for pc in 0..side {
            let mut t = [0f64; 6];
            for y in pr * 14..pr * 14 + 14 {
                for x in pc * 14..pc * 14 + 14 {
                    for c in 0..3 {
                        let v = pixels[c * plane + y * size + x] as f64;
                        t[c] += v;
                        t[3 + c] += v * v;
                    }
                }
            }
            out.push(t.map(|v| (v / 196.0) as f32));
        }
    }
    out
}
