//! One typed `summary.json` for every command that runs surveys: the configuration, where
//! the site came from, and per site and species the clicks, counters, monotonicity fit and
//! each curve at the table's times.

use crate::report::heatmap::Fit;
use crate::sim::clicks::ClickParams;
use crate::sim::curves::{RewardCurve, TABLE_TIMES};
use crate::sim::{RunStats, SimConfig, SpeciesRun};
use crate::survey::clicks::Clicks;
use crate::survey::context::ContextParams;
use crate::survey::policy::{SignalWeights, StuckRule};
use std::collections::BTreeMap;

/// `summary.json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub reefscout: &'static str,
    pub engine: String,
    pub wall_s: f64,
    pub seed: u64,
    pub trials: usize,
    pub sigma: [f32; 2],
    pub epsilon: f32,
    pub context: ContextParams,
    pub clicks: ClickParams,
    pub weights: SignalWeights,
    pub stuck: StuckRule,
    /// What was run: the embedded default's sites, or one site directory.
    #[serde(flatten)]
    pub source: SourceSummary,
    pub runs: Vec<RunSummary>,
}

/// The source-specific part of a summary.
#[derive(Debug, Clone, serde::Serialize)]
#[serde(untagged)]
pub enum SourceSummary {
    /// The embedded default (`demo`).
    Embedded {
        dim: usize,
        sites: Vec<String>,
        grid: usize,
        patches_per_image: usize,
        /// What the rendered-imagery part did, or why it was skipped.
        imagery: serde_json::Value,
    },
    /// One site directory (`simulate`).
    Directory {
        site: SiteSummary,
        store: StoreSummary,
        exemplars: Option<String>,
    },
}

/// A site directory's identity.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SiteSummary {
    pub dir: String,
    pub name: String,
    pub rows: usize,
    pub cols: usize,
    pub images: usize,
}

/// An embedding store's identity.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StoreSummary {
    pub path: String,
    pub model: String,
    pub model_sha256: String,
    pub size: usize,
    pub patches_per_image: usize,
    pub dim: usize,
}

/// One site and species.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunSummary {
    pub site: String,
    pub species: String,
    pub clicks: Clicks,
    pub context_sample: Vec<u32>,
    pub stats: RunStats,
    pub curves: Vec<CurveSummary>,
    pub monotonicity: Option<Fit>,
}

/// One curve at the table's times.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CurveSummary {
    pub policy: String,
    pub context: &'static str,
    pub trials: usize,
    /// `t25`, `t40`, … → mean and std.
    pub at: BTreeMap<String, AtTime>,
}

/// A curve's value at one time.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct AtTime {
    pub mean_pct: f64,
    pub std_pct: f64,
}

impl CurveSummary {
    pub fn new(c: &RewardCurve) -> Self {
        let at = TABLE_TIMES
            .iter()
            .map(|&t| {
                let t = t.min(c.mean_pct.len().saturating_sub(1));
                (
                    format!("t{t}"),
                    AtTime {
                        mean_pct: c.mean_pct[t],
                        std_pct: c.std_pct[t],
                    },
                )
            })
            .collect();
        Self {
            policy: c.policy.policy_name(),
            context: c.policy.context_name(),
            trials: c.trials,
            at,
        }
    }
}

impl RunSummary {
    pub fn new(run: &SpeciesRun, fit: Option<Fit>) -> Self {
        Self {
            site: run.site.clone(),
            species: run.species.clone(),
            clicks: run.clicks.clone(),
            context_sample: run.context_sample.clone(),
            stats: run.stats.clone(),
            curves: run.curves.iter().map(CurveSummary::new).collect(),
            monotonicity: fit,
        }
    }
}

impl Summary {
    /// The configuration part of a summary of `runs` (with their fits, in order).
    pub fn new(
        cfg: &SimConfig,
        engine: String,
        wall_s: f64,
        source: SourceSummary,
        runs: &[SpeciesRun],
        fits: &[Option<Fit>],
    ) -> Self {
        Self {
            reefscout: env!("CARGO_PKG_VERSION"),
            engine,
            wall_s,
            seed: cfg.seed,
            trials: cfg.trials,
            sigma: [cfg.thresholds.target(), cfg.thresholds.context()],
            epsilon: cfg.epsilon,
            context: cfg.survey.context,
            clicks: cfg.clicks,
            weights: cfg.survey.weights,
            stuck: cfg.survey.stuck,
            source,
            runs: runs
                .iter()
                .zip(fits.iter().copied().chain(std::iter::repeat(None)))
                .map(|(run, fit)| RunSummary::new(run, fit))
                .collect(),
        }
    }
}
