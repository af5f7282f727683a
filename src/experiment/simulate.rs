//! One site directory and one species (`reefscout simulate`): the site's store supplies each
//! camera's patches, its label raster the ground truth, and the outputs match the demo's.

use super::clicks::read_clicks;
use super::evaluate::run_unit;
use super::outputs::{begin_folder, write_run_outputs};
use super::runner::{FlatRun, SiteRun};
use super::source::{load_site, LoadedSite, LoadedSource};
use super::spec::{ExperimentSpec, PolicySet, SiteSource, SiteSpec, Sweep};
use super::summary::Summary;
use crate::report::record::Unit;
use crate::score::ScoreEngine;
use crate::sim::SimConfig;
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

/// A loaded site with its species index and the clicks file read.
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

/// The run as a one-site, one-species experiment: the site directory, the species, the
/// clicks file as its one initial image, and the flags as a sweep of one point.
pub fn spec(cfg: &SimulateConfig, prepared: &Prepared) -> ExperimentSpec {
    let sim = &prepared.sim;
    let species = cfg.species.clone();
    let mut clicks = std::collections::BTreeMap::new();
    if let Some(path) = &cfg.exemplars {
        clicks.insert(species.clone(), vec![path.clone()]);
    }
    ExperimentSpec {
        name: "simulate".to_string(),
        seed: sim.seed,
        trials: sim.trials,
        backend: Default::default(),
        stuck: sim.survey.stuck,
        policies: PolicySet::Listed {
            written: sim.policies.iter().map(|p| p.id.to_string()).collect(),
            policies: sim.policies.clone(),
        },
        initial_images: 1,
        initial_image_policies: None,
        sites: vec![SiteSpec {
            name: prepared.loaded.site.name.clone(),
            source: SiteSource::Dir {
                dir: cfg.site.clone(),
            },
            species: Some(vec![species]),
            clicks,
            initial_cols: None,
            sigma_target: None,
            sigma_context: None,
            line: 0,
            species_lines: Vec::new(),
        }],
        sweep: Sweep {
            sigma_target: vec![sim.thresholds.decimal_f64()[0]],
            sigma_context: vec![sim.thresholds.decimal_f64()[1]],
            tau: vec![sim.survey.context.tau()],
            k: vec![sim.survey.context.k()],
            capacity: vec![sim.survey.context.capacity()],
            candidates: vec![sim.candidates],
        },
        planners: Default::default(),
        path: cfg.site.join(crate::site::manifest::SITE_TOML),
        cache_bytes: sim.cache_bytes,
    }
}

/// Runs every policy of `prepared` for its species: its one unit, through the runner's
/// unit path, on the site already loaded. Returns the spec it ran and the flat run.
pub fn run(
    cfg: &SimulateConfig,
    prepared: Prepared,
    engine: &dyn ScoreEngine,
    progress: &dyn Fn(u64),
) -> Result<(ExperimentSpec, FlatRun)> {
    let start = Instant::now();
    let spec = spec(cfg, &prepared);
    let src = LoadedSource::from_dir(prepared.loaded, spec.seed)?;
    let site_spec = &spec.sites[0];
    let unit = Unit {
        site: site_spec.name.clone(),
        species: cfg.species.clone(),
        init: 0,
        sigma_target: spec.sweep.sigma_target[0],
        sigma_context: spec.sweep.sigma_context[0],
        tau: spec.sweep.tau[0],
        k: spec.sweep.k[0],
        capacity: spec.sweep.capacity[0],
        candidates: spec.sweep.candidates[0],
    };
    // The clicks file was read when the run was prepared; without one, the unit's draw.
    crate::sim::rewarded_area(&src.site, prepared.species)?;
    let clicks = match prepared.sim.given_clicks {
        Some(clicks) => clicks,
        None => run_unit::initial_clicks(&spec, &src, site_spec, prepared.species, 0)?,
    };
    let run = run_unit::run_unit(&spec, &src, &unit, clicks, engine, progress)?;
    let mut info = src.info;
    if let Some(map) = info.as_object_mut() {
        map.insert(
            "exemplars".into(),
            cfg.exemplars
                .as_ref()
                .map(|p| p.display().to_string())
                .into(),
        );
    }
    let flat = FlatRun {
        runs: vec![run],
        sites: vec![SiteRun {
            name: site_spec.name.clone(),
            sigma: [spec.sweep.sigma_target[0], spec.sweep.sigma_context[0]],
            info,
            files: src.files,
        }],
        wall_s: start.elapsed().as_secs_f64(),
        engine: engine.describe(),
    };
    Ok((spec, flat))
}

/// Writes `curves.csv`, the figures and `summary.json` (last) into `folder`, and the
/// trajectories file where one was asked for (into the folder if it lies there), then
/// swaps the folder into place.
pub fn write_outputs(
    cfg: &SimulateConfig,
    spec: &ExperimentSpec,
    flat: &FlatRun,
    folder: StagedFolder,
) -> Result<()> {
    if let Some(path) = &cfg.trajectories {
        let path = folder.place(path);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| crate::Error::io("create directory", parent, e))?;
        }
        let paths: Vec<_> = flat
            .runs
            .iter()
            .flat_map(|r| r.paths.iter().cloned())
            .collect();
        write_atomic(
            &path,
            crate::report::csv::trajectories_csv(&paths).as_bytes(),
        )?;
    }
    // The grids first: `summary.json`, written last by `write_run_outputs`, marks the end.
    crate::report::grid::write_run_grids(folder.path(), &flat.runs)?;
    write_run_outputs(
        folder.path(),
        &flat.runs,
        |run| flat.thumbnail(run),
        |fits| Summary::new(spec, flat, fits),
    )?;
    folder.commit()
}
