//! Every `summary.json`, built here and nowhere else: the flat layout's (`demo`,
//! `simulate`: the configuration, each site's identity, and per site and species the
//! clicks, counters, monotonicity fit and each curve at the table's times) and
//! `evaluate`'s merged report. [`FORMAT`] numbers the shape; a change to either shape
//! goes through this module and raises it.

use super::runner::FlatRun;
use super::spec::ExperimentSpec;
use crate::report::heatmap::Fit;
use crate::report::record::UnitRecord;
use crate::sim::clicks::ClickParams;
use crate::sim::curves::{RewardCurve, TABLE_TIMES};
use crate::sim::{RunStats, SpeciesRun};
use crate::survey::clicks::Clicks;
use crate::survey::policy::{SignalWeights, StuckRule};
use std::collections::BTreeMap;

/// The shape of every `summary.json`: 2 since the flat and the merged summaries were built
/// by one module, with each site's σ and identity under `sites`.
pub const FORMAT: u32 = 2;

/// The flat layout's `summary.json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub format: u32,
    pub reefscout: &'static str,
    pub experiment: String,
    pub engine: String,
    pub wall_s: f64,
    pub seed: u64,
    pub trials: usize,
    pub context: BufferSummary,
    pub clicks: ClickParams,
    pub weights: SignalWeights,
    pub stuck: StuckRule,
    /// Every `[[site]]` in order: its σ and its source's identity, or why it was skipped.
    pub sites: Vec<serde_json::Value>,
    pub runs: Vec<RunSummary>,
}

/// The context buffer's K, M and τ (the first of each sweep list).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct BufferSummary {
    pub k: usize,
    pub capacity: usize,
    pub tau: u32,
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
    /// The summary of a flat run of `spec`, with the figures' fits of its runs in order.
    pub fn new(spec: &ExperimentSpec, run: &FlatRun, fits: &[Option<Fit>]) -> Self {
        let sites = run
            .sites
            .iter()
            .map(|s| {
                let mut entry = serde_json::json!({"name": s.name, "sigma": s.sigma});
                if let (Some(e), serde_json::Value::Object(info)) = (entry.as_object_mut(), &s.info)
                {
                    e.extend(info.clone());
                }
                entry
            })
            .collect();
        Self {
            format: FORMAT,
            reefscout: env!("CARGO_PKG_VERSION"),
            experiment: spec.name.clone(),
            engine: run.engine.clone(),
            wall_s: run.wall_s,
            seed: spec.seed,
            trials: spec.trials,
            context: BufferSummary {
                k: spec.sweep.k[0],
                capacity: spec.sweep.capacity[0],
                tau: spec.sweep.tau[0],
            },
            clicks: ClickParams::default(),
            weights: SignalWeights::default(),
            stuck: spec.stuck,
            sites,
            runs: run
                .runs
                .iter()
                .zip(fits.iter().copied().chain(std::iter::repeat(None)))
                .map(|(run, fit)| RunSummary::new(run, fit))
                .collect(),
        }
    }
}

/// `evaluate`'s merged `summary.json`: the recorded experiment, every complete unit and
/// what is missing, the findings and the counters summed over the units.
pub fn merged(
    spec: &ExperimentSpec,
    records: &[UnitRecord],
    missing: &[String],
    findings: &impl serde::Serialize,
) -> serde_json::Value {
    let mut totals = serde_json::Map::new();
    for r in records {
        for (k, v) in &r.stats {
            let sum = totals.get(k).and_then(|t| t.as_u64()).unwrap_or(0) + v.as_u64().unwrap_or(0);
            totals.insert(k.clone(), sum.into());
        }
    }
    let mut sites = serde_json::Map::new();
    for r in records {
        sites
            .entry(r.unit.site.clone())
            .or_insert_with(|| r.site_info.clone());
    }
    let units: Vec<serde_json::Value> = records
        .iter()
        .map(|r| {
            let curves: Vec<serde_json::Value> = r
                .curves
                .iter()
                .map(|c| {
                    let at: serde_json::Map<String, serde_json::Value> = TABLE_TIMES
                        .iter()
                        .map(|&t| {
                            (format!("t{t}"), serde_json::json!({"mean_pct": c.mean_pct[t], "std_pct": c.std_pct[t]}))
                        })
                        .collect();
                    serde_json::json!({"policy": c.policy, "context": c.context, "trials": c.trials, "at": at})
                })
                .collect();
            serde_json::json!({
                "id": r.id, "unit": r.unit, "wall_s": r.wall_s, "engine": r.engine,
                "clicks": {"image": r.clicks_image, "patches": r.clicks_patches},
                "stats": r.stats, "curves": curves,
            })
        })
        .collect();
    let engines: std::collections::BTreeSet<&str> =
        records.iter().map(|r| r.engine.as_str()).collect();
    serde_json::json!({
        "format": FORMAT,
        "reefscout": env!("CARGO_PKG_VERSION"),
        "experiment": spec.canonical_value(),
        "engine": engines,
        "sites": sites,
        "complete": records.len(),
        "missing": missing,
        "wall_s_units": records.iter().map(|r| r.wall_s).sum::<f64>(),
        "stats": totals,
        "findings": findings,
        "units": units,
    })
}
