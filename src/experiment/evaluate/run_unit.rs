//! The one adapter between `evaluate` and the simulator: load a site source, draw a unit's
//! initial image, and run one unit through `sim::run_species`. Everything `evaluate` needs
//! from the simulator passes through this file, so it can be re-pointed at the experiment
//! layer in one place.

use crate::experiment::source::{LoadedSource, RenderInto};
use crate::experiment::spec::{ExperimentSpec, SiteSpec};
use crate::report::record::Unit;
use crate::score::{ScoreEngine, ScoreParams};
use crate::sim::clicks::{simulate_clicks_among, ClickParams};
use crate::sim::{run_species, SimConfig, SpeciesRun};
use crate::site::Site;
use crate::survey::clicks::Clicks;
use crate::survey::context::ContextParams;
use crate::survey::scorer::Thresholds;
use crate::util::seeds::Key;
use crate::{Error, Result};

/// Loads one `[[site]]` through [`SiteSource::load`](crate::experiment::spec::SiteSource),
/// a rendered site into a scratch folder.
pub fn load_source(spec: &ExperimentSpec, site: &SiteSpec) -> Result<LoadedSource> {
    site.source.load(&site.name, spec.seed, RenderInto::Scratch)
}

/// The simulator's configuration shared by every unit of the experiment at `site`.
fn base_config(spec: &ExperimentSpec, site: &Site) -> SimConfig {
    let mut cfg = SimConfig::new(site.store.dim());
    cfg.seed = spec.seed;
    cfg.trials = spec.trials;
    cfg.cache_bytes = spec.cache_bytes;
    cfg
}

/// The `init`-th initial image of a site and species. Index 0 is exactly the click draw of
/// `simulate` and `demo`; the others are drawn from further streams of the same key among
/// the images richest in the target (at least `n` of them), each a different image.
pub fn initial_clicks(
    spec: &ExperimentSpec,
    src: &LoadedSource,
    site_spec: &SiteSpec,
    species: usize,
    init: usize,
) -> Result<Clicks> {
    let site = &src.site;
    let name = &site.species[species];
    if let Some(files) = site_spec.clicks.get(name) {
        let loaded = src
            .files
            .as_ref()
            .expect("clicks files belong to site directories");
        let (size, patch) = loaded.clicks_geometry();
        return crate::experiment::clicks::read_clicks(&files[init], &loaded.dir, size, patch);
    }
    let key = Key::new(spec.seed, &site.name, name);
    let params = ClickParams::default();
    // `initial_cols`: only the candidate images of cells in those columns.
    let allowed: Option<Vec<bool>> = site_spec.initial_cols.map(|[lo, hi]| {
        let mut ok = vec![false; site.store.images()];
        for cell in 0..site.grid.cells() {
            if (lo..=hi).contains(&site.grid.cell(cell).col) {
                ok[site.candidate[cell]] = true;
            }
        }
        ok
    });
    if let (Some(ok), Some([lo, hi])) = (&allowed, site_spec.initial_cols) {
        let p = site.store.patches();
        let holds = |i: usize| (0..p).any(|q| site.cover(i, q, species) >= params.min_cover);
        if !(0..ok.len()).any(|i| ok[i] && holds(i)) {
            return Err(spec.site_error(
                site_spec,
                "site.initial_cols",
                None,
                format!("no image in columns {lo}..={hi} holds clickable {name}"),
            ));
        }
    }
    let admit = |i: usize| allowed.as_ref().is_none_or(|ok| ok[i]);
    let first = simulate_clicks_among(site, species, &params, admit, &mut key.rng("clicks", 0))?;
    if init == 0 {
        return Ok(first);
    }
    let wide = ClickParams {
        richest: params.richest.max(spec.initial_images),
        ..params
    };
    let mut chosen = vec![first];
    for i in 1..=init {
        let mut rng = key.rng("clicks", i as u64);
        let mut next = None;
        for _ in 0..10_000 {
            let c = simulate_clicks_among(site, species, &wide, admit, &mut rng)?;
            if chosen.iter().all(|o| o.image != c.image) {
                next = Some(c);
                break;
            }
        }
        chosen.push(next.ok_or_else(|| {
            Error::input(
                format!("site {} species {name}", site.name),
                format!(
                    "fewer than {} images hold clickable target patches (initial_images = {})",
                    spec.initial_images, spec.initial_images
                ),
            )
        })?);
    }
    Ok(chosen.pop().expect("init ≥ 1 draws"))
}

/// What a unit needs of its site before it runs, checked before any unit of the site runs:
/// its species has a ground-truth area to reward, and its initial clicks (returned).
pub fn unit_clicks(
    spec: &ExperimentSpec,
    src: &LoadedSource,
    site_spec: &SiteSpec,
    unit: &Unit,
) -> Result<Clicks> {
    let species = src.site.species_index(&unit.species)?;
    crate::sim::rewarded_area(&src.site, species)?;
    initial_clicks(spec, src, site_spec, species, unit.init)
}

/// Runs one unit from its initial clicks ([`unit_clicks`]): every policy and trial of its
/// configuration. The curves and maps carry the `[[site]]` name.
pub fn run_unit(
    spec: &ExperimentSpec,
    src: &LoadedSource,
    unit: &Unit,
    clicks: Clicks,
    engine: &dyn ScoreEngine,
    progress: &dyn Fn(u64),
) -> Result<SpeciesRun> {
    let site = &src.site;
    let species = site.species_index(&unit.species)?;
    let mut cfg = base_config(spec, site);
    cfg.policies = spec.policies_for(unit.init);
    cfg.thresholds = Thresholds::from_slice(
        "sweep sigma",
        &[unit.sigma_target as f32, unit.sigma_context as f32],
    )?;
    cfg.epsilon = ScoreParams::epsilon_for_dim(site.store.dim());
    cfg.survey.context = ContextParams::new(unit.k, unit.capacity, unit.tau)?;
    cfg.survey.stuck = spec.stuck;
    cfg.candidates = unit.candidates;
    cfg.given_clicks = Some(clicks);
    let mut run = run_species(site, species, &src.hard, engine, &cfg, progress)?;
    run.site = unit.site.clone();
    for c in &mut run.curves {
        c.site = unit.site.clone();
    }
    Ok(run)
}
