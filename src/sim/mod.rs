//! The survey simulation: for one site and species, simulate the operator's clicks, build
//! the context buffer, precompute what does not depend on the trajectory, and run every
//! greedy trial of every policy in lockstep. Rewards are the ground-truth target area of
//! each first-visited cell.
//!
//! A context buffer is a FIFO of *samples*: the K non-target patches taken from one image
//! (the initial sample from the target image, then one per strong observation). A sample
//! drawn from image I is the first K non-target patches of I in a seeded order fixed per
//! image, so every trial that pushes from I pushes the same sample. That makes the score of
//! a (sample, image) pair shareable by every trial: each step makes one engine call for
//! the pairs no trial has needed before, and a trial's context score of a patch is the max
//! over the samples in its buffer. Any patch whose combined f32 scores lie within epsilon
//! of a threshold or a tie is re-decided in f64 against the trial's whole buffer, so the
//! decisions, and the curves, are the same on every backend.

pub mod curves;
pub mod seeds;

use crate::score::{
    block_of_patch, count_classes, decide, decide_exact, exact_class_scores, ExemplarSet, Job,
    ScoreEngine, ScoreParams,
};
use crate::site::{Cell, Site};
use crate::survey::clicks::{simulate_clicks, ClickParams, Clicks};
use crate::survey::context::{first_non_target, random_order, ContextMode, ContextParams};
use crate::survey::policy::{greedy_step, lawnmower, Signal, SignalWeights, StuckRule};
use crate::survey::segmentation::{HeadParams, SubstrateHead};
use crate::{Error, Result};
use curves::{RewardCurve, TIME_POINTS};
use rand::Rng;
use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::Arc;

/// One greedy configuration: a signal and, where the signal uses it, a buffer mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PolicySpec {
    pub signal: Signal,
    /// `None` for signals that ignore the context buffer (Segmentation).
    pub context: Option<ContextMode>,
}

impl PolicySpec {
    /// Every signal, with Fixed and Running where the signal uses the buffer.
    pub fn all() -> Vec<PolicySpec> {
        let mut out = Vec::new();
        for signal in Signal::ALL {
            if signal.uses_context() {
                for context in [ContextMode::Fixed, ContextMode::Running] {
                    out.push(PolicySpec {
                        signal,
                        context: Some(context),
                    });
                }
            } else {
                out.push(PolicySpec {
                    signal,
                    context: None,
                });
            }
        }
        out
    }

    pub fn context_name(&self) -> &'static str {
        self.context.map_or("none", |c| c.name())
    }
}

/// Everything a simulation run is configured by. Defaults follow the paper.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Master seed (default 0): the same seed gives the same trials on every backend.
    pub seed: u64,
    /// Greedy trials per configuration (default 100).
    pub trials: usize,
    /// Thresholds `[σ_target, σ_context]` (0.3, 0.1), split (must be 3) and epsilon.
    pub params: ScoreParams,
    pub context: ContextParams,
    pub clicks: ClickParams,
    pub weights: SignalWeights,
    pub stuck: StuckRule,
    pub head: HeadParams,
    /// The greedy configurations to run (default [`PolicySpec::all`]).
    pub policies: Vec<PolicySpec>,
    /// The operator's clicks for the species being run; `None` simulates them from ground
    /// truth (default).
    pub given_clicks: Option<Clicks>,
}

impl SimConfig {
    pub fn new(dim: usize) -> Self {
        Self {
            seed: 0,
            trials: 100,
            params: ScoreParams::paper(dim),
            context: ContextParams::default(),
            clicks: ClickParams::default(),
            weights: SignalWeights::default(),
            stuck: StuckRule::RandomStep,
            head: HeadParams::default(),
            policies: PolicySpec::all(),
            given_clicks: None,
        }
    }

