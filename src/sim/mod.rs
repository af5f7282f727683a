//! The survey simulation: a replay environment, not a second implementation of the method.
//! For one site and species it simulates the operator's clicks from ground truth, then
//! drives one [`Survey`] per trial of every policy in lockstep, each observing the candidate
//! image of its cell through the shared [`PairCache`], and rewards each first-visited cell
//! with its ground-truth target area.

pub mod budget;
pub mod clicks;
pub mod curves;
pub mod observer;
pub mod pairs;
pub mod substrate;

use crate::score::ScoreParams;
use crate::site::{CandidateRule, Cell, Grid, Site};
use crate::survey::clicks::Clicks;
use crate::survey::context::{SampleBank, SampleId};
use crate::survey::planner::CENTRE_BLOCK;
use crate::survey::policy::{Policy, PolicyId};
use crate::survey::scorer::{Scorer, Thresholds};
use crate::survey::{Survey, SurveyParams};
use crate::util::seeds::Key;
use crate::{Error, Result};
use clicks::{simulate_clicks, ClickParams};
use curves::{RewardCurve, TIME_POINTS};
use observer::{Progress, RunObserver, RunStart, TrialInfo, TrialState, TrialStep, Trials};
use pairs::PairCache;
use rand::Rng;
use rayon::prelude::*;
use substrate::{HeadParams, SubstrateHead};

/// Everything a simulation run is configured by. Defaults follow the paper.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Master seed (default 0): the same seed gives the same trials on every backend.
    pub seed: u64,
    /// Trials per policy that starts at random (default [`SimConfig::PAPER_TRIALS`]).
    pub trials: usize,
    /// σ_target and σ_context (default [`Thresholds::PAPER`]).
    pub thresholds: Thresholds,
    /// Half-width of the f64 re-decision band (default: the f32 bound for the dimension).
    pub epsilon: f32,
    /// The context buffer, signal weights and stuck rule.
    pub survey: SurveyParams,
    pub clicks: ClickParams,
    pub head: HeadParams,
    /// The policies to run (default [`Policy::paper`], the lawnmower first).
    pub policies: Vec<Policy>,
    /// The operator's clicks for the species being run; `None` simulates them from ground
    /// truth (default).
    pub given_clicks: Option<Clicks>,
    /// Which of a cell's covering images a visit observes (default `nearest`).
    pub candidates: CandidateRule,
    /// Byte cap of the pair-score and observation caches (default [`budget::default_cache_mib`]
    /// MiB); past it entries are evicted and re-scored when needed, with the same results.
    pub cache_bytes: usize,
}

impl SimConfig {
    /// The paper's trials per randomly started policy: `simulate --trials`' default and an
    /// experiment file's.
    pub const PAPER_TRIALS: usize = 100;
    /// The master seed a run uses unless told otherwise (every command's `--seed`).
    pub const DEFAULT_SEED: u64 = 0;

    pub fn new(dim: usize) -> Self {
        Self {
            seed: Self::DEFAULT_SEED,
            trials: Self::PAPER_TRIALS,
            thresholds: Thresholds::PAPER,
            epsilon: ScoreParams::epsilon_for_dim(dim),
            survey: SurveyParams::default(),
            clicks: ClickParams::default(),
            head: HeadParams::default(),
            policies: Policy::paper(),
            given_clicks: None,
            candidates: CandidateRule::default(),
            cache_bytes: budget::default_cache_mib() << 20,
        }
    }

