//! End to end on real reef photo-quadrats (`../shared/data/coral-photos`, 1024×1024 JPEGs,
//! CC BY-NC-SA, read in place and never copied into the repository): embed all of them with
//! `assets/descriptor.onnx`, click five patches on one colony of branching/tabular
//! *Acropora* in `quadrat_05.jpg`, and check that held-out patches of the same texture (the
//! rest of that colony and two other colonies) score higher by cosine-max than patches of
//! rock, rubble, other corals and the quadrat frame.
//!
//! The regions were read off the photo on the 37×37 patch grid of the 518-px crop (rows and
//! columns inclusive). Skipped with a notice where the folder is absent.

use super::have_onnxruntime;
use crate::common::{reefscout, tempdir};
use reefscout::embed::preprocess::{load_image, pixel_to_patch, PATCH_SIZE};
use reefscout::store::file::StoreFile;
use std::path::{Path, PathBuf};

const SIDE: usize = 37;

fn photos_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/coral-photos")
}

/// Patch indices of the inclusive grid rectangle rows r0..=r1, columns c0..=c1.
fn rect(r0: usize, r1: usize, c0: usize, c1: usize) -> Vec<usize> {
    (r0..=r1)
        .flat_map(|r| (c0..=c1).map(move |c| r * SIDE + c))
        .collect()
}

fn unit(v: &[f32]) -> Vec<f32> {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    v.iter().map(|x| x / n).collect()
}

#[test]
fn clicked_branching_coral_matches_its_own_texture_on_real_photos() {
    let dir = photos_dir();
    if !dir.join("quadrat_05.jpg").is_file() {
        eprintln!("skipping the real-photo check: {} is absent", dir.display());
        return;
    }
    if !have_onnxruntime("clicked_branching_coral_matches_its_own_texture_on_real_photos") {
        return;
    }
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/descriptor.onnx");
    let tmp = tempdir();
    let out = tmp.path().join("photos.safetensors");
    let o = reefscout(&[
        "embed",
        "--model",
        model.to_str().unwrap(),
        "--images",
        dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let store = StoreFile::open(&out).unwrap();
    assert!(store.meta().images() >= 7, "{:?}", store.meta().job.images);
    assert_eq!(store.meta().grid_side, SIDE);
    let image = store.image_index("quadrat_05.jpg").unwrap();
    let ps = store.patch_store(&[image]).unwrap();

    // Five clicks on the large colony, in original pixels, mapped like the preprocessing.
    let photo = load_image(&dir.join("quadrat_05.jpg")).unwrap();
    let (w, h) = (photo.width(), photo.height());
    let clicks: Vec<usize> = [
        (484.0, 263.0),
        (512.0, 291.0),
        (484.0, 318.0),
        (540.0, 263.0),
        (540.0, 346.0),
    ]
    .iter()
    .map(|&(x, y)| pixel_to_patch(w, h, 518, PATCH_SIZE, x, y).unwrap())
    .collect();
    assert_eq!(
        clicks,
        [
            9 * SIDE + 17,
            10 * SIDE + 18,
            11 * SIDE + 17,
            9 * SIDE + 19,
            12 * SIDE + 19
        ],
        "the clicks land on the patches they were read from"
    );
    let exemplars: Vec<Vec<f32>> = clicks.iter().map(|&p| unit(ps.patch(0, p))).collect();
    let score = |p: usize| {
        let x = unit(ps.patch(0, p));
        exemplars
            .iter()
            .map(|q| q.iter().zip(&x).map(|(a, b)| a * b).sum::<f32>())
            .fold(f32::MIN, f32::max)
    };

    // Same texture, held out: the rest of the clicked colony and two other colonies.
    let mut same: Vec<usize> = rect(8, 13, 16, 20)
        .into_iter()
        .filter(|p| !clicks.contains(p))
        .collect();
    same.extend(rect(19, 21, 18, 20));
    same.extend(rect(18, 20, 24, 28));
    // Other textures: pink encrusted rock, rubble, finger corals and a massive coral, and
    // the blue plastic and bar of the quadrat frame.
    let mut other = rect(12, 21, 7, 12);
    other.extend(rect(7, 13, 23, 31));
    other.extend(rect(24, 28, 8, 16));
    other.extend(rect(23, 28, 23, 28));
    other.extend(rect(2, 2, 6, 32));

    let s_same: Vec<f32> = same.iter().map(|&p| score(p)).collect();
    let s_other: Vec<f32> = other.iter().map(|&p| score(p)).collect();
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    // The probability that a same-texture patch outscores an other-texture one (AUC).
    let wins = s_same
        .iter()
        .map(|a| s_other.iter().filter(|&&b| *a > b).count())
        .sum::<usize>() as f64;
    let auc = wins / (s_same.len() * s_other.len()) as f64;
    eprintln!(
        "coral photos: same-texture mean cosine-max {:.3} ({} patches), other {:.3} ({}), AUC {auc:.3}",
        mean(&s_same),
        s_same.len(),
        mean(&s_other),
        s_other.len()
    );
    assert!(
        mean(&s_same) > mean(&s_other) + 0.15,
        "same {} vs other {}",
        mean(&s_same),
        mean(&s_other)
    );
    assert!(auc >= 0.85, "AUC {auc}");
}
