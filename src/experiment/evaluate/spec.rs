//! The experiment file of `reefscout evaluate`: TOML, with every key of the contract, unknown
//! keys refused by line (as `site.toml` is), and every value checked before any work starts,
//! so a typo costs a second rather than a cluster allocation. Every path in the file is
//! relative to the file itself.

use crate::score::backend::BackendChoice;
use crate::site::synthetic::SiteKind;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// A scalar or a list of them; a scalar is a list of one.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum OneOrMany<T> {
    One(T),
    Many(Vec<T>),
}

impl<T> OneOrMany<T> {
    fn into_vec(self) -> Vec<T> {
        match self {
            OneOrMany::One(v) => vec![v],
            OneOrMany::Many(v) => v,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ExpToml {
    name: Spanned<String>,
    #[serde(default)]
    seed: u64,
    #[serde(default = "default_trials")]
    trials: Spanned<usize>,
    #[serde(default)]
    backend: Option<Spanned<String>>,
    #[serde(default)]
    policies: Option<Spanned<OneOrMany<String>>>,
    #[serde(default = "default_initial")]
    initial_images: Spanned<usize>,
    #[serde(default)]
    initial_image_policies: Option<Spanned<OneOrMany<String>>>,
    #[serde(default)]
    site: Vec<Spanned<SiteToml>>,
    #[serde(default)]
    sweep: SweepToml,
}

fn default_trials() -> Spanned<usize> {
    Spanned::new(0..0, 100)
}

fn default_initial() -> Spanned<usize> {
    Spanned::new(0..0, 1)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SiteToml {
    name: Spanned<String>,
    #[serde(default)]
    synthetic: Option<Spanned<String>>,
    #[serde(default)]
    seed: Option<Spanned<u64>>,
    #[serde(default)]
    dim: Option<Spanned<usize>>,
    #[serde(default)]
    grid: Option<Spanned<usize>>,
    #[serde(default)]
    patch_side: Option<Spanned<usize>>,
    #[serde(default)]
    dir: Option<Spanned<String>>,
    #[serde(default)]
    species: Option<Spanned<Vec<Spanned<String>>>>,
    #[serde(default)]
    clicks: Option<Spanned<BTreeMap<String, Spanned<Vec<String>>>>>,
    #[serde(default)]
    initial_cols: Option<Spanned<Vec<usize>>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepToml {
    sigma_target: Option<Spanned<OneOrMany<f64>>>,
    sigma_context: Option<Spanned<OneOrMany<f64>>>,
    tau: Option<Spanned<OneOrMany<u32>>>,
    k: Option<Spanned<OneOrMany<usize>>>,
    capacity: Option<Spanned<OneOrMany<usize>>>,
}

/// Where a site comes from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SiteSource {
    /// The embedded synthetic reef of one kind.
    Synthetic {
        kind: String,
        seed: u64,
        dim: usize,
        grid: usize,
        patch_side: usize,
    },
    /// A site directory (absolute, resolved against the experiment file).
    Dir { dir: PathBuf },
}

/// One `[[site]]`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SiteSpec {
    pub name: String,
    pub source: SiteSource,
    /// The species to run; `None` means every species of the site.
    pub species: Option<Vec<String>>,
    /// Per species, the operator's clicks files (absolute): that species' initial images.
    pub clicks: BTreeMap<String, Vec<PathBuf>>,
    /// Simulated initial images only from the candidate images of cells whose column lies
    /// in `[first, last]` (0-based, col 0 west), e.g. the west of `drift`; `None`: anywhere.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_cols: Option<[usize; 2]>,
    /// The file's line of this `[[site]]`, for errors found when the site is loaded.
    #[serde(skip)]
    pub line: usize,
    /// Lines of the `species` list's entries, parallel to `species`.
    #[serde(skip)]
    pub species_lines: Vec<usize>,
}

/// The sweep, every list non-empty.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Sweep {
    pub sigma_target: Vec<f64>,
    pub sigma_context: Vec<f64>,
    pub tau: Vec<u32>,
    pub k: Vec<usize>,
    pub capacity: Vec<usize>,
}

/// A parsed, validated experiment file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExperimentSpec {
    pub name: String,
    pub seed: u64,
    pub trials: usize,
    /// `auto`, `gpu` or `cpu`.
    pub backend: String,
    /// The policy list as written (`["all"]` for every policy).
    pub policies: Vec<String>,
    pub initial_images: usize,
    /// The policies run from initial images 1..N (`initial_image_policies`, as written);
    /// `None`: the same as `policies`. The paper's sensitivity study needs only Target+EC.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_image_policies: Option<Vec<String>>,
    pub sites: Vec<SiteSpec>,
    pub sweep: Sweep,
    /// The experiment file (absolute); not part of the experiment's identity.
    #[serde(skip)]
    pub path: PathBuf,
    /// The simulator's cache cap in bytes (`--cache-mib`); it changes no result, so it is
    /// not part of the experiment's identity either.
    #[serde(skip)]
    pub cache_bytes: usize,
}

/// Defaults of a synthetic `[[site]]`: the paper's geometry at ViT-S's dimension.
pub const SYNTHETIC_DIM: usize = 384;
pub const SYNTHETIC_GRID: usize = 30;
pub const SYNTHETIC_PATCH_SIDE: usize = 37;

/// The 1-based line of a byte offset.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// Errors that name the file, the line and the key.
struct Ctx<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Ctx<'_> {
    fn err(&self, span: &std::ops::Range<usize>, key: &str, why: impl std::fmt::Display) -> Error {
        if span.is_empty() && span.start == 0 {
            Error::format(self.path, format!("key {key}: {why}"))
        } else {
            Error::format(
                self.path,
                format!("line {}: key {key}: {why}", line_of(self.text, span.start)),
            )
        }
    }
    fn line(&self, span: &std::ops::Range<usize>) -> usize {
        line_of(self.text, span.start)
    }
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
        let cx = Ctx { path, text };
        let toml: ExpToml = toml::from_str(text).map_err(|e| {
            let message = e.message().replace('\n', " ");
            match e.span() {
                Some(span) => Error::format(
                    path,
                    format!("line {}: {message}", line_of(text, span.start)),
                ),
                None => Error::format(path, message),
            }
        })?;
        let base = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        let name = toml.name.get_ref().trim().to_string();
        if name.is_empty() {
            return Err(cx.err(&toml.name.span(), "name", "must not be empty"));
        }
        if *toml.trials.get_ref() == 0 {
            return Err(cx.err(&toml.trials.span(), "trials", "must be ≥ 1"));
        }
        if *toml.initial_images.get_ref() == 0 {
            return Err(cx.err(&toml.initial_images.span(), "initial_images", "must be ≥ 1"));
        }
        let backend = match &toml.backend {
            None => "auto".to_string(),
            Some(b) => {
                <BackendChoice as clap::ValueEnum>::from_str(b.get_ref(), true).map_err(|_| {
                    cx.err(
                        &b.span(),
                        "backend",
                        format!("{:?}: use auto, gpu, cpu or cpu-f32", b.get_ref()),
                    )
                })?;
                b.get_ref().to_ascii_lowercase()
            }
        };
        let policy_list = |p: Spanned<OneOrMany<String>>, key: &str| -> Result<Vec<String>> {
            let span = p.span();
            let list = p.into_inner().into_vec();
            if list.is_empty() {
                return Err(cx.err(&span, key, "the list is empty"));
            }
            if list.iter().any(|s| s == "all") {
                if list.len() != 1 {
                    return Err(cx.err(&span, key, "\"all\" stands alone"));
                }
            } else {
                crate::survey::policy::parse_policies(&list).map_err(|e| cx.err(&span, key, e))?;
            }
            Ok(list)
        };
        let policies = match toml.policies {
            None => vec!["all".to_string()],
            Some(p) => policy_list(p, "policies")?,
        };
        let initial_image_policies = toml
            .initial_image_policies
            .map(|p| policy_list(p, "initial_image_policies"))
            .transpose()?;
        if toml.site.is_empty() {
            return Err(Error::format(path, "key site: give at least one [[site]]"));
        }
        let mut sites: Vec<SiteSpec> = Vec::new();
        for s in toml.site {
            let span = s.span();
            let s = s.into_inner();
            let site_name = s.name.get_ref().clone();
            if site_name.is_empty()
                || !site_name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
            {
                return Err(cx.err(
                    &s.name.span(),
                    "site.name",
                    format!("{site_name:?}: use letters, digits, '-', '_' or '.'"),
                ));
            }
            if sites.iter().any(|o| o.name == site_name) {
                return Err(cx.err(
                    &s.name.span(),
                    "site.name",
                    format!("{site_name:?} is given twice"),
                ));
            }
            let synthetic_only = [
                ("site.seed", s.seed.as_ref().map(|v| v.span())),
                ("site.dim", s.dim.as_ref().map(|v| v.span())),
                ("site.grid", s.grid.as_ref().map(|v| v.span())),
                ("site.patch_side", s.patch_side.as_ref().map(|v| v.span())),
            ];
            let source = match (&s.synthetic, &s.dir) {
                (Some(_), Some(d)) => {
                    return Err(cx.err(
                        &d.span(),
                        "site.dir",
                        "give either synthetic or dir, not both",
                    ))
                }
                (Some(kind), None) => {
                    <SiteKind as clap::ValueEnum>::from_str(kind.get_ref(), false).map_err(
                        |_| {
                            let known: Vec<String> =
                                <SiteKind as clap::ValueEnum>::value_variants()
                                    .iter()
                                    .filter_map(clap::ValueEnum::to_possible_value)
                                    .map(|v| v.get_name().to_string())
                                    .collect();
                            cx.err(
                                &kind.span(),
                                "site.synthetic",
                                format!("{:?}: known kinds: {}", kind.get_ref(), known.join(", ")),
                            )
                        },
                    )?;
                    let positive = |v: &Option<Spanned<usize>>,
                                    key: &str,
                                    min: usize,
                                    default: usize| match v {
                        None => Ok(default),
                        Some(v) if *v.get_ref() >= min => Ok(*v.get_ref()),
                        Some(v) => {
                            Err(cx.err(&v.span(), key, format!("{} must be ≥ {min}", v.get_ref())))
                        }
                    };
                    SiteSource::Synthetic {
                        kind: kind.get_ref().clone(),
                        seed: s.seed.as_ref().map_or(toml.seed, |v| *v.get_ref()),
                        dim: positive(&s.dim, "site.dim", 1, SYNTHETIC_DIM)?,
                        grid: positive(&s.grid, "site.grid", 3, SYNTHETIC_GRID)?,
                        patch_side: positive(
                            &s.patch_side,
                            "site.patch_side",
                            3,
                            SYNTHETIC_PATCH_SIDE,
                        )?,
                    }
                }
                (None, Some(d)) => {
                    if let Some((key, Some(sp))) =
                        synthetic_only.iter().find(|(_, sp)| sp.is_some())
                    {
                        return Err(cx.err(sp, key, "applies to synthetic sites only"));
                    }
                    let dir = base.join(d.get_ref());
                    if !dir.join(crate::site::manifest::SITE_TOML).is_file() {
                        return Err(cx.err(
                            &d.span(),
                            "site.dir",
                            format!(
                                "{} is not a site directory (no {})",
                                dir.display(),
                                crate::site::manifest::SITE_TOML
                            ),
                        ));
                    }
                    SiteSource::Dir { dir }
                }
                (None, None) => {
                    return Err(cx.err(
                        &span,
                        "site",
                        format!("site {site_name:?}: give synthetic or dir"),
                    ))
                }
            };
            let (species, species_lines) = match s.species {
                None => (None, Vec::new()),
                Some(list) => {
                    let lspan = list.span();
                    let list = list.into_inner();
                    if list.is_empty() {
                        return Err(cx.err(&lspan, "site.species", "the list is empty"));
                    }
                    let lines = list.iter().map(|v| cx.line(&v.span())).collect();
                    (
                        Some(list.into_iter().map(|v| v.into_inner()).collect()),
                        lines,
                    )
                }
            };
            let mut clicks = BTreeMap::new();
            if let Some(table) = s.clicks {
                if matches!(source, SiteSource::Synthetic { .. }) {
                    return Err(cx.err(
                        &table.span(),
                        "site.clicks",
                        "applies to site directories only",
                    ));
                }
                for (sp, files) in table.into_inner() {
                    let fspan = files.span();
                    let files = files.into_inner();
                    if files.is_empty() {
                        return Err(cx.err(
                            &fspan,
                            &format!("site.clicks.{sp}"),
                            "the list is empty",
                        ));
                    }
                    let mut paths = Vec::new();
                    for f in files {
                        let p = base.join(&f);
                        if !p.is_file() {
                            return Err(cx.err(
                                &fspan,
                                &format!("site.clicks.{sp}"),
                                format!("{} does not exist", p.display()),
                            ));
                        }
                        paths.push(p);
                    }
                    clicks.insert(sp, paths);
                }
            }
            let initial_cols = match s.initial_cols {
                None => None,
                Some(v) => {
                    let vspan = v.span();
                    let bad = |why: String| cx.err(&vspan, "site.initial_cols", why);
                    let cols = match v.get_ref().as_slice() {
                        &[a, b] if a <= b => [a, b],
                        &[a, b] => {
                            return Err(bad(format!(
                                "[{a}, {b}]: the first column exceeds the last"
                            )))
                        }
                        other => {
                            return Err(bad(format!(
                                "{other:?}: give [first, last], two 0-based grid columns"
                            )))
                        }
                    };
                    match &source {
                        SiteSource::Synthetic { grid, .. } if cols[1] >= *grid => {
                            return Err(bad(format!(
                                "column {} lies outside the {grid}-column grid",
                                cols[1]
                            )))
                        }
                        _ => {}
                    }
                    if !clicks.is_empty() {
                        return Err(bad(
                            "applies to simulated clicks; this site gives clicks files".into(),
                        ));
                    }
                    Some(cols)
                }
            };
            sites.push(SiteSpec {
                name: site_name,
                source,
                species,
                clicks,
                initial_cols,
                line: cx.line(&span),
                species_lines,
            });
        }
        let sw = toml.sweep;
        fn list<T: Clone>(
            cx: &Ctx<'_>,
            v: Option<Spanned<OneOrMany<T>>>,
            key: &str,
            default: T,
        ) -> Result<(Vec<T>, std::ops::Range<usize>)> {
            match v {
                None => Ok((vec![default], 0..0)),
                Some(v) => {
                    let span = v.span();
                    let items = v.into_inner().into_vec();
                    if items.is_empty() {
                        return Err(cx.err(
                            &span,
                            key,
                            "the list is empty; give at least one value",
                        ));
                    }
                    Ok((items, span))
                }
            }
        }
        let (sigma_target, st_span) = list(&cx, sw.sigma_target, "sweep.sigma_target", 0.3)?;
        let (sigma_context, sc_span) = list(&cx, sw.sigma_context, "sweep.sigma_context", 0.1)?;
        let (tau, _) = list(&cx, sw.tau, "sweep.tau", 5)?;
        let (k, k_span) = list(&cx, sw.k, "sweep.k", 25)?;
        let (capacity, cap_span) = list(&cx, sw.capacity, "sweep.capacity", 200)?;
        for (values, span, key) in [
            (&sigma_target, &st_span, "sweep.sigma_target"),
            (&sigma_context, &sc_span, "sweep.sigma_context"),
        ] {
            if let Some(s) = values.iter().find(|s| !(0.0..=1.0).contains(*s)) {
                return Err(cx.err(span, key, format!("{s} lies outside [0, 1]")));
            }
        }
        if let Some(&z) = k.iter().find(|&&k| k == 0) {
            return Err(cx.err(&k_span, "sweep.k", format!("{z} must be ≥ 1")));
        }
        for &m in &capacity {
            if let Some(&kk) = k.iter().find(|&&kk| m == 0 || m % kk != 0) {
                return Err(cx.err(
                    &cap_span,
                    "sweep.capacity",
                    format!("{m} is not a multiple of k = {kk}: the buffer holds whole samples of K patches"),
                ));
            }
        }
        Ok(ExperimentSpec {
            name,
            seed: toml.seed,
            trials: *toml.trials.get_ref(),
            backend,
            policies,
            initial_images: *toml.initial_images.get_ref(),
            initial_image_policies,
            sites,
            sweep: Sweep {
                sigma_target,
                sigma_context,
                tau,
                k,
                capacity,
            },
            path: path.to_path_buf(),
            cache_bytes: crate::sim::budget::default_cache_mib() << 20,
        })
    }

    /// The experiment's identity: its canonical JSON (paths resolved, defaults filled in).
    pub fn canonical_json(&self) -> String {
        serde_json::to_string(self).expect("JSON of plain values")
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

    /// The parsed policy list.
    pub fn policy_specs(&self) -> Result<Vec<crate::survey::policy::Policy>> {
        Self::expand(&self.policies)
    }

    /// The policies a unit from initial image `init` runs: `policies` from image 0, and
    /// `initial_image_policies` (where given) from the others.
    pub fn policy_specs_for(&self, init: usize) -> Result<Vec<crate::survey::policy::Policy>> {
        match (&self.initial_image_policies, init) {
            (Some(list), 1..) => Self::expand(list),
            _ => self.policy_specs(),
        }
    }

    fn expand(list: &[String]) -> Result<Vec<crate::survey::policy::Policy>> {
        if list == ["all"] {
            return Ok(crate::survey::policy::Policy::paper());
        }
        crate::survey::policy::parse_policies(list)
    }
}