    pub fn validate(&self) -> Result<()> {
        if self.trials == 0 {
            return Err(Error::config("trials", 0, "must be ≥ 1"));
        }
        if self.policies.is_empty() {
            return Err(Error::config("policies", "", "name at least one policy"));
        }
        if !(self.epsilon.is_finite() && self.epsilon >= 0.0) {
            return Err(Error::config("epsilon", self.epsilon, "must be ≥ 0"));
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
    /// Cached pairs and observations dropped to stay under the cache's byte cap.
    pub evicted: u64,
}

/// One trial's path: the cell of each step, step 0 the start cell.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialPath {
    pub policy: PolicyId,
    pub trial: usize,
    pub cells: Vec<Cell>,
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
    /// Every trial's path, in policy order.
    pub paths: Vec<TrialPath>,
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
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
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

/// One trial in the lockstep loop.
struct Trial {
    info: TrialInfo,
    survey: Survey,
    /// Cumulative reward after n visits, n = 0..=cells.
    cum: Vec<f64>,
    path: Vec<Cell>,
    /// The trial's own stream for the `random` candidate rule.
    candidates: rand_chacha::ChaCha8Rng,
}

impl Trial {
    /// What the observer sees of the trial at step `step`, where it stands now.
    fn step<'r>(&'r self, index: usize, step: usize, samples: &'r SampleBank) -> TrialStep<'r> {
        TrialStep {
            index,
            step,
            cell: self.survey.position(),
            state: self.state(),
            samples,
        }
    }

    fn state(&self) -> TrialState<'_> {
        TrialState {
            info: &self.info,
            survey: &self.survey,
            path: &self.path,
            cum: &self.cum,
        }
    }
}

/// The start cell of trial `k`, the same for every policy that starts at random.
pub fn start_cell(grid: &Grid, key: &Key, k: usize) -> Cell {
    grid.cell(key.rng("start", k as u64).random_range(0..grid.cells()))
}

/// The seed key of one site and species.
pub fn species_key(seed: u64, site: &Site, species: usize) -> Key {
    Key::new(seed, &site.name, &site.species[species])
}

/// The initial sample: K non-target patches of the clicked image, classified by the target
/// alone.
pub fn initial_sample(scorer: &mut dyn Scorer, clicks: &Clicks) -> Result<SampleId> {
    scorer
        .observe(clicks.image, &[], Some(0))?
        .sample
        .ok_or_else(|| Error::input("exemplar clicks", "gave no initial context sample"))
}

/// The species' ground-truth area, which rewards are shares of; a species with none is
/// refused, since its rewards are undefined.
pub fn rewarded_area(site: &Site, species: usize) -> Result<f64> {
    let total = site.gt_total(species);
    if total <= 0.0 {
        return Err(Error::input(
            format!("site {} species {}", site.name, site.species[species]),
            "has no ground-truth area, so rewards are undefined",
        ));
    }
    Ok(total)
}

/// Runs one species at one site: every policy of `cfg`, its trials in lockstep;
/// `progress` is told of each step.
pub fn run_species(
    site: &Site,
    species: usize,
    hard_blocks: &[u32],
    engine: &dyn crate::score::ScoreEngine,
    cfg: &SimConfig,
    progress: &dyn Fn(u64),
) -> Result<SpeciesRun> {
    run_species_observed(
        site,
        species,
        hard_blocks,
        engine,
        cfg,
        &mut Progress(progress),
    )
}

/// [`run_species`] with `observer` watching the loop (see [`RunObserver`] for when each
/// hook is called).
pub fn run_species_observed(
    site: &Site,
    species: usize,
    hard_blocks: &[u32],
    engine: &dyn crate::score::ScoreEngine,
    cfg: &SimConfig,
    observer: &mut dyn RunObserver,
) -> Result<SpeciesRun> {
    cfg.validate()?;
    let total = rewarded_area(site, species)?;
    let grid = &site.grid;
    let cells = grid.cells();
    let images = site.store.images();
    let key = species_key(cfg.seed, site, species);
    let clicks = match &cfg.given_clicks {
        Some(given) => given.clone(),
        None => simulate_clicks(site, species, &cfg.clicks, &mut key.rng("clicks", 0))?,
    };
    let mut cache = PairCache::new(
        site,
        engine,
        &clicks,
        cfg.thresholds,
        cfg.epsilon,
        key,
        cfg.survey.context.k(),
        hard_blocks,
    )?;
    cache.set_cap(cfg.cache_bytes);
    let initial = initial_sample(&mut cache, &clicks)?;
    // Trajectory-independent: the initial sample against every image (the Fixed buffer).
    if cfg.policies.iter().any(|p| p.uses_classes()) {
        let all: Vec<(SampleId, u32)> = (0..images as u32).map(|i| (initial, i)).collect();
        cache.ensure_pairs(&all)?;
    }

    let starts: Vec<Cell> = (0..cfg.trials).map(|k| start_cell(grid, &key, k)).collect();
    let mut trials: Vec<Trial> = Vec::new();
    for (pi, policy) in cfg.policies.iter().enumerate() {
        let name = policy.id.stream_name();
        let runs: Vec<Cell> = match policy.planner.fixed_start(grid) {
            Some(start) => vec![start],
            None => starts.clone(),
        };
        for (k, start) in runs.into_iter().enumerate() {
            let survey = Survey::new(
                *grid,
                start,
                policy,
                cfg.survey,
                initial,
                key.rng(&name, k as u64),
            )?;
            trials.push(Trial {
                info: TrialInfo {
                    policy_index: pi,
                    policy: policy.id,
                    trial: k,
                    start,
                },
                survey,
                cum: vec![0.0],
                path: Vec::with_capacity(cells),
                candidates: key.rng(&format!("candidates/{name}"), k as u64),
            });
        }
    }

    observer.started(&RunStart {
        site,
        species,
        clicks: &clicks,
        initial,
        samples: cache.samples(),
        trials: Trials(&trials),
    });

    for t in 0..cells {
        for (index, trial) in trials.iter_mut().enumerate() {
            let here = trial.survey.position();
            let gain = if trial.survey.is_visited(here) {
                0.0
            } else {
                site.gt(grid.index(here), species)
            };
            let last = *trial.cum.last().unwrap_or(&0.0);
            trial.cum.push(last + gain);
            trial.path.push(here);
            observer.visited(&trial.step(index, t, cache.samples()), gain);
        }
        observer.progress(1);
        if t + 1 == cells {
            observer.stepped(t, Trials(&trials));
            break;
        }
        let observed: Vec<usize> = trials
            .iter_mut()
            .map(|trial| {
                let cell = grid.index(trial.survey.position());
                let nearest = site.candidate[cell];
                site.covering
                    .pick(cfg.candidates, cell, nearest, &mut trial.candidates)
            })
            .collect();
        let needs: Vec<(usize, Vec<SampleId>)> = trials
            .iter()
            .zip(&observed)
            .filter(|(trial, _)| trial.survey.uses_classes())
            .map(|(trial, &image)| (image, trial.survey.live()))
            .collect();
        cache.prefetch(&needs)?;
        let mut seen = Vec::with_capacity(trials.len());
        for ((index, trial), &image) in trials.iter_mut().enumerate().zip(&observed) {
            let s = trial.survey.record(&mut cache, image)?;
            cache.stats.pushes += s.pushed as u64;
            observer.recorded(&trial.step(index, t, cache.samples()), image, &s);
            seen.push(s);
        }
        // Each trial plans from its own state and RNG alone, so in parallel.
        trials.par_iter_mut().zip(seen).for_each(|(trial, s)| {
            trial.survey.plan(s);
        });
        observer.stepped(t, Trials(&trials));
    }

    let mut curves = Vec::with_capacity(cfg.policies.len());
    for (pi, policy) in cfg.policies.iter().enumerate() {
        let runs: Vec<&[f64]> = trials
            .iter()
            .filter(|t| t.info.policy_index == pi)
            .map(|t| t.cum.as_slice())
            .collect();
        let (mean_pct, std_pct) = summarise(&runs, total);
        curves.push(RewardCurve {
            site: site.name.clone(),
            species: site.species[species].clone(),
            policy: policy.id,
            mean_pct,
            std_pct,
            trials: runs.len(),
        });
    }
    let maps = cell_maps(site, species, &mut cache, initial, clicks.image)?;
    let paths = trials
        .into_iter()
        .map(|t| TrialPath {
            policy: t.info.policy,
            trial: t.info.trial,
            cells: t.path,
        })
        .collect();
    Ok(SpeciesRun {
        site: site.name.clone(),
        species: site.species[species].clone(),
        context_sample: cache.samples().patches(initial).1.to_vec(),
        clicks,
        curves,
        stats: cache.stats.clone(),
        maps,
        paths,
    })
}

/// The per-cell maps under the Fixed buffer: detections and detection scores of each
/// cell's candidate image's centre sub-block, beside the ground truth.
fn cell_maps(
    site: &Site,
    species: usize,
    cache: &mut PairCache,
    initial: SampleId,
    clicked: usize,
) -> Result<CellMaps> {
    let cells = site.grid.cells();
    let mut maps = CellMaps {
        rows: site.grid.rows,
        cols: site.grid.cols,
        ..CellMaps::default()
    };
    for cell in 0..cells {
        let image = site.candidate[cell];
        let obs = cache.observe(image, &[initial], None)?;
        let [target, context] = obs.blocks[CENTRE_BLOCK];
        maps.target.push(target);
        maps.context.push(context);
        maps.gt.push(site.gt(cell, species));
        let (st, sc) = cache.centre_scores(image, initial)?;
        maps.target_score.push(st);
        maps.context_score.push(sc);
    }
    maps.clicked_cell = (0..cells).find(|&c| site.candidate[c] == clicked);
    Ok(maps)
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

/// Fits the substrate head of a site and counts hard patches per sub-block of every image,
/// `[images, BLOCKS]`.
pub fn hard_substrate_blocks(site: &Site, cfg: &SimConfig) -> Result<Vec<u32>> {
    let key = Key::new(cfg.seed, &site.name, "substrate-head");
    let head = SubstrateHead::fit(site, &cfg.head, &mut key.rng("fit", 0))?;
    head.block_counts(site, crate::survey::planner::SPLIT)
}
