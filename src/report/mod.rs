//! Reports turn reward curves into things people read and other tools load: a long-format
//! CSV, an aligned plain-text table for the terminal, and a PNG figure in the style of the
//! paper's reward plot. Every file is written through [`write_atomic`], so an interrupted run
//! never leaves a half-written report where a finished one used to be.

pub mod csv;
pub mod grid;
pub mod heatmap;
pub mod plot;
pub mod record;
pub mod table;

use std::path::Path;

use crate::util::atomic::write_atomic;

/// Writes one run's figures into `dir`: `reward_<site>_<species>.png` (one panel of
/// [`grid::write_reward_grid`], drawn as `evaluate` draws it), and the heatmap and scatter
/// of [`heatmap::write_cell_figures`]. Returns the scatter's fit.
pub fn write_run_figures(
    dir: &Path,
    run: &crate::sim::SpeciesRun,
    thumbnail: Option<&image::RgbImage>,
) -> crate::Result<Option<heatmap::Fit>> {
    let path = dir.join(format!("reward_{}_{}.png", run.site, run.species));
    let panel = grid::RunCurves {
        title: run_title(run),
        curves: run.curves.clone(),
    };
    grid::write_reward_grid(&path, std::slice::from_ref(&panel), 1)?;
    heatmap::write_cell_figures(dir, run, thumbnail)
}

/// The title of a run's figures.
pub fn run_title(run: &crate::sim::SpeciesRun) -> String {
    format!("{} site: {}", run.site, run.species)
}
