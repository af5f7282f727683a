//! One runner: every site, species and unit of an [`ExperimentSpec`] through the simulator,
//! in the file's order. `demo` and `simulate` take its flat layout (every run's curves
//! together, written by `outputs`); `evaluate` writes the same units one folder each.

use super::evaluate::run_unit::{run_unit, unit_clicks};
use super::evaluate::units;
use super::source::{RenderInto, SiteFiles};
use super::spec::{ExperimentSpec, SiteSource};
use crate::score::ScoreEngine;
use crate::sim::SpeciesRun;
use crate::Result;
use std::path::Path;
use std::time::Instant;

/// What a flat run produced.
pub struct FlatRun {
    pub runs: Vec<SpeciesRun>,
    pub sites: Vec<SiteRun>,
    pub wall_s: f64,
    pub engine: String,
}

/// One `[[site]]` of a flat run: what identifies it, or why it was skipped.
pub struct SiteRun {
    pub name: String,
    /// σ_target and σ_context its units ran at (the first of each list).
    pub sigma: [f64; 2],
    /// The source's identity (`LoadedSource::info`), or `{"skipped": why}`.
    pub info: serde_json::Value,
    pub files: Option<SiteFiles>,
}

impl FlatRun {
    pub fn curves(&self) -> Vec<crate::sim::curves::RewardCurve> {
        self.runs.iter().flat_map(|r| r.curves.clone()).collect()
    }

    /// The orthomosaic thumbnail of `run`'s site, where it has one.
    pub fn thumbnail(&self, run: &SpeciesRun) -> Option<&image::RgbImage> {
        self.sites
            .iter()
            .find(|s| s.name == run.site)
            .and_then(|s| s.files.as_ref())
            .and_then(|f| f.thumbnail.as_ref())
    }
}

/// Events of a flat run, for progress bars and warnings.
pub enum Event<'a> {
    /// A site is being loaded (generated, rendered or opened).
    Loading(&'a str),
    /// A unit starts.
    Unit(&'a str, &'a str),
    Steps(u64),
    Warning(String),
}

/// Steps the whole run takes, one per cell per time step of every unit, for a progress bar.
pub fn total_steps(spec: &ExperimentSpec) -> Result<u64> {
    let units = units::enumerate(spec)?;
    let mut total = 0;
    for site in &spec.sites {
        let n = units.iter().filter(|u| u.site == site.name).count() as u64;
        total += n * site.source.cells()? as u64;
    }
    Ok(total)
}

/// Runs every unit of `spec`, sites in the file's order, each site's species in its order.
/// Rendered sites are written into `render_root/<name>/` where given (else a scratch
/// folder); `skip_unrenderable` skips one that cannot be embedded (no ONNX Runtime) with a
/// warning, as `demo` does, instead of failing.
pub fn run_flat(
    spec: &ExperimentSpec,
    engine: &dyn ScoreEngine,
    render_root: Option<&Path>,
    skip_unrenderable: bool,
    on: &dyn Fn(Event<'_>),
) -> Result<FlatRun> {
    let start = Instant::now();
    let units = units::enumerate(spec)?;
    let mut out = FlatRun {
        runs: Vec::new(),
        sites: Vec::new(),
        wall_s: 0.0,
        engine: engine.describe(),
    };
    for site_spec in &spec.sites {
        let sigma = [
            spec.sigma_targets(site_spec)[0],
            spec.sigma_contexts(site_spec)[0],
        ];
        on(Event::Loading(&site_spec.name));
        let rendered = matches!(site_spec.source, SiteSource::Rendered { .. });
        if rendered && skip_unrenderable {
            if let Err(e) = crate::embed::onnx::find_onnxruntime() {
                out.sites.push(SiteRun {
                    name: site_spec.name.clone(),
                    sigma,
                    info: serde_json::json!({ "skipped": e.to_string() }),
                    files: None,
                });
                continue;
            }
        }
        let folder = render_root.map(|r| r.join(&site_spec.name));
        let into = folder
            .as_deref()
            .map_or(RenderInto::Scratch, RenderInto::Folder);
        let src = site_spec.source.load(&site_spec.name, spec.seed, into)?;
        for w in &src.warnings {
            on(Event::Warning(w.clone()));
        }
        let species = match &site_spec.species {
            Some(list) => list.clone(),
            None => src.site.species.clone(),
        };
        for name in &species {
            let mine: Vec<_> = units
                .iter()
                .filter(|u| u.site == site_spec.name && &u.species == name)
                .collect();
            let clicks = mine
                .iter()
                .map(|u| unit_clicks(spec, &src, site_spec, u))
                .collect::<Result<Vec<_>>>()?;
            for (unit, clicks) in mine.into_iter().zip(clicks) {
                on(Event::Unit(&site_spec.name, name));
                let run = run_unit(spec, &src, unit, clicks, engine, &|n| on(Event::Steps(n)))?;
                out.runs.push(run);
            }
        }
        out.sites.push(SiteRun {
            name: site_spec.name.clone(),
            sigma,
            info: src.info,
            files: src.files,
        });
    }
    out.wall_s = start.elapsed().as_secs_f64();
    Ok(out)
}
