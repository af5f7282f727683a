//! One site directory and one species (`reefscout simulate`): the site's store supplies each
//! camera's patches, its label raster the ground truth, and the outputs match the demo's.

use super::clicks::read_clicks;
use super::outputs::{begin_folder, write_run_outputs};
use super::source::{load_site, LoadedSite};
use super::summary::{SiteSummary, SourceSummary, StoreSummary, Summary};
use crate::score::{ScoreEngine, ScoreParams};
use crate::sim::{hard_substrate_blocks, run_species, SimConfig, SpeciesRun};
use crate::util::atomic::write_atomic;
use crate::util::folder::StagedFolder;
use crate::Result;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A validated `simulate`.
#[derive(Debug, Clone)]
pub struct SimulateConfig {
    pub site: PathBuf,
    pub species: String,
    pub sim: SimConfig,
    /// The operator's clicks file; `None` simulates clicks from ground truth.
    pub exemplars: Option<PathBuf>,
    pub out: PathBuf,
    /// Where to write every trial's path as CSV.
    pub trajectories: Option<PathBuf>,
}

/// A loaded site with its species index, clicks resolved and epsilon set for its store.
pub struct Prepared {
    pub loaded: LoadedSite,
    pub species: usize,
    pub sim: SimConfig,
}

/// Loads the site and resolves the species and the clicks file, before any work.
pub fn prepare(cfg: &SimulateConfig) -> Result<Prepared> {
    let loaded = load_site(&cfg.site)?;
    let (dir, store) = (&loaded.dir, &loaded.store);
    let species = dir.species_index(&cfg.species)?;
    let mut sim = cfg.sim.clone();
    crate::sim::budget::check_trials_fit(
        &format!("--trials {} on site {}", sim.trials, loaded.site.name),
        &loaded.site.grid,
        &sim.policies,
        sim.trials,
    )?;
    sim.epsilon = ScoreParams::epsilon_for_dim(loaded.site.store.dim());
    if let Some(path) = &cfg.exemplars {
        let meta = store.meta();
        sim.given_clicks = Some(read_clicks(
            path,
            dir,
            meta.job.size as u32,
            meta.job.patch_size as u32,
        )?);
    }
    Ok(Prepared {
        loaded,
        species,
        sim,
    })
}

/// Every file `simulate` reads: the site's manifest, cameras, labels, images, thumbnail and
/// store, and the clicks file.
pub fn inputs<'a>(cfg: &'a SimulateConfig, prepared: &'a Prepared) -> Vec<&'a Path> {
    let dir = &prepared.loaded.dir;
    let mut v: Vec<&Path> = vec![
        &dir.manifest_path,
        &dir.cameras_path,
        &dir.labels.path,
        &dir.image_dir,
        &dir.store_path,
    ];
    v.extend(dir.thumbnail.as_deref());
    v.extend(cfg.exemplars.as_deref());
    v
}

/// Checks the outputs against the inputs and takes the output folder (see
/// [`begin_folder`]), before any work: `--out` and `--trajectories`.
pub fn begin_outputs(
    cfg: &SimulateConfig,
    prepared: &Prepared,
    notice: &mut dyn FnMut(String),
) -> Result<StagedFolder> {
    let inputs = inputs(cfg, prepared);
    if let Some(path) = &cfg.trajectories {
        use crate::util::paths::{check_file_output, check_file_target, resolve};
        // Inside the output folder it is written with the folder, which the run creates.
        if resolve(path).starts_with(resolve(&cfg.out)) {
            check_file_target("--trajectories", path, &inputs)?;
        } else {
            check_file_output("--trajectories", path, &inputs)?;
        }
    }
    // The trajectories file where it lies directly in the folder (a previous run's).
    let own: Vec<String> = cfg
        .trajectories
        .iter()
        .filter(|t| {
            use crate::util::paths::resolve;
            resolve(t).parent() == Some(resolve(&cfg.out).as_path())
        })
        .filter_map(|t| t.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    let also: Vec<&str> = own.iter().map(String::as_str).collect();
    begin_folder("--out", &cfg.out, &inputs, &also, notice)
}

/// Runs every policy of `prepared` for its species.
pub fn run(
    prepared: &Prepared,
    engine: &dyn ScoreEngine,
    progress: &dyn Fn(u64),
) -> Result<SpeciesRun> {
    let site = &prepared.loaded.site;
    let hard = hard_substrate_blocks(site, &prepared.sim)?;
    run_species(
        site,
        prepared.species,
        &hard,
        engine,
        &prepared.sim,
        progress,
    )
}

/// Writes `curves.csv`, the figures and `summary.json` (last) into `folder`, and the
/// trajectories file where one was asked for (into the folder if it lies there), then
/// swaps the folder into place.
pub fn write_outputs(
    cfg: &SimulateConfig,
    prepared: &Prepared,
    run: &SpeciesRun,
    engine: &str,
    started: Instant,
    folder: StagedFolder,
) -> Result<()> {
    if let Some(path) = &cfg.trajectories {
        let path = folder.place(path);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| crate::Error::io("create directory", parent, e))?;
        }
        write_atomic(
            &path,
            crate::report::csv::trajectories_csv(&run.paths).as_bytes(),
        )?;
    }
    let site = &prepared.loaded.site;
    let dir = &prepared.loaded.dir;
    let meta = prepared.loaded.store.meta();
    let source = SourceSummary::Directory {
        site: SiteSummary {
            dir: cfg.site.display().to_string(),
            name: site.name.clone(),
            rows: site.grid.rows,
            cols: site.grid.cols,
            images: site.store.images(),
        },
        store: StoreSummary {
            path: dir.store_path.display().to_string(),
            model: meta.job.model.clone(),
            model_sha256: meta.job.model_sha256.clone(),
            size: meta.job.size,
            patches_per_image: meta.patches(),
            dim: meta.dim,
        },
        exemplars: cfg.exemplars.as_ref().map(|p| p.display().to_string()),
    };
    let runs = std::slice::from_ref(run);
    // The grids first: `summary.json`, written last by `write_run_outputs`, marks the end.
    crate::report::grid::write_run_grids(folder.path(), runs)?;
    write_run_outputs(
        folder.path(),
        runs,
        |_| prepared.loaded.thumbnail.as_ref(),
        |fits| {
            Summary::new(
                &prepared.sim,
                engine.to_string(),
                started.elapsed().as_secs_f64(),
                source,
                runs,
                fits,
            )
        },
    )?;
    folder.commit()
}
