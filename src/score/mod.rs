//! Scoring (Eq. 4–8): per patch, the cosine-max against each class's exemplars, the
//! thresholds, the argmax class with its tie rule, and class counts per image and per
//! sub-block.
//!
//! One trait, [`ScoreEngine`], has a CPU backend ([`cpu`]) and a wgpu backend (`gpu`, in
//! builds with the `gpu` feature). Both return identical class decisions: any patch whose
//! f32 score lies within `epsilon` of a threshold or of a class tie is re-decided here in
//! f64 ([`decide_exact`]), so float summation order never changes a decision. Engines share
//! that fix-up ([`decide`](mod@decide)); an engine whose first pass is coarser (the AMX bf16 engine,
//! [`amx`]) widens the band to its proven error bound ([`ScoreEngine::epsilon`]).

pub mod amx;
pub mod backend;
pub mod bench;
pub mod cpu;
pub mod decide;
pub mod gemm;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod interop;
pub mod reference;
#[cfg(feature = "gpu")]
pub mod shaders;
pub mod tensors;

use crate::store::{grid_side, PatchStore};
use crate::{Error, Result};

/// One class's exemplar embeddings `[m, dim]`, kept raw (for the f64 re-decision) and
/// unit-normalised (for the f32 engines). A zero exemplar stays zero: cosine 0.
#[derive(Debug, Clone)]
pub struct ExemplarSet {
    dim: usize,
    raw: Vec<f32>,
    unit: Vec<f32>,
    /// The unit rows in bf16, made on first use by the AMX engine (once per set).
    bf16: std::sync::OnceLock<amx::bf16::Bf16Rows>,
}

impl ExemplarSet {
    /// Refuses NaN or Inf and a length that is not a multiple of `dim`; `what` names the
    /// source in errors. An empty set is allowed and scores 0 everywhere.
    pub fn new(what: &str, raw: Vec<f32>, dim: usize) -> Result<Self> {
        if dim == 0 || !raw.len().is_multiple_of(dim) {
            return Err(Error::input(
                what,
                format!("{} values do not form rows of dim {dim}", raw.len()),
            ));
        }
        crate::store::check_finite(what, &raw, dim, "exemplar", None)?;
        let unit = unit_rows(&raw, dim);
        Ok(Self {
            dim,
            raw,
            unit,
            bf16: std::sync::OnceLock::new(),
        })
    }

    /// Builds a set from whole rows, such as patches taken from a store.
    pub fn from_rows<'a>(
        what: &str,
        rows: impl IntoIterator<Item = &'a [f32]>,
        dim: usize,
    ) -> Result<Self> {
        let mut raw = Vec::new();
        for row in rows {
            raw.extend_from_slice(row);
        }
        Self::new(what, raw, dim)
    }

    pub fn dim(&self) -> usize {
        self.dim
    }
    pub fn len(&self) -> usize {
        self.raw.len() / self.dim
    }
    pub fn is_empty(&self) -> bool {
        self.raw.is_empty()
    }
    /// The raw rows, `[m, dim]`.
    pub fn raw(&self) -> &[f32] {
        &self.raw
    }
    /// The unit-normalised rows, `[m, dim]` (zero rows stay zero).
    pub fn unit(&self) -> &[f32] {
        &self.unit
    }
    pub fn row(&self, j: usize) -> &[f32] {
        &self.raw[j * self.dim..(j + 1) * self.dim]
    }
    /// The unit rows rounded to bf16 with their residual norms, converted once.
    pub fn bf16(&self) -> &amx::bf16::Bf16Rows {
        self.bf16
            .get_or_init(|| amx::bf16::Bf16Rows::from_unit(&self.unit, self.dim))
    }
}

/// Normalises each row to unit length in f64 and rounds to f32; zero rows stay zero.
pub fn unit_rows(raw: &[f32], dim: usize) -> Vec<f32> {
    let mut unit = Vec::with_capacity(raw.len());
    for row in raw.chunks_exact(dim) {
        let inv = crate::store::inverse_norm(row) as f64;
        unit.extend(row.iter().map(|&v| (v as f64 * inv) as f32));
    }
    unit
}

