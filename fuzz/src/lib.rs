//! The fuzz targets' bodies: each feeds arbitrary bytes to one of reefscout's pure parse
//! functions. A target may return any error; it must never panic, abort, hang or allocate
//! without bound. The binaries in `src/bin/` wrap these for AFL++ (`--features afl`) or
//! replay files once without it.

use reefscout::site::Grid;
use std::path::Path;

/// The targets, by name (the name of their corpus folder and binary).
pub const TARGETS: [(&str, fn(&[u8])); 8] = [
    ("site_toml", site_toml),
    ("cameras_csv", cameras_csv),
    ("labels", labels),
    ("store", store),
    ("onnx_slice", onnx_slice),
    ("image", image),
    ("clicks_json", clicks_json),
    ("experiment_toml", experiment_toml),
];

fn grid() -> Grid {
    Grid {
        rows: 4,
        cols: 4,
        cell_m: 1.0,
    }
}

/// `site.toml` text.
pub fn site_toml(data: &[u8]) {
    let _ = reefscout::site::manifest::parse_manifest(
        Path::new("site.toml"),
        &String::from_utf8_lossy(data),
    );
}

/// `cameras.csv` text against a 4×4 grid of 1 m cells.
pub fn cameras_csv(data: &[u8]) {
    let _ = reefscout::site::manifest::parse_cameras(
        Path::new("cameras.csv"),
        &String::from_utf8_lossy(data),
        &grid(),
        (0.0, 0.0),
    );
}

/// A label raster's bytes (any format the decoders know).
pub fn labels(data: &[u8]) {
    let _ = reefscout::site::manifest::decode_labels(Path::new("labels.png"), data, &grid());
}

/// A store file's bytes: header, metadata and the data's extent.
pub fn store(data: &[u8]) {
    let _ = reefscout::store::file::parse_store_header(Path::new("s.safetensors"), data);
}

/// A model output: the first byte gives the rank (0–4), then 2 bytes per axis (i16, so
/// negative sizes occur), then the batch, images and patches asked for, then f32 values.
pub fn onnx_slice(data: &[u8]) {
    let mut it = data.iter().copied();
    let rank = it.next().unwrap_or(0) % 5;
    let shape: Vec<i64> = (0..rank)
        .map(|_| i16::from_le_bytes([it.next().unwrap_or(0), it.next().unwrap_or(0)]) as i64)
        .collect();
    let (batch, images, patches) = (
        it.next().unwrap_or(1) as usize % 8,
        it.next().unwrap_or(1) as usize % 8,
        it.next().unwrap_or(4) as usize,
    );
    let rest: Vec<u8> = it.collect();
    let values: Vec<f32> = rest
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    if let Ok(t) =
        reefscout::embed::onnx::slice_patch_tokens(&shape, &values, batch, images, patches, 28, 14)
    {
        assert_eq!(t.values.len(), images * patches * t.dim);
    }
}

/// An image file's bytes through the embed decoder, with its limits.
pub fn image(data: &[u8]) {
    let _ = reefscout::embed::preprocess::decode_bytes(Path::new("image"), data);
}

/// A clicks file against a site of three cameras whose images are 100×80 pixels, stored at
/// 56 px in 14-px patches (16 patches an image).
pub fn clicks_json(data: &[u8]) {
    let images = ["a.jpg", "b.jpg", "c.png"];
    if let Ok(c) = reefscout::experiment::clicks::parse_clicks(
        Path::new("clicks.json"),
        &String::from_utf8_lossy(data),
        &images,
        Path::new("cameras.csv"),
        56,
        14,
        |_| Ok((100, 80)),
    ) {
        assert!(c.image < images.len() && !c.patches.is_empty());
        assert!(c.patches.iter().all(|&q| q < 16));
    }
}

/// An experiment file (`evaluate EXP.toml`), its relative paths resolved against `/exp`.
pub fn experiment_toml(data: &[u8]) {
    let _ = reefscout::experiment::spec::ExperimentSpec::parse(
        &String::from_utf8_lossy(data),
        Path::new("/exp/experiment.toml"),
    );
}

/// Runs `target` once on each file named on the command line (a crash reproduces this way).
pub fn replay_args(target: fn(&[u8])) {
    // A panic aborts, so that a fuzzer running this binary without instrumentation
    // (`afl-fuzz -n`) sees it as a crash.
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        default(info);
        std::process::abort();
    }));
    for path in std::env::args_os().skip(1) {
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
        target(&bytes);
    }
}