    pub fn validate(&self) -> Result<()> {
        if self.trials == 0 {
            return Err(Error::config("trials", 0, "must be ≥ 1"));
        }
        if self.params.split != 3 {
            return Err(Error::config(
                "split",
                self.params.split,
                "the planner maps the 3×3 sub-blocks onto the 8 neighbours, so it must be 3",
            ));
        }
        if self.params.sigma.len() != 2 {
            return Err(Error::config(
                "sigma",
                format!("{:?}", self.params.sigma),
                "the survey needs [target, context]",
            ));
        }
        self.context.validate()?;
        if !self.context.capacity.is_multiple_of(self.context.k) {
            return Err(Error::config(
                "context capacity",
                self.context.capacity,
                format!(
                    "must be a multiple of k ({}): the simulator's FIFO holds whole samples",
                    self.context.k
                ),
            ));
        }
        Ok(())
    }
}

/// Counters of one species' run, reported in `summary.json`.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RunStats {
    /// Engine calls that scored (sample, image) pairs, the Fixed precompute included.
    pub engine_calls: u64,
    /// (sample, image) pairs scored by the engine, precompute included.
    pub pairs_scored: u64,
    /// Distinct samples (context batches) created.
    pub samples: u64,
    /// Observations computed from cached pair scores.
    pub observations: u64,
    /// Observations answered from a trial's cache (same image, unchanged buffer).
    pub cache_hits: u64,
    /// Patches re-decided in f64 near a threshold or a tie.
    pub redecided: u64,
    /// Running-buffer updates (observations with Φ_target ≥ τ).
    pub pushes: u64,
}

/// The outcome of one site and species.
#[derive(Debug, Clone)]
pub struct SpeciesRun {
    pub site: String,
    pub species: String,
    pub clicks: Clicks,
    /// Patches of the clicked image in the initial (and Fixed) context buffer.
    pub context_sample: Vec<u32>,
    pub curves: Vec<RewardCurve>,
    pub stats: RunStats,
    pub maps: CellMaps,
}

impl SpeciesRun {
    /// A notice when the clicked image had fewer than K non-target patches, so the initial
    /// (and Fixed) context buffer is short, or empty and EC is blind. It happens when the
    /// target threshold is low for the model: every patch of the image matches the clicks.
    pub fn short_sample_notice(&self, k: usize) -> Option<String> {
        let n = self.context_sample.len();
        (n < k).then(|| {
            format!(
                "notice: {} {}: the clicked image {} has {n} non-target patches, so the initial \
                 context buffer holds {n} of K = {k}{}",
                self.site,
                self.species,
                self.clicks.image,
                if n == 0 {
                    " and the Fixed EC signal is zero everywhere; a higher σ_target helps"
                } else {
                    ""
                }
            )
        })
    }
}

/// What the Fixed buffer sees of each cell, from the centre sub-block of the cell's
/// candidate image (the part of it that covers the cell): the target and context detections
/// (patch counts after the argmax, what the planner follows) and the detection scores (the
/// mean thresholded cosine-max S̃ of each class, before the argmax, so a patch can score
/// for both). These feed the paper's per-cell heatmaps and its monotonicity scatter.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CellMaps {
    /// The grid the per-cell vectors are laid out on, row-major.
    pub rows: usize,
    pub cols: usize,
    pub target: Vec<u32>,
    pub context: Vec<u32>,
    pub target_score: Vec<f64>,
    pub context_score: Vec<f64>,
    /// Ground-truth area of the species per cell.
    pub gt: Vec<f64>,
    /// A cell whose candidate is the clicked target image.
    pub clicked_cell: Option<usize>,
}

/// What a planner reads from one observation.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// `[9, 2]`: target and context patches per sub-block.
    pub blocks: Vec<u32>,
    /// Φ_target of the whole image.
    pub target: u32,
    /// The sample a running buffer pushes after this observation (Φ_target ≥ τ).
    pub push: Option<u32>,
}

/// Per-species state shared by every trial: exemplars, samples and the pair-score cache.
pub struct Experiment<'a> {
    site: &'a Site,
    engine: &'a dyn ScoreEngine,
    cfg: &'a SimConfig,
    key: seeds::Key,
    pub clicks: Clicks,
    target: ExemplarSet,
    /// `max(S_target, 0)` per patch, `[images, patches]`.
    target_scores: Vec<f32>,
    samples: Vec<ExemplarSet>,
    sample_ids: HashMap<(usize, Vec<u32>), u32>,
    /// `max(S_sample, 0)` per patch of an image, keyed by (sample, image).
    pair_scores: HashMap<(u32, u32), Arc<[f32]>>,
    pick_order: Vec<Option<Vec<u32>>>,
    block_of: Vec<u32>,
    pub stats: RunStats,
}

