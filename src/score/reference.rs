//! The naive f64 reference for Eq. 4–8: one cosine per (patch, exemplar) pair, no blocking,
//! no f32. Tests hold every engine to it; it is far too slow for real work.

use super::{
    block_of_patch, count_classes, decide_exact, exact_class_scores, validate_jobs, ImageScore,
    Job, ScoreParams,
};
use crate::store::PatchStore;
use crate::Result;

/// Per patch: the exact per-class cosine-max scores, `[patches][classes]`.
pub fn class_scores(store: &PatchStore, job: &Job<'_>) -> Vec<Vec<f64>> {
    (0..store.patches())
        .map(|p| exact_class_scores(store.patch(job.image, p), &job.classes))
        .collect()
}

/// Scores jobs exactly; the result has the same layout as any engine's.
pub fn score(
    store: &PatchStore,
    jobs: &[Job<'_>],
    params: &ScoreParams,
) -> Result<Vec<ImageScore>> {
    let side = validate_jobs(store, jobs, params)?;
    let block_of = block_of_patch(side, params.split);
    Ok(jobs
        .iter()
        .map(|job| {
            let (class, score): (Vec<u8>, Vec<f32>) = class_scores(store, job)
                .iter()
                .map(|s| decide_exact(s, &params.sigma))
                .unzip();
            let (counts, block_counts) =
                count_classes(&class, &block_of, job.classes.len(), params.split);
            ImageScore {
                class,
                score,
                counts,
                block_counts,
                redecided: 0,
            }
        })
        .collect())
}
