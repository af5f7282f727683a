//! The outputs of a run of surveys, in one place for every command: `curves.csv`, each site
//! and species' figures, then `summary.json` last, so its presence marks a complete run.
//! `simulate` and `demo` write them into a [`StagedFolder`] that replaces the output folder
//! whole, so a kill at any moment leaves the old complete folder or the new one.

use super::summary::Summary;
use crate::report::{self, heatmap::Fit};
use crate::sim::SpeciesRun;
use crate::util::atomic::write_atomic;
use crate::util::folder::StagedFolder;
use crate::{Error, Result};
use std::path::Path;

/// Opens the output folder `dir` (given as `flag`) of a run before any work: refused if it
/// is not a folder, is or holds one of `inputs`, or cannot be written; then locked, with
/// a killed run's leftovers recovered, and staged.
pub fn begin_folder(
    flag: &str,
    dir: &Path,
    inputs: &[&Path],
    notice: &mut dyn FnMut(String),
) -> Result<StagedFolder> {
    crate::util::paths::check_folder_output(flag, dir, inputs)?;
    StagedFolder::begin(dir, notice)
}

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