impl<'a> Experiment<'a> {
    /// Simulates the clicks, scores every image against the target, and builds the initial
    /// sample (K non-target patches of the target image, classified by the target alone).
    pub fn new(
        site: &'a Site,
        species: usize,
        engine: &'a dyn ScoreEngine,
        cfg: &'a SimConfig,
    ) -> Result<Self> {
        cfg.validate()?;
        let store = &site.store;
        let key = seeds::Key::new(cfg.seed, &site.name, &site.species[species]);
        let clicks = match &cfg.given_clicks {
            Some(given) => check_clicks(site, given)?,
            None => simulate_clicks(site, species, &cfg.clicks, &mut key.rng("clicks", 0))?,
        };
        let target = ExemplarSet::from_rows(
            "target exemplars",
            clicks.patches.iter().map(|&p| store.patch(clicks.image, p)),
            store.dim(),
        )?;
        let jobs: Vec<Job> = (0..store.images())
            .map(|image| Job {
                image,
                classes: vec![&target],
            })
            .collect();
        let target_scores = engine.class_maxima(store, &jobs)?.concat();
        let side = crate::store::grid_side("site patches", store.patches())?;
        let mut exp = Self {
            site,
            engine,
            cfg,
            key,
            clicks,
            target,
            target_scores,
            samples: Vec::new(),
            sample_ids: HashMap::new(),
            pair_scores: HashMap::new(),
            pick_order: vec![None; store.images()],
            block_of: block_of_patch(side, 3),
            stats: RunStats::default(),
        };
        let image = exp.clicks.image;
        let class = exp.classify(&[], image);
        let initial = exp.sample(image, &class)?;
        debug_assert_eq!(initial, 0);
        Ok(exp)
    }

    /// The patches of sample `id` (in its image).
    fn sample_patches(&self, id: u32) -> Vec<u32> {
        self.sample_ids
            .iter()
            .find(|(_, &sid)| sid == id)
            .map(|((_, picks), _)| picks.clone())
            .unwrap_or_default()
    }

    /// The sample of image `image` given its classes: the first K non-target patches in
    /// the image's seeded order. Returns its id, creating it on first use.
    fn sample(&mut self, image: usize, class: &[u8]) -> Result<u32> {
        let p = self.site.store.patches();
        let key = self.key;
        let order = self.pick_order[image]
            .get_or_insert_with(|| random_order(p, &mut key.rng("sample-order", image as u64)));
        let picks = first_non_target(class, 1, order, self.cfg.context.k);
        if let Some(&id) = self.sample_ids.get(&(image, picks.clone())) {
            return Ok(id);
        }
        let store = &self.site.store;
        let set = ExemplarSet::from_rows(
            "context sample",
            picks.iter().map(|&q| store.patch(image, q as usize)),
            store.dim(),
        )?;
        let id = self.samples.len() as u32;
        self.samples.push(set);
        self.sample_ids.insert((image, picks), id);
        self.stats.samples += 1;
        Ok(id)
    }

    /// Scores, in one engine call, every (sample, image) pair not yet cached: one job per
    /// image, with each missing sample as a class, so an image's patches are read once.
    fn ensure_pairs(&mut self, wanted: &[(u32, u32)]) -> Result<()> {
        let mut by_image: HashMap<u32, Vec<u32>> = HashMap::new();
        let mut seen = HashSet::new();
        for &(b, image) in wanted {
            if !self.pair_scores.contains_key(&(b, image)) && seen.insert((b, image)) {
                by_image.entry(image).or_default().push(b);
            }
        }
        if by_image.is_empty() {
            return Ok(());
        }
        let mut groups: Vec<(u32, Vec<u32>)> = by_image.into_iter().collect();
        groups.sort_unstable();
        let jobs: Vec<Job> = groups
            .iter()
            .map(|(image, bs)| Job {
                image: *image as usize,
                classes: bs.iter().map(|&b| &self.samples[b as usize]).collect(),
            })
            .collect();
        let scored = self.engine.class_maxima(&self.site.store, &jobs)?;
        drop(jobs);
        let p = self.site.store.patches();
        self.stats.engine_calls += 1;
        for ((image, bs), maxima) in groups.into_iter().zip(scored) {
            self.stats.pairs_scored += bs.len() as u64;
            for (c, b) in bs.into_iter().enumerate() {
                self.pair_scores
                    .insert((b, image), maxima[c * p..(c + 1) * p].into());
            }
        }
        Ok(())
    }