/// The parameters of Eq. 6–8 and of the counting.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreParams {
    /// Threshold σ_c per class, in class order (default [`ScoreParams::PAPER_SIGMA`]).
    pub sigma: Vec<f32>,
    /// Sub-blocks per side of the patch grid (default [`ScoreParams::DEFAULT_SPLIT`]).
    pub split: usize,
    /// Half-width of the band around a threshold or a class tie inside which a decision is
    /// re-made in f64. Default [`ScoreParams::epsilon_for_dim`], a bound on f32 dot error.
    pub epsilon: f32,
}

impl ScoreParams {
    /// The paper's thresholds for DINOv2, σ_target then σ_context: the one spelling of
    /// these numbers (the survey's `Thresholds::PAPER` is built from it).
    pub const PAPER_SIGMA: [f32; 2] = [0.3, 0.1];
    /// Sub-blocks per side: the 3×3 neighbourhood of an image's cell.
    pub const DEFAULT_SPLIT: usize = 3;

    /// Target and context thresholds from the paper, split 3, and epsilon for `dim`.
    pub fn paper(dim: usize) -> Self {
        Self {
            sigma: Self::PAPER_SIGMA.to_vec(),
            split: Self::DEFAULT_SPLIT,
            epsilon: Self::epsilon_for_dim(dim),
        }
    }

    /// A bound on the error of an f32 cosine of length `dim` between unit vectors
    /// (about `2·dim·2⁻²⁴`, plus the rounding of the normalisation).
    pub fn epsilon_for_dim(dim: usize) -> f32 {
        1e-6 + 2.0 * dim as f32 * f32::EPSILON / 2.0
    }

    /// Checks the parameters against a patch count and a class count.
    pub fn validate(&self, patches: usize, classes: usize) -> Result<usize> {
        self.validate_named(patches, classes, ["classes", "sigma", "split"])
    }

    /// [`ScoreParams::validate`], naming the class list, the thresholds and the split as
    /// `names` (the flags a command takes them from).
    pub fn validate_named(
        &self,
        patches: usize,
        classes: usize,
        names: [&str; 3],
    ) -> Result<usize> {
        let [classes_name, sigma_name, split_name] = names;
        let side = grid_side("patches", patches)?;
        if classes == 0 || classes > 255 {
            return Err(Error::config(
                classes_name,
                classes,
                "need 1 to 255 classes",
            ));
        }
        if self.sigma.len() != classes {
            return Err(Error::config(
                sigma_name,
                crate::error::typed_list(&self.sigma),
                format!("need one threshold per class ({classes})"),
            ));
        }
        if let Some(s) = self
            .sigma
            .iter()
            .find(|s| !(s.is_finite() && (0.0..=1.0).contains(*s)))
        {
            return Err(Error::config(sigma_name, s, "thresholds lie in [0, 1]"));
        }
        if self.split == 0 || self.split > side {
            return Err(Error::config(
                split_name,
                self.split,
                format!("must lie in 1..={side} for a {side}×{side} patch grid"),
            ));
        }
        if !(self.epsilon.is_finite() && self.epsilon >= 0.0) {
            return Err(Error::config("epsilon", self.epsilon, "must be ≥ 0"));
        }
        Ok(side)
    }
}

/// One image to score against one list of class exemplar sets (class k is index k-1 of the
/// 1-based class ids).
#[derive(Debug, Clone)]
pub struct Job<'a> {
    pub image: usize,
    pub classes: Vec<&'a ExemplarSet>,
}

/// The decisions for one image.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageScore {
    /// Per patch: 0 for none, k for the k-th class (1-based).
    pub class: Vec<u8>,
    /// Per patch: the thresholded score of the chosen class, or 0.
    pub score: Vec<f32>,
    /// Patches per class, `[classes]` (Eq. 8).
    pub counts: Vec<u32>,
    /// Patches per sub-block and class, `[split, split, classes]`, row-major.
    pub block_counts: Vec<u32>,
    /// How many patches were re-decided in f64 because they lay within epsilon of a
    /// threshold or a tie.
    pub redecided: u32,
}

/// Which implementation an engine is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackendKind {
    Cpu,
    Gpu,
}

impl BackendKind {
    pub fn as_str(self) -> &'static str {
        match self {
            BackendKind::Cpu => "cpu",
            BackendKind::Gpu => "gpu",
        }
    }
}

