//! The simulator's scorer: a cache of (sample, image) scores shared by every trial of one
//! site and species. Every trial that pushes from image I under the same decisions pushes
//! the same sample, so the score of a (sample, image) pair is computed once, in batches, and
//! a trial's context score of a patch is the max over the samples in its buffer. A patch
//! whose combined f32 scores lie within epsilon of a threshold or a tie is re-decided in f64
//! against the trial's whole buffer, so decisions, and curves, equal the f64 reference on
//! every backend. Observations are cached per (image, live samples), across trials.
//!
//! Both caches together hold at most a byte cap ([`PairCache::set_cap`]): past it, the
//! least recently used entries go until a quarter of the cap is free, and an evicted pair or
//! observation is simply computed again when next needed. Decisions are exact, so eviction
//! never changes a class, a sample or a curve; only the counters of work done move.

use super::RunStats;
use crate::score::decide::{max_cosine_f64, sq_norm_f64};
#[cfg(doc)]
use crate::score::exact_class_scores;
use crate::score::{decide, decide_exact, ExemplarSet, Job, ScoreEngine};
use crate::site::Site;
use crate::survey::blocks::SubBlocks;
use crate::survey::clicks::Clicks;
use crate::survey::context::{SampleBank, SampleId};
use crate::survey::planner::{BLOCKS, CENTRE_BLOCK, SPLIT};
use crate::survey::scorer::{count_blocks, Observation, Scorer, Thresholds};
use crate::util::seeds::Key;
use crate::{Error, Result};
use std::collections::{HashMap, HashSet};
use std::sync::Arc;

/// Bookkeeping bytes counted per cached entry beside its payload (hash-map slot, key, Arc
/// header, allocator rounding): an estimate, so the cap bounds the real footprint.
const ENTRY_OVERHEAD: usize = 96;

/// A cached value with the tick of its last use.
type Used<T> = (T, u64);

/// Per-species state shared by every trial: exemplars, samples and the score caches.
pub struct PairCache<'a> {
    site: &'a Site,
    engine: &'a dyn ScoreEngine,
    thresholds: Thresholds,
    epsilon: f32,
    target: ExemplarSet,
    /// `max(S_target, 0)` per patch, `[images, patches]`.
    target_scores: Vec<f32>,
    bank: SampleBank,
    /// `max(S_sample, 0)` per patch of an image, keyed by (sample, image), with the tick of
    /// its last use.
    pairs: HashMap<(SampleId, u32), Used<Arc<[f32]>>>,
    observations: HashMap<(u32, Vec<SampleId>), Used<Arc<Observation>>>,
    /// The use clock: advanced once per call, so what one call needs is never evicted by it.
    tick: u64,
    /// Bytes held by both caches, and their cap.
    bytes: usize,
    cap: usize,
    /// Squared f64 norms of the target's and of each sample's exemplars (by id).
    target_sq: Vec<f64>,
    sample_sq: Vec<Vec<f64>>,
    /// Hard-substrate patches per sub-block, `[images, BLOCKS]`.
    hard: &'a [u32],
    blocks: SubBlocks,
    pub stats: RunStats,
}

