//! The exact fix-up every engine shares: patches whose fast scores lie too near a threshold
//! or a class tie are re-decided in f64 here, and the image's counts are kept in step, so
//! the decisions equal the f64 reference whatever precision produced the first pass.

use super::{count_classes, redecide, ImageScore, Job};
use crate::store::PatchStore;

/// Builds an image's result from first-pass classes and scores, counting them.
pub fn image_score(
    class: Vec<u8>,
    score: Vec<f32>,
    block_of: &[u32],
    classes: usize,
    split: usize,
) -> ImageScore {
    let (counts, block_counts) = count_classes(&class, block_of, classes, split);
    ImageScore {
        class,
        score,
        counts,
        block_counts,
        redecided: 0,
    }
}

/// Sets patch `i`'s decision, moving it between the counts of its old and new class.
pub fn set_decision(out: &mut ImageScore, block_of: &[u32], i: usize, class: u8, score: f32) {
    let classes = out.counts.len();
    let old = out.class[i];
    if class != old {
        let blk = block_of[i] as usize * classes;
        if old > 0 {
            out.counts[old as usize - 1] -= 1;
            out.block_counts[blk + old as usize - 1] -= 1;
        }
        if class > 0 {
            out.counts[class as usize - 1] += 1;
            out.block_counts[blk + class as usize - 1] += 1;
        }
    }
    out.class[i] = class;
    out.score[i] = score;
}

/// Re-decides patches `near` of `job`'s image in f64 ([`redecide`]), fixing the counts,
/// and adds them to `out.redecided`.
pub fn redecide_patches(
    store: &PatchStore,
    job: &Job<'_>,
    sigma: &[f32],
    block_of: &[u32],
    near: &[usize],
    out: &mut ImageScore,
) {
    for &i in near {
        let (c, s) = redecide(store.patch(job.image, i), &job.classes, sigma);
        set_decision(out, block_of, i, c, s);
    }
    out.redecided += near.len() as u32;
}
