//! The survey simulation: for one site and species, simulate the operator's clicks, build
//! the context buffer, precompute what does not depend on the trajectory, and run every
//! greedy trial of every policy in lockstep, one engine call per step for all trials whose
//! running buffer needs a fresh score. Rewards are the ground-truth target area of each
//! first-visited cell.

pub mod curves;
pub mod seeds;

use crate::score::{ExemplarSet, Job, ScoreEngine, ScoreParams};
use crate::site::{Cell, Site};
use crate::survey::clicks::{simulate_clicks, ClickParams, Clicks};
use crate::survey::context::{sample_non_target, ContextBuffer, ContextMode, ContextParams};
use crate::survey::policy::{greedy_step, lawnmower, Signal, SignalWeights, StuckRule};
use crate::survey::segmentation::{HeadParams, SubstrateHead};
use crate::{Error, Result};
use curves::{RewardCurve, TIME_POINTS};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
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
        self.context.validate()
    }
}

/// Counters of one species' run, reported in `summary.json`.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RunStats {
    /// Engine calls made while stepping running trials.
    pub engine_calls: u64,
    /// Images scored in those calls.
    pub jobs: u64,
    /// Observations answered from a trial's cache (same image, unchanged buffer).
    pub cache_hits: u64,
    /// Patches re-decided in f64 near a threshold or a tie, over all calls.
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
    pub curves: Vec<RewardCurve>,
    pub stats: RunStats,
}

/// The per-image decisions a planner reads: classes (to sample context) and sub-block counts.
#[derive(Debug)]
struct Observation {
    class: Vec<u8>,
    /// `[9, 2]`: target and context per sub-block.
    blocks: Vec<u32>,
    target: u32,
}

impl Observation {
    fn from(score: crate::score::ImageScore) -> Self {
        Self {
            target: score.counts[0],
            class: score.class,
            blocks: score.block_counts,
        }
    }
}

/// Target exemplars and the initial context buffer of one species.
pub struct Seeding {
    pub clicks: Clicks,
    pub target: ExemplarSet,
    pub initial: ContextBuffer,
}

/// Simulates the clicks and fills the initial buffer with K non-target patches of the
/// target image (classified with the target exemplars alone, Eq. 9–10).
pub fn seed_species(
    site: &Site,
    species: usize,
    engine: &dyn ScoreEngine,
    cfg: &SimConfig,
    rng: &mut ChaCha8Rng,
) -> Result<Seeding> {
    let clicks = simulate_clicks(site, species, &cfg.clicks, rng)?;
    let store = &site.store;
    let target = ExemplarSet::from_rows(
        "target exemplars",
        clicks.patches.iter().map(|&p| store.patch(clicks.image, p)),
        store.dim(),
    )?;
    let params = ScoreParams {
        sigma: vec![cfg.params.sigma[0]],
        ..cfg.params.clone()
    };
    let scored = engine.score(
        store,
        &[Job {
            image: clicks.image,
            classes: vec![&target],
        }],
        &params,
    )?;
    let picks = sample_non_target(&scored[0].class, 1, cfg.context.k, rng);
    let mut initial = ContextBuffer::new(cfg.context.capacity, store.dim());
    initial.push(picks.iter().map(|&p| store.patch(clicks.image, p)))?;
    Ok(Seeding {
        clicks,
        target,
        initial,
    })
}

/// One greedy trial's state.
struct Trial {
    policy: usize,
    rng: ChaCha8Rng,
    pos: Cell,
    visited: Vec<bool>,
    /// Cumulative reward after n visits, n = 0..=cells.
    cum: Vec<f64>,
    buffer: Option<ContextBuffer>,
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
    let store = &site.store;
    let grid = &site.grid;
    let cells = grid.cells();
    let key = seeds::Key::new(cfg.seed, &site.name, &site.species[species]);
    let mut rng = key.rng("seeding", 0);
    let seeding = seed_species(site, species, engine, cfg, &mut rng)?;
    let target = &seeding.target;
    let mut stats = RunStats::default();