    /// The exact (f64) class of patch `x` against the target and a buffer of `live`
    /// samples: the context score is the max over the samples.
    fn redecide(&self, live: &[u32], x: &[f32]) -> u8 {
        let mut classes: Vec<&ExemplarSet> = vec![&self.target];
        classes.extend(live.iter().map(|&b| &self.samples[b as usize]));
        let scores = exact_class_scores(x, &classes);
        let context = scores[1..].iter().copied().fold(0.0f64, f64::max);
        decide_exact(&[scores[0], context], &self.cfg.params.sigma).0
    }

    /// The class of every patch of `image` for a buffer holding `live` samples (none: the
    /// target alone); all their pair scores must be cached.
    fn classify(&mut self, live: &[u32], image: usize) -> Vec<u8> {
        let store = &self.site.store;
        let p = store.patches();
        let params = &self.cfg.params;
        let st = &self.target_scores[image * p..(image + 1) * p];
        let pairs: Vec<Arc<[f32]>> = live
            .iter()
            .map(|&b| self.pair_scores[&(b, image as u32)].clone())
            .collect();
        let mut class = vec![0u8; p];
        // The engine's class_maxima may be coarser than f32 (AMX bf16): widen to its bound.
        let epsilon = params.epsilon.max(self.engine.epsilon(store.dim()));
        for q in 0..p {
            let sc = pairs.iter().map(|s| s[q]).fold(0.0f32, f32::max);
            let d = decide(&[st[q], sc], &params.sigma, epsilon);
            class[q] = if d.near {
                self.stats.redecided += 1;
                self.redecide(live, store.patch(image, q))
            } else {
                d.class
            };
        }
        class
    }

    /// Mean thresholded target and Fixed-context scores over the centre sub-block of `image`;
    /// the pair scores of sample 0 must be cached.
    fn centre_scores(&self, image: usize) -> (f64, f64) {
        let p = self.site.store.patches();
        let sigma = &self.cfg.params.sigma;
        let st = &self.target_scores[image * p..(image + 1) * p];
        let sc = &self.pair_scores[&(0, image as u32)];
        let kept = |v: f32, s: f32| if v >= s { v as f64 } else { 0.0 };
        let (mut t, mut c, mut n) = (0.0, 0.0, 0usize);
        for q in (0..p).filter(|&q| self.block_of[q] == 4) {
            t += kept(st[q], sigma[0]);
            c += kept(sc[q], sigma[1]);
            n += 1;
        }
        let n = n.max(1) as f64;
        (t / n, c / n)
    }

    /// Classes and counts of `image` for a buffer holding `live` samples; all their pair
    /// scores must be cached. With `running`, also the sample to push when Φ_target ≥ τ.
    fn observe(&mut self, live: &[u32], image: usize, running: bool) -> Result<Observation> {
        let class = self.classify(live, image);
        let (counts, blocks) = count_classes(&class, &self.block_of, 2, 3);
        self.stats.observations += 1;
        let push = if running && counts[0] >= self.cfg.context.tau {
            Some(self.sample(image, &class)?)
        } else {
            None
        };
        Ok(Observation {
            blocks,
            target: counts[0],
            push,
        })
    }
}

