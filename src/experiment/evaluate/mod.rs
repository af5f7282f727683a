//! `reefscout evaluate`: the paper's whole evaluation from one experiment file. The file is
//! expanded into units (site × species × initial image × sweep point); each run does the
//! units of its shard that are not complete in the output folder, writing each atomically;
//! the report merges whatever is complete into `results.csv`, `summary.json`, the figures
//! and `report.md`. Sharding, resuming and Slurm arrays all rest on those two facts: a
//! unit's folder appears whole or not at all, and the merge sorts.

pub mod findings;
pub mod merge;
pub mod run_unit;
pub mod session;
pub mod shard;
pub mod slurm;
pub mod state;
pub mod units;

use crate::experiment::spec::ExperimentSpec;
use crate::report::record::{Unit, UnitRecord};
use crate::score::ScoreEngine;
use crate::Result;
use shard::Shard;
use std::path::Path;
use std::time::Instant;

/// What one `evaluate` run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunOutcome {
    /// Units this run computed.
    pub computed: usize,
    /// Units of its share that were already complete.
    pub skipped: usize,
    /// Units in its share.
    pub share: usize,
}

/// Runs this shard's incomplete units of `spec` into `out` (`None`: the whole experiment,
/// as a run holding the folder alone). `progress(unit_done, steps)` is called as trials
/// advance.
pub fn run(
    spec: &ExperimentSpec,
    text: &str,
    out: &Path,
    shard: Option<Shard>,
    engine: &dyn ScoreEngine,
    progress: &dyn Fn(Progress),
) -> Result<RunOutcome> {
    state::prepare_out(out, spec, text)?;
    let units = units::enumerate(spec)?;
    let share = shard.unwrap_or(Shard::new(0, 1)?).select(&units);
    let pending: Vec<&Unit> = share
        .iter()
        .filter(|u| !state::is_complete(out, u))
        .collect();
    let mut outcome = RunOutcome {
        share: share.len(),
        skipped: share.len() - pending.len(),
        ..Default::default()
    };
    // One site in memory at a time: group the pending units by site, in file order.
    for site_spec in &spec.sites {
        let mine: Vec<&&Unit> = pending
            .iter()
            .filter(|u| u.site == site_spec.name)
            .collect();
        if mine.is_empty() {
            continue;
        }
        progress(Progress::Loading(site_spec.name.clone()));
        let src = run_unit::load_source(spec, site_spec)?;
        for w in &src.warnings {
            progress(Progress::Warning(w.clone()));
        }
        // Every pending unit of the site has its reward area and initial clicks before any
        // of them runs, so a species with nothing to reward or click is refused before the
        // site's work begins.
        let clicks = mine
            .iter()
            .map(|unit| run_unit::unit_clicks(spec, &src, site_spec, unit))
            .collect::<Result<Vec<_>>>()?;
        for (unit, clicks) in mine.into_iter().zip(clicks) {
            progress(Progress::Unit(unit.id()));
            let start = Instant::now();
            let run = run_unit::run_unit(spec, &src, unit, clicks, engine, &|n| {
                progress(Progress::Steps(n))
            })?;
            let record = UnitRecord::new(
                unit,
                &run,
                start.elapsed().as_secs_f64(),
                engine.describe(),
                src.info.clone(),
            );
            let csv = merge::results_csv(std::slice::from_ref(&record), &spec.planners);
            state::write_unit(out, shard, &record, &csv)?;
            outcome.computed += 1;
            progress(Progress::UnitDone);
        }
    }
    Ok(outcome)
}

/// `evaluate report DIR`: takes the folder's lock alone, then merges (see [`merge::report`]).
pub fn report(out: &Path, notice: &mut dyn FnMut(String)) -> Result<merge::ReportOutcome> {
    // A folder that is not there has no record to merge: say so without creating it.
    let _locks = if out.is_dir() {
        Some(state::lock_out(out, None, notice)?)
    } else {
        None
    };
    merge::report(out)
}

/// Progress events of [`run`].
#[derive(Debug, Clone)]
pub enum Progress {
    Loading(String),
    /// A warning about the site just loaded; the run goes on.
    Warning(String),
    Unit(String),
    /// Trial steps advanced (one per time step of all the unit's trials).
    Steps(u64),
    UnitDone,
}

/// Steps a unit takes: one per cell of its site's grid (the progress unit of the simulator).
pub fn unit_steps(spec: &ExperimentSpec, unit: &Unit) -> u64 {
    spec.sites
        .iter()
        .find(|s| s.name == unit.site)
        .and_then(|s| s.source.cells().ok())
        .map(|cells| cells as u64)
        .unwrap_or(0)
}

/// One line of `--plan`: a unit, its work and whether it is done.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PlanEntry {
    pub id: String,
    #[serde(flatten)]
    pub unit: Unit,
    /// Greedy trials the unit runs (trials × greedy policies), and the lawnmower.
    pub trials: usize,
    pub done: bool,
}

/// The plan: every unit with its work and state in `out`.
pub fn plan(spec: &ExperimentSpec, out: &Path) -> Result<Vec<PlanEntry>> {
    units::enumerate(spec)?
        .into_iter()
        .map(|u| {
            Ok(PlanEntry {
                id: u.id(),
                done: state::is_complete(out, &u),
                trials: spec.trials * spec.policies_for(u.init).len(),
                unit: u,
            })
        })
        .collect()
}