    // Trajectory-independent: every image scored against the target and the fixed buffer.
    let needs_fixed = cfg
        .policies
        .iter()
        .any(|p| p.signal.uses_context() && p.context == Some(ContextMode::Fixed));
    let fixed: Vec<Arc<Observation>> = if needs_fixed {
        let jobs: Vec<Job> = (0..store.images())
            .map(|image| Job {
                image,
                classes: vec![target, seeding.initial.exemplars()],
            })
            .collect();
        let scored = engine.score(store, &jobs, &cfg.params)?;
        stats.redecided += scored.iter().map(|s| s.redecided as u64).sum::<u64>();
        scored
            .into_iter()
            .map(|s| Arc::new(Observation::from(s)))
            .collect()
    } else {
        Vec::new()
    };

    let mut curves = vec![lawnmower_curve(site, species, total)];
    let starts: Vec<Cell> = (0..cfg.trials)
        .map(|k| grid.cell(key.rng("start", k as u64).random_range(0..cells)))
        .collect();
    let mut trials: Vec<Trial> = Vec::new();
    for (pi, policy) in cfg.policies.iter().enumerate() {
        for (k, &start) in starts.iter().enumerate() {
            trials.push(Trial {
                policy: pi,
                rng: key.rng(
                    &format!("{}/{}", policy.signal.name(), policy.context_name()),
                    k as u64,
                ),
                pos: start,
                visited: vec![false; cells],
                cum: Vec::with_capacity(cells + 1),
                buffer: (policy.context == Some(ContextMode::Running))
                    .then(|| seeding.initial.clone()),
                cache: vec![None; store.images()],
            });
        }
    }
    for trial in &mut trials {
        trial.cum.push(0.0);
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
        score_running(site, target, engine, cfg, &mut trials, &mut stats)?;
        for trial in &mut trials {
            let policy = cfg.policies[trial.policy];
            let image = site.candidate[grid.index(trial.pos)];
            let obs: Option<Arc<Observation>> = match policy.context {
                Some(ContextMode::Running) => trial.cache[image].as_ref().map(|(_, o)| o.clone()),
                Some(ContextMode::Fixed) => Some(fixed[image].clone()),
                None => None,
            };
            if let (Some(buffer), Some(obs)) = (trial.buffer.as_mut(), obs.as_ref()) {
                if obs.target >= cfg.context.tau {
                    let picks = sample_non_target(&obs.class, 1, cfg.context.k, &mut trial.rng);
                    buffer.push(picks.iter().map(|&p| store.patch(image, p)))?;
                    stats.pushes += 1;
                }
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
    Ok(SpeciesRun {
        site: site.name.clone(),
        species: site.species[species].clone(),
        clicks: seeding.clicks,
        curves,
        stats,
    })
}

/// Scores, in one engine call, the current image of every running trial whose cache lacks
/// it for the buffer's current version.
fn score_running(
    site: &Site,
    target: &ExemplarSet,
    engine: &dyn ScoreEngine,
    cfg: &SimConfig,
    trials: &mut [Trial],
    stats: &mut RunStats,
) -> Result<()> {
    let mut owners = Vec::new();
    let mut jobs = Vec::new();
    for (k, trial) in trials.iter().enumerate() {
        let Some(buffer) = trial.buffer.as_ref() else {
            continue;
        };
        let image = site.candidate[site.grid.index(trial.pos)];
        match &trial.cache[image] {
            Some((v, _)) if *v == buffer.version() => stats.cache_hits += 1,
            _ => {
                owners.push((k, image, buffer.version()));
                jobs.push(Job {
                    image,
                    classes: vec![target, buffer.exemplars()],
                });
            }
        }
    }
    if jobs.is_empty() {
        return Ok(());
    }
    let scored = engine.score(&site.store, &jobs, &cfg.params)?;
    drop(jobs);
    stats.engine_calls += 1;
    stats.jobs += scored.len() as u64;
    for ((k, image, version), s) in owners.into_iter().zip(scored) {
        stats.redecided += s.redecided as u64;
        trials[k].cache[image] = Some((version, Arc::new(Observation::from(s))));
    }
    Ok(())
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