impl<'a> PairCache<'a> {
    /// Scores every image of `site` against the clicked target.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        site: &'a Site,
        engine: &'a dyn ScoreEngine,
        clicks: &Clicks,
        thresholds: Thresholds,
        epsilon: f32,
        key: Key,
        k: usize,
        hard: &'a [u32],
    ) -> Result<Self> {
        let store = &site.store;
        if hard.len() != store.images() * BLOCKS {
            return Err(Error::input(
                "hard-substrate counts",
                format!(
                    "{} values for {} images × {BLOCKS} sub-blocks",
                    hard.len(),
                    store.images()
                ),
            ));
        }
        let target = clicks.exemplars(store)?;
        let jobs: Vec<Job> = (0..store.images())
            .map(|image| Job {
                image,
                classes: vec![&target],
            })
            .collect();
        let target_scores = engine.class_maxima(store, &jobs)?.concat();
        let blocks = SubBlocks::for_images(store.patches(), SPLIT, &site.images)?;
        let target_sq = target
            .raw()
            .chunks_exact(store.dim())
            .map(sq_norm_f64)
            .collect();
        Ok(Self {
            site,
            engine,
            thresholds,
            epsilon,
            target,
            target_scores,
            bank: SampleBank::new(key, k, store.dim()),
            pairs: HashMap::new(),
            observations: HashMap::new(),
            tick: 0,
            bytes: 0,
            cap: usize::MAX,
            target_sq,
            sample_sq: Vec::new(),
            hard,
            blocks,
            stats: RunStats::default(),
        })
    }

    /// Caps the bytes both caches hold (default: no cap).
    pub fn set_cap(&mut self, bytes: usize) {
        self.cap = bytes;
        self.evict();
    }

    /// Bytes the caches hold now.
    pub fn cached_bytes(&self) -> usize {
        self.bytes
    }

    fn pair_bytes(&self) -> usize {
        self.site.store.patches() * std::mem::size_of::<f32>() + ENTRY_OVERHEAD
    }

    fn observation_bytes(live: usize) -> usize {
        std::mem::size_of::<Observation>() + live * std::mem::size_of::<SampleId>() + ENTRY_OVERHEAD
    }

    /// Past the cap, drops the least recently used entries (never those of the current
    /// tick) until a quarter of the cap is free.
    fn evict(&mut self) {
        if self.bytes <= self.cap {
            return;
        }
        let goal = self.cap - self.cap / 4;
        let pair = self.pair_bytes();
        let mut by_age: Vec<(u64, usize)> = self
            .pairs
            .values()
            .map(|&(_, t)| (t, pair))
            .chain(
                self.observations
                    .iter()
                    .map(|((_, live), &(_, t))| (t, Self::observation_bytes(live.len()))),
            )
            .filter(|&(t, _)| t < self.tick)
            .collect();
        by_age.sort_unstable_by_key(|&(t, _)| t);
        let (mut freed, mut cutoff) = (0usize, None);
        for (t, b) in by_age {
            if self.bytes - freed <= goal {
                break;
            }
            freed += b;
            cutoff = Some(t);
        }
        let Some(cutoff) = cutoff else { return };
        // Ties at the cutoff tick go too: they were last used together.
        let before = self.pairs.len() + self.observations.len();
        self.pairs.retain(|_, &mut (_, t)| t > cutoff);
        self.observations.retain(|_, &mut (_, t)| t > cutoff);
        let after = self.pairs.len() + self.observations.len();
        self.stats.evicted += (before - after) as u64;
        self.bytes = self.pairs.len() * pair
            + self
                .observations
                .keys()
                .map(|(_, live)| Self::observation_bytes(live.len()))
                .sum::<usize>();
    }

    /// The samples drawn so far.
    pub fn samples(&self) -> &SampleBank {
        &self.bank
    }

    /// Whether the observation of `image` under `live` is already cached.
    pub fn has_observation(&self, image: usize, live: &[SampleId]) -> bool {
        self.observations
            .contains_key(&(image as u32, live.to_vec()))
    }

    /// Scores, in one engine call, every (sample, image) pair not yet cached: one job per
    /// image, with each missing sample as a class, so an image's patches are read once.
    pub fn ensure_pairs(&mut self, wanted: &[(SampleId, u32)]) -> Result<()> {
        self.tick += 1;
        let tick = self.tick;
        let mut by_image: HashMap<u32, Vec<SampleId>> = HashMap::new();
        let mut seen = HashSet::new();
        for &(b, image) in wanted {
            match self.pairs.get_mut(&(b, image)) {
                Some(entry) => entry.1 = tick,
                None => {
                    if seen.insert((b, image)) {
                        by_image.entry(image).or_default().push(b);
                    }
                }
            }
        }
        if by_image.is_empty() {
            return Ok(());
        }
        let mut groups: Vec<(u32, Vec<SampleId>)> = by_image.into_iter().collect();
        groups.sort_unstable();
        let jobs: Vec<Job> = groups
            .iter()
            .map(|(image, bs)| Job {
                image: *image as usize,
                classes: bs.iter().map(|&b| self.bank.set(b)).collect(),
            })
            .collect();
        let scored = self.engine.class_maxima(&self.site.store, &jobs)?;
        drop(jobs);
        let p = self.site.store.patches();
        let pair = self.pair_bytes();
        self.stats.engine_calls += 1;
        for ((image, bs), maxima) in groups.into_iter().zip(scored) {
            self.stats.pairs_scored += bs.len() as u64;
            for (c, b) in bs.into_iter().enumerate() {
                self.pairs
                    .insert((b, image), (maxima[c * p..(c + 1) * p].into(), tick));
                self.bytes += pair;
            }
        }
        self.evict();
        Ok(())
    }

    /// Scores, in one engine call, the pairs behind every `(image, live)` observation not
    /// yet cached: the lockstep simulator calls this once per step for all its trials.
    pub fn prefetch(&mut self, needs: &[(usize, Vec<SampleId>)]) -> Result<()> {
        // The observations found now are marked used with the pairs scored next, so the
        // step's own inserts do not evict them.
        let tick = self.tick + 1;
        let mut wanted: Vec<(SampleId, u32)> = Vec::new();
        for (image, live) in needs {
            match self.observations.get_mut(&(*image as u32, live.clone())) {
                Some(entry) => entry.1 = tick,
                None => wanted.extend(live.iter().map(|&b| (b, *image as u32))),
            }
        }
        self.ensure_pairs(&wanted)
    }

    /// The exact (f64) class of patch `x` against the target and a buffer of `live`
    /// samples: the context score is the max over the samples.
    /// The f64 cosines are [`exact_class_scores`]'s bit for bit (see [`max_cosine_f64`]).
    fn redecide(&self, live: &[SampleId], x: &[f32]) -> u8 {
        let xx = sq_norm_f64(x);
        let target = max_cosine_f64(x, xx, self.target.raw(), &self.target_sq).unwrap_or(0.0);
        let context = live
            .iter()
            .filter_map(|&b| {
                max_cosine_f64(x, xx, self.bank.set(b).raw(), &self.sample_sq[b as usize])
            })
            .fold(0.0f64, f64::max);
        decide_exact(&[target, context], &self.thresholds.as_vec()).0
    }

    /// The squared f64 norms of every sample's exemplars, for the f64 re-decision.
    fn ensure_sample_norms(&mut self) {
        while self.sample_sq.len() < self.bank.len() {
            let set = self.bank.set(self.sample_sq.len() as SampleId);
            let sq = set.raw().chunks_exact(set.dim()).map(sq_norm_f64).collect();
            self.sample_sq.push(sq);
        }
    }

    /// The class of every patch of `image` for a buffer holding `live` samples (none: the
    /// target alone).
    fn classify(&mut self, live: &[SampleId], image: usize) -> Result<Vec<u8>> {
        let wanted: Vec<(SampleId, u32)> = live.iter().map(|&b| (b, image as u32)).collect();
        self.ensure_pairs(&wanted)?;
        self.ensure_sample_norms();
        let store = &self.site.store;
        let p = store.patches();
        let sigma = self.thresholds.as_vec();
        let st = &self.target_scores[image * p..(image + 1) * p];
        let pairs: Vec<Arc<[f32]>> = live
            .iter()
            .map(|&b| self.pairs[&(b, image as u32)].0.clone())
            .collect();
        let mut class = vec![0u8; p];
        // The engine's class_maxima may be coarser than f32 (AMX bf16): widen to its bound.
        let epsilon = self.epsilon.max(self.engine.epsilon(store.dim()));
        for (q, out) in class.iter_mut().enumerate() {
            let sc = pairs.iter().map(|s| s[q]).fold(0.0f32, f32::max);
            let d = decide(&[st[q], sc], &sigma, epsilon);
            *out = if d.near {
                self.stats.redecided += 1;
                self.redecide(live, store.patch(image, q))
            } else {
                d.class
            };
        }
        Ok(class)
    }

    /// Mean thresholded target and `sample` context scores over the centre sub-block of
    /// `image` (the per-cell detection scores of the heatmaps and the scatter).
    pub fn centre_scores(&mut self, image: usize, sample: SampleId) -> Result<(f64, f64)> {
        self.ensure_pairs(&[(sample, image as u32)])?;
        let p = self.site.store.patches();
        let st = &self.target_scores[image * p..(image + 1) * p];
        let sc = &self.pairs[&(sample, image as u32)].0;
        let sigma = self.thresholds;
        let kept = |v: f32, s: f32| if v >= s { v as f64 } else { 0.0 };
        let (mut t, mut c, mut n) = (0.0, 0.0, 0usize);
        let block_of = self.blocks.of(image);
        for q in (0..p).filter(|&q| block_of[q] as usize == CENTRE_BLOCK) {
            t += kept(st[q], sigma.target());
            c += kept(sc[q], sigma.context());
            n += 1;
        }
        let n = n.max(1) as f64;
        Ok((t / n, c / n))
    }
}

