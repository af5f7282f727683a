//! The scorer seam: what a [`Survey`](super::Survey) asks of the scoring engine. Given an
//! image and the buffer's live samples, a scorer returns the class counts per sub-block and,
//! on request, the sample the image yields. Two implementations: [`DirectScorer`] (an engine
//! and embeddings, for the vehicle and the label page) and the simulator's pair cache, which
//! shares (sample, image) scores across trials.

use super::blocks::{SubBlocks, NO_BLOCK};
use super::context::{SampleBank, SampleId, TARGET_CLASS};
use super::planner::{BlockCounts, BLOCKS, SPLIT};
use crate::score::{ExemplarSet, Job, ScoreEngine, ScoreParams};
use crate::store::{grid_side, PatchStore};
use crate::util::seeds::Key;
use crate::{Error, Result};
use std::collections::HashMap;
use std::sync::Arc;

/// The survey's two thresholds (Eq. 6), each in [0, 1]: built only through a checking
/// constructor, so a value that exists is valid.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Thresholds {
    target: f32,
    context: f32,
}

impl Default for Thresholds {
    /// [`Thresholds::PAPER`].
    fn default() -> Self {
        Self::PAPER
    }
}

impl Thresholds {
    /// The paper's thresholds for DINOv2 ([`ScoreParams::PAPER_SIGMA`]): the default of every
    /// command's `--sigma` and of an experiment's sweep.
    pub const PAPER: Thresholds = Thresholds {
        target: ScoreParams::PAPER_SIGMA[0],
        context: ScoreParams::PAPER_SIGMA[1],
    };

    /// σ_target and σ_context, refused unless each lies in [0, 1] (named `sigma`).
    pub fn new(target: f32, context: f32) -> Result<Self> {
        Self::from_slice("sigma", &[target, context])
    }

    /// [`Self::new`] for a constant: an invalid pair fails to compile.
    pub const fn new_const(target: f32, context: f32) -> Self {
        assert!(target >= 0.0 && target <= 1.0 && context >= 0.0 && context <= 1.0);
        Self { target, context }
    }

    /// σ_target.
    pub fn target(&self) -> f32 {
        self.target
    }

    /// σ_context.
    pub fn context(&self) -> f32 {
        self.context
    }

    /// `[σ_target, σ_context]` as the f64 of their shortest decimals (0.3, not
    /// 0.30000001192092896), for settings kept in f64 and printed, like an experiment's sweep.
    pub fn decimal_f64(&self) -> [f64; 2] {
        [self.target, self.context].map(|s| s.to_string().parse().expect("a float's decimal"))
    }

    /// As a `--sigma` value is typed: `target,context` (`0.3,0.1`).
    pub fn flag_text(&self) -> String {
        format!("{},{}", self.target, self.context)
    }

    /// In class order, as the engine takes them.
    pub fn as_vec(&self) -> Vec<f32> {
        vec![self.target, self.context]
    }

    /// Reads `[σ_target, σ_context]`; `flag` names the source in errors.
    pub fn from_slice(flag: &str, sigma: &[f32]) -> Result<Self> {
        match sigma {
            [t, c] => {
                if let Some(s) = [t, c]
                    .into_iter()
                    .find(|s| !(s.is_finite() && (0.0..=1.0).contains(*s)))
                {
                    return Err(Error::config(flag, s, "thresholds lie in [0, 1]"));
                }
                Ok(Thresholds {
                    target: *t,
                    context: *c,
                })
            }
            _ => Err(Error::config(
                flag,
                crate::error::typed_list(sigma),
                "the survey needs two thresholds, target,context",
            )),
        }
    }

    /// The engine parameters for [target, context] with the survey's 3×3 split.
    pub fn score_params(&self, epsilon: f32) -> ScoreParams {
        ScoreParams {
            sigma: self.as_vec(),
            split: SPLIT,
            epsilon,
        }
    }
}

/// What one observation gives the survey.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Target and context patches per sub-block.
    pub blocks: BlockCounts,
    /// Φ_target of the whole image.
    pub target: u32,
    /// Φ_context of the whole image.
    pub context: u32,
    /// The image's sample, where the caller asked for it and Φ_target reached the bar.
    pub sample: Option<SampleId>,
}

/// Folds per-patch classes into an [`Observation`] (no sample); a patch in no sub-block
/// ([`NO_BLOCK`]) counts in the image's totals only.
pub fn count_blocks(class: &[u8], block_of: &[u32]) -> Observation {
    let mut obs = Observation {
        blocks: [[0; 2]; BLOCKS],
        target: 0,
        context: 0,
        sample: None,
    };
    for (&c, &b) in class.iter().zip(block_of) {
        if c == TARGET_CLASS {
            obs.target += 1;
        } else if c != 0 {
            obs.context += 1;
        }
        if c != 0 && b != NO_BLOCK {
            obs.blocks[b as usize][c as usize - 1] += 1;
        }
    }
    obs
}

/// The scoring a survey needs.
pub trait Scorer {
    /// Classifies `image` against the target and the `live` samples and counts the classes
    /// per sub-block. With `sample_at = Some(τ)` and Φ_target ≥ τ, also draws the image's
    /// sample (the first K non-target patches in its seeded order).
    fn observe(
        &mut self,
        image: usize,
        live: &[SampleId],
        sample_at: Option<u32>,
    ) -> Result<Arc<Observation>>;

