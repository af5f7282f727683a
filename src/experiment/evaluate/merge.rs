//! The merge: every complete unit of the recorded experiment into `results.csv` (sorted, so
//! byte-identical whatever the sharding or finish order), `summary.json`, the figures and
//! `report.md`, saying which units are missing. The report's files are written into a
//! hidden folder and published as one set, so a kill leaves the old report or the new one.

use super::state;
use super::{findings, units};
use crate::experiment::spec::Planners;
use crate::report::record::{Unit, UnitRecord};
use crate::sim::curves::TIME_POINTS;
use crate::util::atomic::write_atomic;
use crate::util::choice::Choice;
use crate::{Error, Result};
use std::path::Path;

/// The original columns of `results.csv`. The file grows only at its end: later columns
/// follow these, are always present, and are empty where they do not apply.
pub const HEADER: &str =
    "site,species,init,sigma_target,sigma_context,tau,k,capacity,policy,context,time_pct,mean_pct,std_pct,trials";

/// Every column of `results.csv`, in order: [`HEADER`], the planners' parameters, then the
/// unit's candidate rule.
pub fn columns() -> Vec<&'static str> {
    let mut all: Vec<&str> = HEADER.split(',').collect();
    all.extend(Planners::COLUMNS);
    all.push("candidates");
    all
}

/// Sorts records into the order of `results.csv`.
pub fn sort_records(records: &mut [UnitRecord]) {
    records.sort_by(|a, b| a.unit.cmp_key(&b.unit));
}

/// `results.csv` of `records`: 101 rows per curve, units in [`Unit::cmp_key`] order and
/// curves by (policy, context).
pub fn results_csv(records: &[UnitRecord], planners: &Planners) -> String {
    let mut sorted = records.to_vec();
    sort_records(&mut sorted);
    use crate::report::csv::{finish, record, writer};
    let mut w = writer(64 + sorted.len() * TIME_POINTS * 96);
    record(&mut w, &columns());
    for r in &sorted {
        let u = &r.unit;
        let mut curves = r.curves.clone();
        curves.sort_by(|a, b| (&a.policy, &a.context).cmp(&(&b.policy, &b.context)));
        for c in &curves {
            let planner = crate::survey::policy::PolicyId::from_columns(&c.policy, &c.context)
                .map_or("", |id| id.planner);
            let mut params = planners.row(planner).to_vec();
            params.push(u.candidates.choice_name().to_string());
            for t in 0..TIME_POINTS.min(c.mean_pct.len()) {
                let fields = [
                    u.site.clone(),
                    u.species.clone(),
                    u.init.to_string(),
                    u.sigma_target.to_string(),
                    u.sigma_context.to_string(),
                    u.tau.to_string(),
                    u.k.to_string(),
                    u.capacity.to_string(),
                    c.policy.to_string(),
                    c.context.to_string(),
                    t.to_string(),
                    format!("{:.4}", c.mean_pct[t]),
                    format!("{:.4}", c.std_pct[t]),
                    c.trials.to_string(),
                ];
                let row: Vec<&str> = fields.iter().chain(&params).map(String::as_str).collect();
                record(&mut w, &row);
            }
        }
    }
    finish(w)
}

/// What a report found.
#[derive(Debug, Clone)]
pub struct ReportOutcome {
    pub complete: usize,
    pub missing: Vec<String>,
}

/// Merges the complete units of the experiment recorded in `out` and writes the report.
/// Call it holding the folder's lock alone ([`state::lock_out`] with no shard).
pub fn report(out: &Path) -> Result<ReportOutcome> {
    let spec = state::recorded_experiment(out)?;
    let all: Vec<Unit> = units::enumerate(&spec)?;
    let mut records = Vec::new();
    let mut missing = Vec::new();
    for u in &all {
        if state::is_complete(out, u) {
            records.push(state::read_unit(out, u)?);
        } else {
            missing.push(u.id());
        }
    }
    sort_records(&mut records);
    let staged = out.join(format!(
        ".{}-{}-{}",
        state::REPORT_SET,
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos())
    ));
    std::fs::create_dir(&staged).map_err(|e| Error::io("create directory", &staged, e))?;
    let written = write_report(&spec, &records, &missing, &staged);
    let published = written.and_then(|()| {
        let mut names: Vec<String> = std::fs::read_dir(&staged)
            .map_err(|e| Error::io("list", &staged, e))?
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| !n.starts_with('.'))
            .collect();
        names.sort();
        crate::util::folder::publish_set(out, state::REPORT_SET, &staged, &names)
    });
    if let Err(e) = published {
        let _ = std::fs::remove_dir_all(&staged);
        return Err(e);
    }
    Ok(ReportOutcome {
        complete: records.len(),
        missing,
    })
}

/// Writes the report's files into `dir`.
fn write_report(
    spec: &crate::experiment::spec::ExperimentSpec,
    records: &[UnitRecord],
    missing: &[String],
    out: &Path,
) -> Result<()> {
    write_atomic(
        &out.join("results.csv"),
        results_csv(records, &spec.planners).as_bytes(),
    )?;
    let figures = crate::report::grid::write_evaluation_figures(out, records)?;
    let found = findings::check(records);
    let summary = crate::experiment::summary::merged(spec, records, missing, &found);
    write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&summary)
            .expect("JSON of plain values")
            .as_bytes(),
    )?;
    let md = findings::report_md(spec, records, missing, &found, &figures);
    write_atomic(&out.join("report.md"), md.as_bytes())
}
