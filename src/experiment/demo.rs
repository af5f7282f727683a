//! The embedded default experiment (`reefscout demo`): `experiments/demo.toml`, built into
//! the binary, with the demo's flags applied as typed edits, run by the one runner in its
//! flat layout. Both synthetic sites, every species and policy, then the sparse site
//! rendered as imagery, embedded with the bundled descriptor model and replayed, so
//! images → embeddings → scores → decisions → rewards → reports run end to end.

use super::outputs::{begin_folder, write_run_outputs};
use super::runner::{run_flat, total_steps, Event, FlatRun};
use super::spec::{ExperimentSpec, SiteSource};
use super::summary::Summary;
use crate::score::backend::BackendChoice;
use crate::score::ScoreEngine;
use crate::site::synthetic::SiteKind;
use crate::survey::context::ContextParams;
use crate::survey::policy::StuckRule;
use crate::util::folder::StagedFolder;
use crate::Result;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};

/// The demo's experiment file, as built into the binary.
pub static DEMO_TOML: &str = include_str!("../../experiments/demo.toml");

/// The preset's own values, read from [`DEMO_TOML`] (the one place they are written).
pub fn preset() -> ExperimentSpec {
    ExperimentSpec::parse(DEMO_TOML, Path::new("experiments/demo.toml"))
        .expect("the embedded demo experiment parses")
}

/// The preset's synthetic sites, as the demo's flags default to them.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticDefaults {
    pub kinds: Vec<SiteKind>,
    pub dim: usize,
    pub grid: usize,
    pub patch_side: usize,
}

/// The preset's synthetic sites (kinds in order; the first one's geometry).
pub fn synthetic_defaults() -> SyntheticDefaults {
    let mut out = SyntheticDefaults {
        kinds: Vec::new(),
        dim: 0,
        grid: 0,
        patch_side: 0,
    };
    for site in preset().sites {
        if let SiteSource::Synthetic {
            kind,
            dim,
            grid,
            patch_side,
            ..
        } = site.source
        {
            if out.kinds.is_empty() {
                (out.dim, out.grid, out.patch_side) = (dim, grid, patch_side);
            }
            out.kinds.push(kind);
        }
    }
    out
}

/// The demo's flags: each replaces a value of the preset.
#[derive(Debug, Clone)]
pub struct DemoEdits {
    pub seed: u64,
    pub trials: usize,
    /// The synthetic sites' kinds, in order; they replace the preset's synthetic sites.
    pub sites: Vec<SiteKind>,
    pub dim: usize,
    pub grid: usize,
    pub patch_side: usize,
    pub context: ContextParams,
    pub stuck: StuckRule,
    pub backend: BackendChoice,
    /// Keep the rendered-imagery site.
    pub imagery: bool,
    pub cache_bytes: usize,
}

impl DemoEdits {
    /// The preset with these edits.
    pub fn apply(&self) -> ExperimentSpec {
        let mut spec = preset();
        spec.seed = self.seed;
        spec.trials = self.trials;
        spec.stuck = self.stuck;
        spec.backend = self.backend;
        spec.cache_bytes = self.cache_bytes;
        spec.sweep.k = vec![self.context.k()];
        spec.sweep.capacity = vec![self.context.capacity()];
        spec.sweep.tau = vec![self.context.tau()];
        let template = spec
            .sites
            .iter()
            .find(|s| matches!(s.source, SiteSource::Synthetic { .. }))
            .cloned()
            .expect("the preset has a synthetic site");
        let mut sites: Vec<_> = self
            .sites
            .iter()
            .map(|&kind| {
                let mut site = template.clone();
                site.name = kind.name().to_string();
                site.source = SiteSource::Synthetic {
                    kind,
                    seed: self.seed,
                    dim: self.dim,
                    grid: self.grid,
                    patch_side: self.patch_side,
                };
                site
            })
            .collect();
        for mut site in spec.sites.drain(..) {
            if let SiteSource::Rendered { seed, .. } = &mut site.source {
                if self.imagery {
                    *seed = self.seed;
                    sites.push(site);
                }
            }
        }
        spec.sites = sites;
        spec
    }
}

/// The demo as a validated, typed configuration.
#[derive(Debug, Clone)]
pub struct DemoConfig {
    pub out: PathBuf,
    pub spec: ExperimentSpec,
}

impl DemoConfig {
    /// The rendered sites' folders, which the demo writes beside its outputs.
    fn rendered_names(&self) -> Vec<&str> {
        self.spec
            .sites
            .iter()
            .filter(|s| matches!(s.source, SiteSource::Rendered { .. }))
            .map(|s| s.name.as_str())
            .collect()
    }
}

/// Checks, locks and stages the demo's output folder, before any work (see
/// [`begin_folder`]); the demo has no inputs but its flags.
pub fn begin(cfg: &DemoConfig, notice: &mut dyn FnMut(String)) -> Result<StagedFolder> {
    begin_folder("--out", &cfg.out, &[], &cfg.rendered_names(), notice)
}

/// The whole demo into its output folder, staged by [`begin`]: the run (the rendered site
/// included) and its outputs go into the staged copy, which then replaces the folder whole.
pub fn run_into_folder(
    cfg: &DemoConfig,
    folder: StagedFolder,
    engine: &dyn ScoreEngine,
    show_progress: bool,
) -> Result<FlatRun> {
    let bar = if show_progress {
        ProgressBar::new(total_steps(&cfg.spec)?)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:24} [{bar:40}] {percent:>3}% {elapsed_precise} eta {eta}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    let mut out = run_flat(&cfg.spec, engine, Some(folder.path()), true, &|e| match e {
        Event::Loading(site) => bar.set_message(format!("{site}: loading")),
        Event::Unit(site, species) => bar.set_message(format!("{site}: {species}")),
        Event::Steps(n) => bar.inc(n),
        Event::Warning(w) => bar.println(w),
    })?;
    bar.finish_and_clear();
    // The summary names a rendered site where it will be, not where it was staged.
    for site in &mut out.sites {
        if let Some(dir) = site.info.get_mut("dir") {
            let final_dir = cfg.out.join(&site.name).join("site");
            *dir = serde_json::Value::String(final_dir.display().to_string());
        }
    }
    write_outputs(cfg, &out, folder.path())?;
    folder.commit()?;
    Ok(out)
}

/// Writes every output file atomically; `summary.json` goes last, so its presence marks a
/// complete run.
pub fn write_outputs(cfg: &DemoConfig, out: &FlatRun, dir: &Path) -> Result<()> {
    // The grids first: `summary.json`, written last by `write_run_outputs`, marks the end.
    crate::report::grid::write_run_grids(dir, &out.runs)?;
    write_run_outputs(
        dir,
        &out.runs,
        |run| out.thumbnail(run),
        |fits| Summary::new(&cfg.spec, out, fits),
    )
}