/// Refuses clicks that name an image or patch the site does not have, or no patch at all.
fn check_clicks(site: &Site, clicks: &Clicks) -> Result<Clicks> {
    let (images, patches) = (site.store.images(), site.store.patches());
    if clicks.image >= images {
        return Err(Error::input(
            "exemplar clicks",
            format!("name image {} of {images}", clicks.image),
        ));
    }
    if clicks.patches.is_empty() {
        return Err(Error::input("exemplar clicks", "select no patch"));
    }
    if let Some(p) = clicks.patches.iter().find(|&&p| p >= patches) {
        return Err(Error::input(
            "exemplar clicks",
            format!("name patch {p}; images have {patches}"),
        ));
    }
    Ok(clicks.clone())
}

/// One greedy trial's state.
struct Trial {
    policy: usize,
    rng: rand_chacha::ChaCha8Rng,
    pos: Cell,
    visited: Vec<bool>,
    /// Cumulative reward after n visits, n = 0..=cells.
    cum: Vec<f64>,
    /// Running only: the FIFO of sample ids and a version that changes on every push.
    fifo: VecDeque<u32>,
    version: u64,
    cache: Vec<Option<(u64, Arc<Observation>)>>,
}

/// Runs one species at one site: the lawnmower and every greedy configuration.
pub fn run_species(
    site: &Site,
    species: usize,
    hard_blocks: &[u32],
    engine: &dyn ScoreEngine,
    cfg: &SimConfig,
    progress: &dyn Fn(u64),
) -> Result<SpeciesRun> {
    cfg.validate()?;
    let total = site.gt_total(species);
    if total <= 0.0 {
        return Err(Error::input(
            format!("site {} species {}", site.name, site.species[species]),
            "has no ground-truth area, so rewards are undefined",
        ));
    }
    let grid = &site.grid;
    let cells = grid.cells();
    let images = site.store.images();
    if hard_blocks.len() != images * 9 {
        return Err(Error::input(
            "hard-substrate counts",
            format!(
                "{} values for {images} images × 9 sub-blocks",
                hard_blocks.len()
            ),
        ));
    }
    let mut exp = Experiment::new(site, species, engine, cfg)?;
    let key = exp.key;

    // Trajectory-independent: the initial sample against every image (the Fixed buffer).
    let uses_buffer = cfg.policies.iter().any(|p| p.context.is_some());
    let mut fixed: Vec<Option<Arc<Observation>>> = vec![None; images];
    if uses_buffer {
        let all: Vec<(u32, u32)> = (0..images as u32).map(|i| (0, i)).collect();
        exp.ensure_pairs(&all)?;
    }

    let mut curves = vec![lawnmower_curve(site, species, total)];
    let starts: Vec<Cell> = (0..cfg.trials)
        .map(|k| grid.cell(key.rng("start", k as u64).random_range(0..cells)))
        .collect();
    let capacity = cfg.context.capacity / cfg.context.k;
    let mut trials: Vec<Trial> = Vec::new();
    for (pi, policy) in cfg.policies.iter().enumerate() {
        let name = format!("{}/{}", policy.signal.name(), policy.context_name());
        for (k, &start) in starts.iter().enumerate() {
            trials.push(Trial {
                policy: pi,
                rng: key.rng(&name, k as u64),
                pos: start,
                visited: vec![false; cells],
                cum: vec![0.0],
                fifo: VecDeque::from([0]),
                version: 0,
                cache: if policy.context == Some(ContextMode::Running) {
                    vec![None; images]
                } else {
                    Vec::new()
                },
            });
        }
    }

    for t in 0..cells {
        for trial in &mut trials {
            let i = grid.index(trial.pos);
            let gain = if trial.visited[i] {
                0.0
            } else {
                site.gt(i, species)
            };
            trial.visited[i] = true;
            let last = *trial.cum.last().unwrap_or(&0.0);
            trial.cum.push(last + gain);
        }
        progress(1);
        if t + 1 == cells {
            break;
        }
        // Which observations are needed, and the pair scores behind them.
        let mut wanted = Vec::new();
        for trial in &trials {
            let image = site.candidate[grid.index(trial.pos)];
            match cfg.policies[trial.policy].context {
                Some(ContextMode::Running) => {
                    if !matches!(&trial.cache[image], Some((v, _)) if *v == trial.version) {
                        wanted.extend(trial.fifo.iter().map(|&b| (b, image as u32)));
                    }
                }
                Some(ContextMode::Fixed) | None => {}
            }
        }
        exp.ensure_pairs(&wanted)?;
        for trial in &mut trials {
            let policy = cfg.policies[trial.policy];
            let image = site.candidate[grid.index(trial.pos)];
            let obs: Option<Arc<Observation>> = match policy.context {
                Some(ContextMode::Running) => Some(match &trial.cache[image] {
                    Some((v, o)) if *v == trial.version => {
                        exp.stats.cache_hits += 1;
                        o.clone()
                    }
                    _ => {
                        let live: Vec<u32> = trial.fifo.iter().copied().collect();
                        let o = Arc::new(exp.observe(&live, image, true)?);
                        trial.cache[image] = Some((trial.version, o.clone()));
                        o
                    }
                }),
                Some(ContextMode::Fixed) => Some(match &fixed[image] {
                    Some(o) => o.clone(),
                    None => {
                        let o = Arc::new(exp.observe(&[0], image, false)?);
                        fixed[image] = Some(o.clone());
                        o
                    }
                }),
                None => None,
            };
            if let Some(push) = obs.as_ref().and_then(|o| o.push) {
                trial.fifo.push_back(push);
                if trial.fifo.len() > capacity {
                    trial.fifo.pop_front();
                }
                trial.version += 1;
                exp.stats.pushes += 1;
            }
            let hard = &hard_blocks[image * 9..image * 9 + 9];
            let value = |r: usize, s: usize| {
                let b = r * 3 + s;
                let (tc, cc) = obs
                    .as_ref()
                    .map_or((0, 0), |o| (o.blocks[b * 2], o.blocks[b * 2 + 1]));
                policy.signal.value(tc, cc, hard[b], cfg.weights)
            };
            trial.pos = greedy_step(
                grid,
                trial.pos,
                &trial.visited,
                value,
                cfg.stuck,
                &mut trial.rng,
            );
        }
    }

    for (pi, policy) in cfg.policies.iter().enumerate() {
        let runs: Vec<&[f64]> = trials
            .iter()
            .filter(|t| t.policy == pi)
            .map(|t| t.cum.as_slice())
            .collect();
        let (mean_pct, std_pct) = summarise(&runs, total);
        curves.push(RewardCurve {
            site: site.name.clone(),
            species: site.species[species].clone(),
            policy: policy.signal.name().to_string(),
            context: policy.context_name().to_string(),
            mean_pct,
            std_pct,
            trials: runs.len(),
        });
    }
    // The per-cell maps under the Fixed buffer.
    let all: Vec<(u32, u32)> = (0..images as u32).map(|i| (0, i)).collect();
    exp.ensure_pairs(&all)?;
    let mut maps = CellMaps {
        rows: grid.rows,
        cols: grid.cols,
        ..CellMaps::default()
    };
    for cell in 0..cells {
        let image = site.candidate[cell];
        let obs = match &fixed[image] {
            Some(o) => o.clone(),
            None => {
                let o = Arc::new(exp.observe(&[0], image, false)?);
                fixed[image] = Some(o.clone());
                o
            }
        };
        maps.target.push(obs.blocks[4 * 2]);
        maps.context.push(obs.blocks[4 * 2 + 1]);
        maps.gt.push(site.gt(cell, species));
        let (st, sc) = exp.centre_scores(image);
        maps.target_score.push(st);
        maps.context_score.push(sc);
    }
    maps.clicked_cell = (0..cells).find(|&c| site.candidate[c] == exp.clicks.image);
    Ok(SpeciesRun {
        site: site.name.clone(),
        species: site.species[species].clone(),
        clicks: exp.clicks.clone(),
        context_sample: exp.sample_patches(0),
        curves,
        stats: exp.stats.clone(),
        maps,
    })
}

