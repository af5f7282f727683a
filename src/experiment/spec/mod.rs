//! One typed description of a run: the experiment file of `reefscout evaluate`, and the
//! presets `demo` and `simulate` build on it. The raw TOML layer (`raw`) keeps every key's
//! span, so each error names the file, the line and the key; one converter per table
//! (`sites`, `sweep`, `policies`) turns it into types, checking every value before any work
//! starts, so a typo costs a second rather than a cluster allocation. Every path in the file
//! is relative to the file itself.

mod planners;
mod policies;
mod raw;
mod sites;
mod sweep;

pub use planners::Planners;
pub use policies::PolicySet;
pub use sites::{SiteSource, SiteSpec, RENDERED_GRID, RENDERED_IMAGE_PX, RENDERED_SITE_M};
pub use sweep::Sweep;

use crate::score::backend::BackendChoice;
use crate::survey::policy::{Policy, StuckRule};
use crate::{Error, Result};
use raw::Ctx;
use std::path::{Path, PathBuf};

/// A parsed, validated experiment file.
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentSpec {
    pub name: String,
    pub seed: u64,
    pub trials: usize,
    pub backend: BackendChoice,
    /// What a greedy trial boxed in by visited cells does.
    pub stuck: StuckRule,
    pub policies: PolicySet,
    pub initial_images: usize,
    /// The policies run from initial images 1..N (`initial_image_policies`); `None`: the
    /// same as `policies`. The paper's sensitivity study needs only Target+EC.
    pub initial_image_policies: Option<PolicySet>,
    pub sites: Vec<SiteSpec>,
    pub sweep: Sweep,
    /// The planners' parameters (`[planners]`).
    pub planners: Planners,
    /// The experiment file (absolute); not part of the experiment's identity.
    pub path: PathBuf,
    /// The simulator's cache cap in bytes (`--cache-mib`); it changes no result, so it is
    /// not part of the experiment's identity either.
    pub cache_bytes: usize,
}

impl ExperimentSpec {
    /// Reads and validates an experiment file.
    pub fn load(path: &Path) -> Result<ExperimentSpec> {
        let text = crate::util::inputs::read_text(path, "experiment file")?;
        let abs = std::path::absolute(path).map_err(|e| Error::io("resolve", path, e))?;
        Self::parse(&text, &abs)
    }

    /// Parses `text` as the experiment file at `path` (its folder resolves relative paths).
    pub fn parse(text: &str, path: &Path) -> Result<ExperimentSpec> {
        let toml = raw::parse_toml(text, path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        let cx = Ctx { path, text, base };
        let name = toml.name.get_ref().trim().to_string();
        if name.is_empty() {
            return Err(cx.err(&toml.name.span(), "name", "must not be empty"));
        }
        let at_least_one = |v: Option<toml::Spanned<usize>>, key: &str, default: usize| match v {
            Some(v) if *v.get_ref() == 0 => Err(cx.err(&v.span(), key, "must be ≥ 1")),
            v => Ok(v.map_or(default, |v| v.into_inner())),
        };
        let trials = at_least_one(toml.trials, "trials", crate::sim::SimConfig::PAPER_TRIALS)?;
        let initial_images = at_least_one(toml.initial_images, "initial_images", 1)?;
        let backend = policies::backend(&cx, toml.backend)?;
        let stuck = policies::stuck(&cx, toml.stuck)?;
        let policies = match toml.policies {
            None => PolicySet::All,
            Some(p) => policies::policy_set(&cx, p, "policies")?,
        };
        let initial_image_policies = toml
            .initial_image_policies
            .map(|p| policies::policy_set(&cx, p, "initial_image_policies"))
            .transpose()?;
        let sites = sites::sites(&cx, toml.site, toml.seed)?;
        let sweep = sweep::sweep(&cx, toml.sweep)?;
        let planners = planners::planners(&cx, raw::PlannersToml::from(toml.planners))?;
        Ok(ExperimentSpec {
            name,
            seed: toml.seed,
            trials,
            backend,
            stuck,
            policies,
            initial_images,
            initial_image_policies,
            sites,
            sweep,
            planners,
            path: path.to_path_buf(),
            cache_bytes: crate::sim::budget::default_cache_mib() << 20,
        })
    }

    /// The experiment's identity: its canonical JSON (paths resolved, defaults filled in).
    /// Keys a file may leave out appear only where given, so an experiment that does not
    /// use them keeps the identity it always had.
    pub fn canonical_json(&self) -> String {
        serde_json::to_string(&canonical::Spec::of(self)).expect("JSON of plain values")
    }

    /// [`Self::canonical_json`] as a JSON value, for the report's `summary.json`.
    pub fn canonical_value(&self) -> serde_json::Value {
        serde_json::to_value(canonical::Spec::of(self)).expect("JSON of plain values")
    }

    /// An error naming the line of site `site`'s entry (or of one of its species).
    pub fn site_error(
        &self,
        site: &SiteSpec,
        key: &str,
        line: Option<usize>,
        why: impl std::fmt::Display,
    ) -> Error {
        Error::format(
            &self.path,
            format!("line {}: key {key}: {why}", line.unwrap_or(site.line)),
        )
    }

    /// The policies a unit from initial image `init` runs: `policies` from image 0, and
    /// `initial_image_policies` (where given) from the others.
    pub fn policies_for(&self, init: usize) -> Vec<Policy> {
        let policies = match (&self.initial_image_policies, init) {
            (Some(set), 1..) => set.policies(),
            _ => self.policies.policies(),
        };
        self.planners.apply(policies)
    }

    /// The σ_target values site `site` runs: its own, or the sweep's.
    pub fn sigma_targets(&self, site: &SiteSpec) -> Vec<f64> {
        site.sigma_target
            .map_or_else(|| self.sweep.sigma_target.clone(), |s| vec![s])
    }

    /// The σ_context values site `site` runs: its own, or the sweep's.
    pub fn sigma_contexts(&self, site: &SiteSpec) -> Vec<f64> {
        site.sigma_context
            .map_or_else(|| self.sweep.sigma_context.clone(), |s| vec![s])
    }
}

/// The identity's JSON shape, one struct per level, in the order the fields always had.
mod canonical {
    use super::{ExperimentSpec, Planners, SiteSource, SiteSpec, StuckRule, Sweep};
    use serde::Serialize;
    use std::collections::BTreeMap;
    use std::path::PathBuf;

