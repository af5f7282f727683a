//! The merge: every complete unit of the recorded experiment into `results.csv` (sorted, so
//! byte-identical whatever the sharding or finish order), `summary.json`, the figures and
//! `report.md`, saying which units are missing. The report's files are written into a
//! hidden folder and published as one set, so a kill leaves the old report or the new one.

use super::state::{self, UnitRecord};
use super::units::Unit;
use super::{findings, units};
use crate::sim::curves::TIME_POINTS;
use crate::util::atomic::write_atomic;
use crate::{Error, Result};
use std::path::Path;

/// The header of `results.csv`, without the newline.
pub const HEADER: &str =
    "site,species,init,sigma_target,sigma_context,tau,k,capacity,policy,context,time_pct,mean_pct,std_pct,trials";

/// The times the tables and `summary.json` report.
pub const TABLE_TIMES: [usize; 4] = [25, 40, 50, 100];

/// Sorts records into the order of `results.csv`.
pub fn sort_records(records: &mut [UnitRecord]) {
    records.sort_by(|a, b| a.unit.cmp_key(&b.unit));
}

/// `results.csv` of `records`: 101 rows per curve, units in [`Unit::cmp_key`] order and
/// curves by (policy, context).
pub fn results_csv(records: &[UnitRecord]) -> String {
    let mut sorted = records.to_vec();
    sort_records(&mut sorted);
    use crate::report::csv::{finish, record, writer};
    let mut w = writer(64 + sorted.len() * TIME_POINTS * 96);
    record(&mut w, &HEADER.split(',').collect::<Vec<_>>());
    for r in &sorted {
        let u = &r.unit;
        let mut curves = r.curves.clone();
        curves.sort_by(|a, b| (&a.policy, &a.context).cmp(&(&b.policy, &b.context)));
        for c in &curves {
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
                record(
                    &mut w,
                    &fields.iter().map(String::as_str).collect::<Vec<_>>(),
                );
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
    spec: &super::spec::ExperimentSpec,
    records: &[UnitRecord],
    missing: &[String],
    out: &Path,
) -> Result<()> {
    write_atomic(&out.join("results.csv"), results_csv(records).as_bytes())?;
    let figures = crate::report::grid::write_evaluation_figures(out, records)?;
    let found = findings::check(records);
    let summary = summary_json(spec, records, missing, &found);
    write_atomic(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&summary)
            .expect("JSON of plain values")
            .as_bytes(),
    )?;
    let md = findings::report_md(spec, records, missing, &found, &figures);
    write_atomic(&out.join("report.md"), md.as_bytes())
}

fn summary_json(
    spec: &super::spec::ExperimentSpec,
    records: &[UnitRecord],
    missing: &[String],
    found: &[findings::Finding],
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
        "reefscout": env!("CARGO_PKG_VERSION"),
        "experiment": spec,
        "engine": engines,
        "sites": sites,
        "complete": records.len(),
        "missing": missing,
        "wall_s_units": records.iter().map(|r| r.wall_s).sum::<f64>(),
        "stats": totals,
        "findings": found,
        "units": units,
    })
}
