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

/// `Σ xᵢ²` in f64, summed in index order, as [`super::cosine_f64`] sums it.
pub fn sq_norm_f64(x: &[f32]) -> f64 {
    x.iter().fold(0.0f64, |acc, &a| acc + a as f64 * a as f64)
}

/// Rows per block of [`max_cosine_f64`]: independent sums, so the adds overlap.
const ROWS_AT_ONCE: usize = 8;

/// The largest f64 cosine of `x` (with `xx = sq_norm_f64(x)`) against the rows of `rows`
/// (`[m, dim]`, with `qq[j] = sq_norm_f64(row j)`), or `None` for no rows. Each dot is summed
/// in index order exactly as [`super::cosine_f64`] sums it, so every cosine, and the max, is
/// bit-identical to it; several rows are summed at once, which is what makes it faster.
pub fn max_cosine_f64(x: &[f32], xx: f64, rows: &[f32], qq: &[f64]) -> Option<f64> {
    let dim = x.len();
    let mut best: Option<f64> = None;
    let mut j = 0;
    while j < qq.len() {
        let n = ROWS_AT_ONCE.min(qq.len() - j);
        let mut acc = [0.0f64; ROWS_AT_ONCE];
        let block = &rows[j * dim..(j + n) * dim];
        for (i, &a) in x.iter().enumerate() {
            let a = a as f64;
            for (r, s) in acc.iter_mut().enumerate().take(n) {
                *s += a * block[r * dim + i] as f64;
            }
        }
        for (r, &xq) in acc.iter().enumerate().take(n) {
            let q = qq[j + r];
            let c = if xx == 0.0 || q == 0.0 {
                0.0
            } else {
                xq / (xx.sqrt() * q.sqrt())
            };
            best = Some(best.map_or(c, |m: f64| m.max(c)));
        }
        j += n;
    }
    best
}