/// The lawnmower's curve: one deterministic trajectory.
pub fn lawnmower_curve(site: &Site, species: usize, total: f64) -> RewardCurve {
    let mut cum = vec![0.0];
    for cell in lawnmower(&site.grid) {
        let last = *cum.last().unwrap_or(&0.0);
        cum.push(last + site.gt(cell, species));
    }
    let (mean_pct, std_pct) = summarise(&[cum.as_slice()], total);
    RewardCurve {
        site: site.name.clone(),
        species: site.species[species].clone(),
        policy: "lawnmower".into(),
        context: "none".into(),
        mean_pct,
        std_pct,
        trials: 1,
    }
}

/// Mean and population standard deviation over trials of the percent sampled at each
/// time point `p` (after `round(p·T/100)` visits, T the lawnmower's length).
pub fn summarise(runs: &[&[f64]], total: f64) -> (Vec<f64>, Vec<f64>) {
    let mut mean = Vec::with_capacity(TIME_POINTS);
    let mut std = Vec::with_capacity(TIME_POINTS);
    let n = runs.len().max(1) as f64;
    for p in 0..TIME_POINTS {
        let at = |run: &[f64]| {
            let visits_total = run.len() - 1;
            let idx = (p * visits_total + 50) / 100;
            100.0 * run[idx] / total
        };
        let m = runs.iter().map(|r| at(r)).sum::<f64>() / n;
        let v = runs.iter().map(|r| (at(r) - m).powi(2)).sum::<f64>() / n;
        mean.push(m);
        std.push(v.sqrt());
    }
    (mean, std)
}