impl Scorer for PairCache<'_> {
    fn observe(
        &mut self,
        image: usize,
        live: &[SampleId],
        sample_at: Option<u32>,
    ) -> Result<Arc<Observation>> {
        let key = (image as u32, live.to_vec());
        let wants_sample =
            |o: &Observation| sample_at.is_some_and(|tau| o.target >= tau) && o.sample.is_none();
        let tick = self.tick;
        if let Some((obs, used)) = self.observations.get_mut(&key) {
            if !wants_sample(obs) {
                *used = tick;
                self.stats.cache_hits += 1;
                return Ok(obs.clone());
            }
        }
        let class = self.classify(live, image)?;
        let mut obs = count_blocks(&class, self.blocks.of(image));
        self.stats.observations += 1;
        if sample_at.is_some_and(|tau| obs.target >= tau) {
            let store = &self.site.store;
            let before = self.bank.len();
            obs.sample = Some(self.bank.draw(image, &class, |q| store.patch(image, q))?);
            self.stats.samples += (self.bank.len() - before) as u64;
        }
        let obs = Arc::new(obs);
        let bytes = Self::observation_bytes(live.len());
        if self
            .observations
            .insert(key, (obs.clone(), self.tick))
            .is_none()
        {
            self.bytes += bytes;
        }
        self.evict();
        Ok(obs)
    }

    fn hard_blocks(&self, image: usize) -> Option<[u32; BLOCKS]> {
        let row = self.hard.get(image * BLOCKS..(image + 1) * BLOCKS)?;
        row.try_into().ok()
    }
}
