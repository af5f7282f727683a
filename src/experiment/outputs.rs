//! The outputs of a run of surveys, in one place for every command: `curves.csv`, each site
//! and species' figures, then `summary.json` last, so its presence marks a complete run.

use super::summary::Summary;
use crate::report::{self, heatmap::Fit};
use crate::sim::SpeciesRun;
use crate::util::atomic::write_atomic;
use crate::{Error, Result};
use std::path::Path;

/// Writes `curves.csv` and the figures of `runs` into `dir` (created if missing), then
/// `summary.json` as `summarise` builds it from the figures' fits. `thumbnail` gives a
/// run's orthomosaic thumbnail for its heatmap, where its site has one.
pub fn write_run_outputs<'a>(
    dir: &Path,
    runs: &[SpeciesRun],
    thumbnail: impl Fn(&SpeciesRun) -> Option<&'a image::RgbImage>,
    summarise: impl FnOnce(&[Option<Fit>]) -> Summary,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io("create directory", dir, e))?;
    let curves: Vec<_> = runs.iter().flat_map(|r| r.curves.iter().cloned()).collect();
    write_atomic(
        &dir.join("curves.csv"),
        report::csv::curves_csv(&curves).as_bytes(),
    )?;
    let mut fits = Vec::with_capacity(runs.len());
    for run in runs {
        fits.push(report::write_run_figures(dir, run, thumbnail(run))?);
    }
    let json = serde_json::to_string_pretty(&summarise(&fits)).expect("JSON of plain values");
    write_atomic(&dir.join("summary.json"), json.as_bytes())
}
