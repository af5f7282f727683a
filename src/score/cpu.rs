//! The CPU scoring engine: a blocked, multi-threaded f32 GEMM (patches × exemplarsᵀ) fused
//! with the per-class max, threshold, argmax and counts.
//!
//! Work is split into (image, row chunk) tasks over rayon's pool; each task runs one
//! single-threaded SIMD GEMM ([`super::gemm`]) into a thread-local scratch tile and
//! reduces it at once, so the full score matrix never exists. The max of raw dots is scaled
//! by the patch's inverse norm afterwards (`max(a·s) = a·max(s)` for `a ≥ 0`), which
//! normalises once per patch.

use super::decide::{image_score, redecide_patches};
use super::gemm::{gemm_nt, GemmKernel};
use super::{
    decide, validate_job_dims, BackendKind, ExemplarSet, ImageScore, Job, ScoreEngine, ScoreParams,
};
use crate::store::PatchStore;
use crate::Result;
use rayon::prelude::*;
use std::cell::RefCell;

/// Rows of one task: enough work per task to amortise its set-up and the scratch tile.
pub const DEFAULT_CHUNK_ROWS: usize = 512;

/// The CPU backend. Uses rayon's global pool.
#[derive(Debug, Clone)]
pub struct CpuEngine {
    /// Patch rows per task (default [`DEFAULT_CHUNK_ROWS`]).
    pub chunk_rows: usize,
}

impl Default for CpuEngine {
    fn default() -> Self {
        Self {
            chunk_rows: DEFAULT_CHUNK_ROWS,
        }
    }
}

/// A job's classes packed into one `[m_total, dim]` unit matrix with column ranges.
struct Packed {
    unit: Vec<f32>,
    ranges: Vec<(usize, usize)>,
}

fn pack(classes: &[&ExemplarSet], dim: usize) -> Packed {
    let total: usize = classes.iter().map(|s| s.len()).sum();
    let mut unit = Vec::with_capacity(total * dim);
    let mut ranges = Vec::with_capacity(classes.len());
    for set in classes {
        let start = unit.len() / dim;
        unit.extend_from_slice(set.unit());
        ranges.push((start, start + set.len()));
    }
    Packed { unit, ranges }
}

thread_local! {
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

impl CpuEngine {
    /// Runs the GEMM for rows `first..first+rows` of one image and calls `visit(r, maxima)`
    /// with each row's per-class cosine-max (0 for an empty class).
    fn row_maxima(
        &self,
        store: &PatchStore,
        image: usize,
        packed: &Packed,
        first: usize,
        rows: usize,
        mut visit: impl FnMut(usize, &[f32]),
    ) {
        let dim = store.dim();
        let n = packed.unit.len() / dim;
        let a = &store.image(image)[first * dim..(first + rows) * dim];
        let inv = &store.inv_norms(image)[first..first + rows];
        SCRATCH.with(|cell| {
            let mut tile = cell.borrow_mut();
            tile.clear();
            tile.resize(rows * n, 0.0);
            gemm_nt(a, &packed.unit, rows, n, dim, &mut tile);
            let mut per_class = vec![0.0f32; packed.ranges.len()];
            for r in 0..rows {
                let dots = &tile[r * n..(r + 1) * n];
                for (c, &(lo, hi)) in packed.ranges.iter().enumerate() {
                    per_class[c] = if lo == hi {
                        0.0
                    } else {
                        dots[lo..hi].iter().copied().fold(f32::MIN, f32::max) * inv[r]
                    };
                }
                visit(r, &per_class);
            }
        })
    }

    /// Scores rows `first..first+class.len()` of one image into `class`/`score` from the
    /// f32 scores; returns the rows within epsilon of a threshold or a tie, for the f64
    /// re-decision.
    #[allow(clippy::too_many_arguments)]
    fn score_rows(
        &self,
        store: &PatchStore,
        job: &Job<'_>,
        packed: &Packed,
        params: &ScoreParams,
        first: usize,
        class: &mut [u8],
        score: &mut [f32],
    ) -> Vec<usize> {
        let mut near = Vec::new();
        self.row_maxima(
            store,
            job.image,
            packed,
            first,
            class.len(),
            |r, per_class| {
                let d = decide(per_class, &params.sigma, params.epsilon);
                class[r] = d.class;
                score[r] = d.score;
                if d.near {
                    near.push(first + r);
                }
            },
        );
        near
    }
}

impl ScoreEngine for CpuEngine {
    fn kind(&self) -> BackendKind {
        BackendKind::Cpu
    }

    fn describe(&self) -> String {
        format!(
            "cpu ({} threads, {})",
            rayon::current_num_threads(),
            GemmKernel::best().as_str()
        )
    }

    fn score_checked(
        &self,
        store: &PatchStore,
        jobs: &[Job<'_>],
        params: &ScoreParams,
        block_of: &[u32],
    ) -> Result<Vec<ImageScore>> {
        let p = store.patches();
        let chunk = self.chunk_rows.max(1);
        let dim = store.dim();
        Ok(jobs
            .par_iter()
            .map(|job| {
                let packed = pack(&job.classes, dim);
                let mut class = vec![0u8; p];
                let mut score = vec![0.0f32; p];
                let near: Vec<Vec<usize>> = class
                    .par_chunks_mut(chunk)
                    .zip(score.par_chunks_mut(chunk))
                    .enumerate()
                    .map(|(i, (cls, sc))| {
                        self.score_rows(store, job, &packed, params, i * chunk, cls, sc)
                    })
                    .collect();
                let mut out = image_score(class, score, block_of, job.classes.len(), params.split);
                redecide_patches(
                    store,
                    job,
                    &params.sigma,
                    block_of,
                    &near.concat(),
                    &mut out,
                );
                out
            })
            .collect())
    }

    fn class_maxima(&self, store: &PatchStore, jobs: &[Job<'_>]) -> Result<Vec<Vec<f32>>> {
        if jobs.is_empty() {
            return Ok(Vec::new());
        }
        validate_job_dims(store, jobs)?;
        let p = store.patches();
        let chunk = self.chunk_rows.max(1);
        let dim = store.dim();
        Ok(jobs
            .par_iter()
            .map(|job| {
                let classes = job.classes.len();
                let packed = pack(&job.classes, dim);
                let mut by_patch = vec![0.0f32; p * classes];
                by_patch
                    .par_chunks_mut(chunk * classes.max(1))
                    .enumerate()
                    .for_each(|(i, out)| {
                        let rows = out.len() / classes.max(1);
                        self.row_maxima(store, job.image, &packed, i * chunk, rows, |r, m| {
                            for (o, v) in out[r * classes..(r + 1) * classes].iter_mut().zip(m) {
                                *o = v.max(0.0);
                            }
                        });
                    });
                let mut by_class = vec![0.0f32; p * classes];
                for q in 0..p {
                    for c in 0..classes {
                        by_class[c * p + q] = by_patch[q * classes + c];
                    }
                }
                by_class
            })
            .collect())
    }
}