/// A scoring backend. Every backend gives the same `class` and counts for the same input.
pub trait ScoreEngine: Send + Sync {
    fn kind(&self) -> BackendKind;
    /// The device in words, for notices and bench records.
    fn describe(&self) -> String;
    /// The half-width around a threshold or a class tie inside which a value from
    /// [`ScoreEngine::class_maxima`] may decide differently from the exact cosine, for
    /// dimension `dim`: callers that decide from those values must re-decide in f64
    /// within it. Every engine here reports f32-accurate maxima (the AMX engine re-scores
    /// its candidates for the max in f32), so the default is [`ScoreParams::epsilon_for_dim`];
    /// an engine with coarser maxima must widen it.
    fn epsilon(&self, dim: usize) -> f32 {
        ScoreParams::epsilon_for_dim(dim)
    }
    /// Scores every patch of each job's image against the job's classes. The checks and
    /// the patch-to-sub-block map are shared; each engine does the rest in
    /// [`ScoreEngine::score_checked`].
    fn score(
        &self,
        store: &PatchStore,
        jobs: &[Job<'_>],
        params: &ScoreParams,
    ) -> Result<Vec<ImageScore>> {
        if jobs.is_empty() {
            return Ok(Vec::new());
        }
        let side = validate_jobs(store, jobs, params)?;
        self.score_checked(store, jobs, params, &block_of_patch(side, params.split))
    }

    /// [`ScoreEngine::score`] of jobs already checked against the store and `params`, and
    /// not empty; `block_of` gives each patch's sub-block.
    fn score_checked(
        &self,
        store: &PatchStore,
        jobs: &[Job<'_>],
        params: &ScoreParams,
        block_of: &[u32],
    ) -> Result<Vec<ImageScore>>;

    /// Per job, each class's cosine-max (Eq. 5) of every patch, clipped at 0, class-major
    /// `[classes, patches]`: the raw scores for callers that combine classes themselves.
    /// Values are f32 and may differ between backends by rounding; decide near a boundary
    /// in f64. The default scores each (job, class) as a one-class job with threshold 0, in
    /// one call.
    fn class_maxima(&self, store: &PatchStore, jobs: &[Job<'_>]) -> Result<Vec<Vec<f32>>> {
        validate_job_dims(store, jobs)?;
        let single: Vec<Job> = jobs
            .iter()
            .flat_map(|job| {
                job.classes.iter().map(|&c| Job {
                    image: job.image,
                    classes: vec![c],
                })
            })
            .collect();
        let params = ScoreParams {
            sigma: vec![0.0],
            split: 1,
            epsilon: self.epsilon(store.dim()),
        };
        let mut scored = self.score(store, &single, &params)?.into_iter();
        Ok(jobs
            .iter()
            .map(|job| {
                (0..job.classes.len())
                    .flat_map(|_| scored.next().map(|s| s.score).unwrap_or_default())
                    .collect()
            })
            .collect())
    }
}

/// Checks job images and exemplar dims against the store (no thresholds involved).
pub fn validate_job_dims(store: &PatchStore, jobs: &[Job<'_>]) -> Result<()> {
    for (j, job) in jobs.iter().enumerate() {
        if job.image >= store.images() {
            return Err(Error::input(
                format!("job {j}"),
                format!("image {} but the store has {}", job.image, store.images()),
            ));
        }
        for (c, set) in job.classes.iter().enumerate() {
            if set.dim() != store.dim() {
                return Err(Error::input(
                    format!("job {j} class {}", c + 1),
                    format!(
                        "exemplars have dim {} but patches have dim {}",
                        set.dim(),
                        store.dim()
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Checks jobs against the store and the parameters; returns the patch grid side.
pub fn validate_jobs(store: &PatchStore, jobs: &[Job<'_>], params: &ScoreParams) -> Result<usize> {
    let mut side = grid_side("store", store.patches())?;
    validate_job_dims(store, jobs)?;
    let mut class_counts: Vec<usize> = jobs.iter().map(|job| job.classes.len()).collect();
    class_counts.sort_unstable();
    class_counts.dedup();
    for classes in class_counts {
        side = params.validate(store.patches(), classes)?;
    }
    Ok(side)
}

/// Sub-block boundaries along one side: `round(k·side/split)` for k = 0..=split
/// (0, 12, 25, 37 for side 37, split 3), rounding halves up.
pub fn block_bounds(side: usize, split: usize) -> Vec<usize> {
    (0..=split)
        .map(|k| (2 * k * side + split) / (2 * split))
        .collect()
}

/// Sub-block index (`row_block·split + col_block`) of every patch of a `side×side` grid.
pub fn block_of_patch(side: usize, split: usize) -> Vec<u32> {
    let bounds = block_bounds(side, split);
    let band = |i: usize| (0..split).find(|&b| i < bounds[b + 1]).unwrap_or(split - 1);
    let bands: Vec<usize> = (0..side).map(band).collect();
    let mut out = Vec::with_capacity(side * side);
    for r in 0..side {
        for c in 0..side {
            out.push((bands[r] * split + bands[c]) as u32);
        }
    }
    out
}

/// The outcome of Eq. 6–7 for one patch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    pub class: u8,
    pub score: f32,
    /// True where some score lies within epsilon of its threshold or of the runner-up.
    pub near: bool,
}

/// Thresholds and takes the argmax of per-class f32 cosine-max scores. An exact tie goes
/// to the lower class index; every thresholded score 0 means class 0 (none).
pub fn decide(scores: &[f32], sigma: &[f32], epsilon: f32) -> Decision {
    let mut best = 0.0f32;
    let mut class = 0u8;
    let mut runner_up = 0.0f32;
    let mut near = false;
    for (c, (&s, &sig)) in scores.iter().zip(sigma).enumerate() {
        near |= (s - sig).abs() <= epsilon;
        let t = if s >= sig { s } else { 0.0 };
        if t > best {
            runner_up = best;
            best = t;
            class = c as u8 + 1;
        } else if t > runner_up {
            runner_up = t;
        }
    }
    near |= runner_up > 0.0 && best - runner_up <= epsilon;
    Decision {
        class,
        score: best,
        near,
    }
}

/// The same rule in f64, for patches re-decided exactly.
pub fn decide_exact(scores: &[f64], sigma: &[f32]) -> (u8, f32) {
    let mut best = 0.0f64;
    let mut class = 0u8;
    for (c, (&s, &sig)) in scores.iter().zip(sigma).enumerate() {
        let t = if s >= sig as f64 { s } else { 0.0 };
        if t > best {
            best = t;
            class = c as u8 + 1;
        }
    }
    (class, best as f32)
}

/// Cosine in f64 from raw f32 vectors; 0 where either norm is 0.
pub fn cosine_f64(x: &[f32], q: &[f32]) -> f64 {
    let (mut xq, mut xx, mut qq) = (0.0f64, 0.0f64, 0.0f64);
    for (&a, &b) in x.iter().zip(q) {
        let (a, b) = (a as f64, b as f64);
        xq += a * b;
        xx += a * a;
        qq += b * b;
    }
    if xx == 0.0 || qq == 0.0 {
        0.0
    } else {
        xq / (xx.sqrt() * qq.sqrt())
    }
}

/// Eq. 5 in f64 for one patch and every class: the max cosine over each class's exemplars
/// (0 for an empty class).
pub fn exact_class_scores(x: &[f32], classes: &[&ExemplarSet]) -> Vec<f64> {
    classes
        .iter()
        .map(|set| {
            (0..set.len())
                .map(|j| cosine_f64(x, set.row(j)))
                .fold(None, |m: Option<f64>, s| Some(m.map_or(s, |m| m.max(s))))
                .unwrap_or(0.0)
        })
        .collect()
}

/// Re-decides one patch in f64 (the shared fallback every backend uses near a boundary).
pub fn redecide(x: &[f32], classes: &[&ExemplarSet], sigma: &[f32]) -> (u8, f32) {
    decide_exact(&exact_class_scores(x, classes), sigma)
}

/// Counts classes per image and per sub-block from per-patch classes.
pub fn count_classes(
    class: &[u8],
    block_of: &[u32],
    classes: usize,
    split: usize,
) -> (Vec<u32>, Vec<u32>) {
    let mut counts = vec![0u32; classes];
    let mut blocks = vec![0u32; split * split * classes];
    for (&c, &b) in class.iter().zip(block_of) {
        if c > 0 {
            counts[c as usize - 1] += 1;
            blocks[b as usize * classes + c as usize - 1] += 1;
        }
    }
    (counts, blocks)
}