/// Fits the substrate head of a site and counts hard patches per sub-block of every image.
pub fn hard_substrate_blocks(site: &Site, cfg: &SimConfig) -> Result<Vec<u32>> {
    let key = seeds::Key::new(cfg.seed, &site.name, "substrate-head");
    let head = SubstrateHead::fit(site, &cfg.head, &mut key.rng("fit", 0))?;
    head.block_counts(site, 3)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::score::cpu::CpuEngine;
    use crate::site::synthetic::{generate, SiteKind, SyntheticSpec};

    /// The shared-sample path (max over cached per-sample scores, f64 near boundaries) gives
    /// the same classes and counts as scoring each image against the whole buffer at once.
    #[test]
    fn sample_cache_equals_scoring_the_whole_buffer() {
        let spec = SyntheticSpec {
            grid: 12,
            patch_side: 25,
            dim: 32,
            ..SyntheticSpec::new(SiteKind::Sparse)
        };
        let site = generate(&spec).unwrap();
        let engine = CpuEngine::default();
        let cfg = SimConfig::new(spec.dim);
        let mut exp = Experiment::new(&site, 0, &engine, &cfg).unwrap();
        // Samples from a few images, classified against the target alone.
        let target_only = ScoreParams {
            sigma: vec![cfg.params.sigma[0]],
            ..cfg.params.clone()
        };
        let mut live = vec![0u32];
        for image in [3usize, 40, 77, 120] {
            let job = Job {
                image,
                classes: vec![&exp.target],
            };
            let class = engine.score(&site.store, &[job], &target_only).unwrap()[0]
                .class
                .clone();
            live.push(exp.sample(image, &class).unwrap());
        }
        let images = site.store.images() as u32;
        let wanted: Vec<(u32, u32)> = live
            .iter()
            .flat_map(|&b| (0..images).map(move |i| (b, i)))
            .collect();
        exp.ensure_pairs(&wanted).unwrap();
        let rows: Vec<f32> = live
            .iter()
            .flat_map(|&b| exp.samples[b as usize].raw().to_vec())
            .collect();
        let buffer = ExemplarSet::new("buffer", rows, spec.dim).unwrap();
        let (mut targets, mut contexts) = (0, 0);
        for image in 0..images as usize {
            let obs = exp.observe(&live, image, false).unwrap();
            let job = Job {
                image,
                classes: vec![&exp.target, &buffer],
            };
            let whole = &engine.score(&site.store, &[job], &cfg.params).unwrap()[0];
            assert_eq!(obs.blocks, whole.block_counts, "image {image}");
            assert_eq!(obs.target, whole.counts[0], "image {image}");
            targets += whole.counts[0];
            contexts += whole.counts[1];
        }
        assert!(
            targets > 0 && contexts > 0,
            "{targets} target, {contexts} context"
        );
    }
}