    /// Hard-substrate patches per sub-block of `image`, where the scorer has a substrate
    /// head (the Segmentation signals need one).
    fn hard_blocks(&self, _image: usize) -> Option<[u32; BLOCKS]> {
        None
    }
}

/// The store holding `image` (the main store, then one store per added image), and its row.
fn locate<'s>(
    store: &'s PatchStore,
    extra: &'s [PatchStore],
    image: usize,
) -> Result<(&'s PatchStore, usize)> {
    if image < store.images() {
        return Ok((store, image));
    }
    let known = store.images() + extra.len();
    extra
        .get(image - store.images())
        .map(|one| (one, 0))
        .ok_or_else(|| Error::input("image", format!("{image} of {known} known")))
}

/// A scorer over an engine and embeddings: every observation is one engine call against
/// the target and the live samples merged into one class. The vehicle appends the images
/// it takes with [`DirectScorer::add_image`].
pub struct DirectScorer<'a> {
    engine: &'a dyn ScoreEngine,
    store: &'a PatchStore,
    extra: Vec<PatchStore>,
    target: ExemplarSet,
    bank: SampleBank,
    params: ScoreParams,
    side: usize,
    blocks: SubBlocks,
    buffers: HashMap<Vec<SampleId>, ExemplarSet>,
    hard: Option<Vec<u32>>,
}

impl<'a> DirectScorer<'a> {
    /// `target` holds the clicked exemplars; `key` seeds the sample orders; `k` is K.
    pub fn new(
        engine: &'a dyn ScoreEngine,
        store: &'a PatchStore,
        target: ExemplarSet,
        thresholds: Thresholds,
        key: Key,
        k: usize,
    ) -> Result<Self> {
        let side = grid_side("store patches", store.patches())?;
        let params = thresholds.score_params(ScoreParams::epsilon_for_dim(store.dim()));
        params.validate(store.patches(), 2)?;
        Ok(Self {
            engine,
            store,
            extra: Vec::new(),
            target,
            bank: SampleBank::new(key, k, store.dim()),
            params,
            side,
            blocks: SubBlocks::north_up(side, SPLIT),
            buffers: HashMap::new(),
            hard: None,
        })
    }

    /// Bins the store's images by their headings (degrees clockwise from the site's north,
    /// one per store image); images added later are north-up.
    pub fn with_headings(mut self, headings: &[f64]) -> Self {
        self.blocks = SubBlocks::for_headings(self.side, SPLIT, headings);
        self
    }

    /// Gives the Segmentation signals their hard-substrate counts, `[images, BLOCKS]` for
    /// the store's images (from a substrate head fitted elsewhere).
    pub fn with_hard_blocks(mut self, hard: Vec<u32>) -> Result<Self> {
        if hard.len() != self.store.images() * BLOCKS {
            return Err(Error::input(
                "hard-substrate counts",
                format!("{} values for {} images", hard.len(), self.store.images()),
            ));
        }
        self.hard = Some(hard);
        Ok(self)
    }

    /// Adds an image's patch embeddings `[patches, dim]`; returns its image index (after
    /// the store's).
    pub fn add_image(&mut self, what: &str, patches: Vec<f32>) -> Result<usize> {
        let one = PatchStore::new(what, patches, 1, self.store.patches(), self.store.dim())?;
        self.extra.push(one);
        Ok(self.store.images() + self.extra.len() - 1)
    }

    /// Images it can score: the store's, then the added ones.
    pub fn images(&self) -> usize {
        self.store.images() + self.extra.len()
    }

    /// The samples drawn so far.
    pub fn samples(&self) -> &SampleBank {
        &self.bank
    }
}

impl Scorer for DirectScorer<'_> {
    fn observe(
        &mut self,
        image: usize,
        live: &[SampleId],
        sample_at: Option<u32>,
    ) -> Result<Arc<Observation>> {
        if !self.buffers.contains_key(live) {
            let set = ExemplarSet::from_rows(
                "context buffer",
                live.iter().flat_map(|&s| {
                    let set = self.bank.set(s);
                    (0..set.len()).map(move |j| set.row(j))
                }),
                self.store.dim(),
            )?;
            self.buffers.insert(live.to_vec(), set);
        }
        let (store, row) = locate(self.store, &self.extra, image)?;
        let job = Job {
            image: row,
            classes: vec![&self.target, &self.buffers[live]],
        };
        let scored = self.engine.score(store, &[job], &self.params)?;
        let class = &scored[0].class;
        let mut obs = count_blocks(class, self.blocks.of(image));
        if sample_at.is_some_and(|tau| obs.target >= tau) {
            obs.sample = Some(self.bank.draw(image, class, |q| store.patch(row, q))?);
        }
        Ok(Arc::new(obs))
    }

    fn hard_blocks(&self, image: usize) -> Option<[u32; BLOCKS]> {
        let row = self
            .hard
            .as_ref()?
            .get(image * BLOCKS..(image + 1) * BLOCKS)?;
        row.try_into().ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_thresholds_read_as_typed() {
        assert_eq!(Thresholds::PAPER.decimal_f64(), [0.3, 0.1]);
        assert_eq!(Thresholds::PAPER.flag_text(), "0.3,0.1");
        assert!(Thresholds::new(0.3, 1.5).is_err());
        assert_eq!(Thresholds::default(), Thresholds::new(0.3, 0.1).unwrap());
    }
}