    #[derive(Serialize)]
    pub struct Spec<'a> {
        name: &'a str,
        seed: u64,
        trials: usize,
        backend: &'static str,
        #[serde(skip_serializing_if = "Option::is_none")]
        stuck: Option<&'static str>,
        policies: Vec<String>,
        initial_images: usize,
        #[serde(skip_serializing_if = "Option::is_none")]
        initial_image_policies: Option<Vec<String>>,
        sites: Vec<Site<'a>>,
        sweep: &'a Sweep,
        #[serde(skip_serializing_if = "Option::is_none")]
        planners: Option<BTreeMap<&'static str, String>>,
    }

    #[derive(Serialize)]
    #[serde(rename_all = "snake_case")]
    enum Source<'a> {
        Synthetic {
            kind: &'static str,
            seed: u64,
            dim: usize,
            grid: usize,
            patch_side: usize,
        },
        Rendered {
            kind: &'static str,
            seed: u64,
            grid: usize,
            site_m: f64,
            image_px: usize,
        },
        Dir {
            dir: &'a PathBuf,
        },
    }

    #[derive(Serialize)]
    struct Site<'a> {
        name: &'a str,
        source: Source<'a>,
        species: &'a Option<Vec<String>>,
        clicks: &'a BTreeMap<String, Vec<PathBuf>>,
        #[serde(skip_serializing_if = "Option::is_none")]
        initial_cols: Option<[usize; 2]>,
        #[serde(skip_serializing_if = "Option::is_none")]
        sigma_target: Option<f64>,
        #[serde(skip_serializing_if = "Option::is_none")]
        sigma_context: Option<f64>,
    }

    impl<'a> Spec<'a> {
        pub fn of(spec: &'a ExperimentSpec) -> Self {
            Spec {
                name: &spec.name,
                seed: spec.seed,
                trials: spec.trials,
                backend: spec.backend.name(),
                stuck: (spec.stuck != StuckRule::RandomStep).then(|| spec.stuck.name()),
                policies: spec.policies.written(),
                initial_images: spec.initial_images,
                initial_image_policies: spec.initial_image_policies.as_ref().map(|p| p.written()),
                sites: spec.sites.iter().map(Site::of).collect(),
                sweep: &spec.sweep,
                planners: (spec.planners != Planners::default()).then(|| {
                    let p = &spec.planners;
                    let mut m = BTreeMap::new();
                    for (k, v) in Planners::COLUMNS.iter().zip(
                        p.row("lookahead")
                            .into_iter()
                            .zip(p.row("gp-ucb"))
                            .map(|(a, b)| a + &b),
                    ) {
                        m.insert(*k, v);
                    }
                    m
                }),
            }
        }
    }

    impl<'a> Site<'a> {
        fn of(site: &'a SiteSpec) -> Self {
            let source = match &site.source {
                &SiteSource::Synthetic {
                    kind,
                    seed,
                    dim,
                    grid,
                    patch_side,
                } => Source::Synthetic {
                    kind: kind.name(),
                    seed,
                    dim,
                    grid,
                    patch_side,
                },
                &SiteSource::Rendered {
                    kind,
                    seed,
                    grid,
                    site_m,
                    image_px,
                } => Source::Rendered {
                    kind: kind.name(),
                    seed,
                    grid,
                    site_m,
                    image_px,
                },
                SiteSource::Dir { dir } => Source::Dir { dir },
            };
            Site {
                name: &site.name,
                source,
                species: &site.species,
                clicks: &site.clicks,
                initial_cols: site.initial_cols,
                sigma_target: site.sigma_target,
                sigma_context: site.sigma_context,
            }
        }
    }
}
