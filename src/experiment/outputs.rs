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

/// Whether a run writes `name` directly in its output folder: `curves.csv`, `summary.json`,
/// the figures, and demo's rendered site.
pub fn is_run_output(name: &str) -> bool {
    ["curves.csv", "summary.json", "fixed_vs_running.png"].contains(&name)
        || ["reward_", "heatmap_", "scatter_"]
            .iter()
            .any(|p| name.starts_with(p) && name.ends_with(".png"))
}

/// Opens the output folder `dir` (given as `flag`) of a run before any work: refused if it
/// is not a folder, is or holds one of `inputs`, or cannot be written; and, since the run
/// replaces it whole, if it holds anything but a run's outputs (`is_run_output`) and the
/// names in `also`. Then locked, with a killed run's leftovers recovered, and staged.
pub fn begin_folder(
    flag: &str,
    dir: &Path,
    inputs: &[&Path],
    also: &[&str],
    notice: &mut dyn FnMut(String),
) -> Result<StagedFolder> {
    crate::util::paths::check_folder_output(flag, dir, inputs)?;
    if let Ok(entries) = std::fs::read_dir(dir) {
        let mut foreign: Vec<String> = entries
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| !is_run_output(n) && !also.contains(&n.as_str()))
            .collect();
        foreign.sort();
        if let Some(first) = foreign.first() {
            return Err(Error::config(
                flag,
                dir.display(),
                format!(
                    "holds {first}, which no run writes; a run replaces its folder whole, so \
                     name a new folder or one a run wrote"
                ),
            ));
        }
    }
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
