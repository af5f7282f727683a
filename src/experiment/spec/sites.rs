//! The `[[site]]` tables: where each site comes from, which species run, the operator's
//! clicks files, where simulated initial images may lie, and a site's own σ.

use super::raw::{Ctx, SiteToml};
use crate::site::synthetic::{SiteKind, SyntheticSpec, VIT_S_DIM};
use crate::Result;
use std::collections::BTreeMap;
use std::path::PathBuf;
use toml::Spanned;

/// A synthetic `[[site]]` defaults to the paper's geometry at ViT-S's dimension
/// (`VIT_S_DIM`, `SyntheticSpec::DEFAULT_GRID`, `DEFAULT_PATCH_SIDE`).
///
/// Defaults of a rendered `[[site]]`: 15×15 cells over 10 m at 252 px (18×18 patches of the
/// descriptor model), small enough to render, embed and replay in seconds.
pub const RENDERED_GRID: usize = 15;
pub const RENDERED_SITE_M: f64 = 10.0;
pub const RENDERED_IMAGE_PX: usize = 252;

/// Where a site comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum SiteSource {
    /// The embedded synthetic reef of one kind.
    Synthetic {
        kind: SiteKind,
        seed: u64,
        dim: usize,
        grid: usize,
        patch_side: usize,
    },
    /// The synthetic reef of one kind rendered as imagery, then embedded with the bundled
    /// descriptor model: images → embeddings → scores, end to end, with no files given.
    Rendered {
        kind: SiteKind,
        seed: u64,
        grid: usize,
        site_m: f64,
        image_px: usize,
    },
    /// A site directory (absolute, resolved against the experiment file).
    Dir { dir: PathBuf },
}

/// One `[[site]]`.
#[derive(Debug, Clone, PartialEq)]
pub struct SiteSpec {
    pub name: String,
    pub source: SiteSource,
    /// The species to run; `None` means every species of the site.
    pub species: Option<Vec<String>>,
    /// Per species, the operator's clicks files (absolute): that species' initial images.
    pub clicks: BTreeMap<String, Vec<PathBuf>>,
    /// Simulated initial images only from the candidate images of cells whose column lies
    /// in `[first, last]` (0-based, col 0 west), e.g. the west of `drift`; `None`: anywhere.
    pub initial_cols: Option<[usize; 2]>,
    /// The site's own σ_target and σ_context, each replacing the sweep's list for this site.
    pub sigma_target: Option<f64>,
    pub sigma_context: Option<f64>,
    /// The file's line of this `[[site]]`, for errors found when the site is loaded.
    pub line: usize,
    /// Lines of the `species` list's entries, parallel to `species`.
    pub species_lines: Vec<usize>,
}

/// Every `[[site]]`, names unique; `seed` is the file's, a synthetic site's default seed.
pub(super) fn sites(
    cx: &Ctx<'_>,
    list: Vec<Spanned<SiteToml>>,
    seed: u64,
) -> Result<Vec<SiteSpec>> {
    if list.is_empty() {
        return Err(crate::Error::format(
            cx.path,
            "key site: give at least one [[site]]",
        ));
    }
    let mut sites: Vec<SiteSpec> = Vec::new();
    for s in list {
        let site = site(cx, s, seed, &sites)?;
        sites.push(site);
    }
    Ok(sites)
}

fn site(cx: &Ctx<'_>, s: Spanned<SiteToml>, seed: u64, before: &[SiteSpec]) -> Result<SiteSpec> {
    let span = s.span();
    let s = s.into_inner();
    let name = s.name.get_ref().clone();
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
    {
        return Err(cx.err(
            &s.name.span(),
            "site.name",
            format!("{name:?}: use letters, digits, '-', '_' or '.'"),
        ));
    }
    if before.iter().any(|o| o.name == name) {
        return Err(cx.err(
            &s.name.span(),
            "site.name",
            format!("{name:?} is given twice"),
        ));
    }
    let source = source(cx, &s, &span, &name, seed)?;
    let (species, species_lines) = species(cx, s.species)?;
    let clicks = clicks(cx, s.clicks, &source)?;
    let initial_cols = initial_cols(cx, s.initial_cols, &source, !clicks.is_empty())?;
    Ok(SiteSpec {
        name,
        source,
        species,
        clicks,
        initial_cols,
        sigma_target: sigma(cx, s.sigma_target, "site.sigma_target")?,
        sigma_context: sigma(cx, s.sigma_context, "site.sigma_context")?,
        line: cx.line(&span),
        species_lines,
    })
}

fn source(
    cx: &Ctx<'_>,
    s: &SiteToml,
    span: &std::ops::Range<usize>,
    name: &str,
    seed: u64,
) -> Result<SiteSource> {
    let given = ["synthetic", "rendered", "dir"].map(|k| (k, key_span(s, k)));
    let mut given = given.into_iter().filter_map(|(k, sp)| Some((k, sp?)));
    let Some((first, _)) = given.next() else {
        return Err(cx.err(
            span,
            "site",
            format!("site {name:?}: give synthetic, rendered or dir"),
        ));
    };
    if let Some((second, sp)) = given.next() {
        return Err(cx.err(
            &sp,
            &format!("site.{second}"),
            format!("give one of synthetic, rendered or dir, not both {first} and {second}"),
        ));
    }
    let seed = s.seed.as_ref().map_or(seed, |v| *v.get_ref());
    match first {
        "synthetic" => {
            refuse(cx, s, &["site_m", "image_px"], "rendered sites")?;
            Ok(SiteSource::Synthetic {
                kind: kind(cx, s.synthetic.as_ref().expect("given"), "site.synthetic")?,
                seed,
                dim: at_least(cx, &s.dim, "site.dim", 1, VIT_S_DIM)?,
                grid: at_least(cx, &s.grid, "site.grid", 3, SyntheticSpec::DEFAULT_GRID)?,
                patch_side: at_least(
                    cx,
                    &s.patch_side,
                    "site.patch_side",
                    3,
                    SyntheticSpec::DEFAULT_PATCH_SIDE,
                )?,
            })
        }
        "rendered" => {
            refuse(cx, s, &["dim", "patch_side"], "synthetic sites")?;
            rendered(cx, s, seed)
        }
        _ => directory(cx, s),
    }
}

/// The span of a `[[site]]` key that selects or shapes a source, where it is given.
fn key_span(s: &SiteToml, key: &str) -> Option<std::ops::Range<usize>> {
    match key {
        "synthetic" => s.synthetic.as_ref().map(|v| v.span()),
        "rendered" => s.rendered.as_ref().map(|v| v.span()),
        "dir" => s.dir.as_ref().map(|v| v.span()),
        "seed" => s.seed.as_ref().map(|v| v.span()),
        "dim" => s.dim.as_ref().map(|v| v.span()),
        "grid" => s.grid.as_ref().map(|v| v.span()),
        "patch_side" => s.patch_side.as_ref().map(|v| v.span()),
        "site_m" => s.site_m.as_ref().map(|v| v.span()),
        "image_px" => s.image_px.as_ref().map(|v| v.span()),
        _ => None,
    }
}

/// Refuses the first of `keys` that is given: it applies to `what` only.
fn refuse(cx: &Ctx<'_>, s: &SiteToml, keys: &[&str], what: &str) -> Result<()> {
    match keys.iter().find_map(|k| Some((k, key_span(s, k)?))) {
        Some((key, sp)) => Err(cx.err(
            &sp,
            &format!("site.{key}"),
            format!("applies to {what} only"),
        )),
        None => Ok(()),
    }
}

/// A site directory: only `dir`, which must hold a `site.toml`.
fn directory(cx: &Ctx<'_>, s: &SiteToml) -> Result<SiteSource> {
    refuse(
        cx,
        s,
        &["seed", "dim", "grid", "patch_side"],
        "synthetic sites",
    )?;
    refuse(cx, s, &["site_m", "image_px"], "rendered sites")?;
    let d = s.dir.as_ref().expect("given");
    let dir = cx.base.join(d.get_ref());
    let manifest = crate::site::manifest::SITE_TOML;
    if !dir.join(manifest).is_file() {
        return Err(cx.err(
            &d.span(),
            "site.dir",
            format!("{} is not a site directory (no {manifest})", dir.display()),
        ));
    }
    Ok(SiteSource::Dir { dir })
}

/// A rendered site's keys; its defaults are the demo's small imagery site.
fn rendered(cx: &Ctx<'_>, s: &SiteToml, seed: u64) -> Result<SiteSource> {
    let site_m = match &s.site_m {
        None => RENDERED_SITE_M,
        Some(v) if v.get_ref().is_finite() && *v.get_ref() > 0.0 => *v.get_ref(),
        Some(v) => {
            return Err(cx.err(
                &v.span(),
                "site.site_m",
                format!("{} must be a positive number of metres", v.get_ref()),
            ))
        }
    };
    Ok(SiteSource::Rendered {
        kind: kind(cx, s.rendered.as_ref().expect("given"), "site.rendered")?,
        seed,
        grid: at_least(cx, &s.grid, "site.grid", 3, RENDERED_GRID)?,
        site_m,
        image_px: at_least(cx, &s.image_px, "site.image_px", 42, RENDERED_IMAGE_PX)?,
    })
}

fn kind(cx: &Ctx<'_>, kind: &Spanned<String>, key: &str) -> Result<SiteKind> {
    SiteKind::from_name(kind.get_ref()).ok_or_else(|| {
        let known: Vec<&str> = SiteKind::ALL.iter().map(|k| k.name()).collect();
        cx.err(
            &kind.span(),
            key,
            format!("{:?}: known kinds: {}", kind.get_ref(), known.join(", ")),
        )
    })
}

fn at_least(
    cx: &Ctx<'_>,
    v: &Option<Spanned<usize>>,
    key: &str,
    min: usize,
    default: usize,
) -> Result<usize> {
    match v {
        None => Ok(default),
        Some(v) if *v.get_ref() >= min => Ok(*v.get_ref()),
        Some(v) => Err(cx.err(&v.span(), key, format!("{} must be ≥ {min}", v.get_ref()))),
    }
}

type SpeciesList = (Option<Vec<String>>, Vec<usize>);

fn species(cx: &Ctx<'_>, list: Option<Spanned<Vec<Spanned<String>>>>) -> Result<SpeciesList> {
    let Some(list) = list else {
        return Ok((None, Vec::new()));
    };
    let span = list.span();
    let list = list.into_inner();
    if list.is_empty() {
        return Err(cx.err(&span, "site.species", "the list is empty"));
    }
    let lines = list.iter().map(|v| cx.line(&v.span())).collect();
    Ok((
        Some(list.into_iter().map(|v| v.into_inner()).collect()),
        lines,
    ))
}

type ClicksTable = Option<Spanned<BTreeMap<String, Spanned<Vec<String>>>>>;

fn clicks(
    cx: &Ctx<'_>,
    table: ClicksTable,
    source: &SiteSource,
) -> Result<BTreeMap<String, Vec<PathBuf>>> {
    let mut clicks = BTreeMap::new();
    let Some(table) = table else {
        return Ok(clicks);
    };
    if matches!(source, SiteSource::Synthetic { .. }) {
        return Err(cx.err(
            &table.span(),
            "site.clicks",
            "applies to site directories only",
        ));
    }
    for (species, files) in table.into_inner() {
        let (span, files) = (files.span(), files.into_inner());
        let key = format!("site.clicks.{species}");
        if files.is_empty() {
            return Err(cx.err(&span, &key, "the list is empty"));
        }
        let mut paths = Vec::new();
        for f in files {
            let p = cx.base.join(&f);
            if !p.is_file() {
                return Err(cx.err(&span, &key, format!("{} does not exist", p.display())));
            }
            paths.push(p);
        }
        clicks.insert(species, paths);
    }
    Ok(clicks)
}

fn initial_cols(
    cx: &Ctx<'_>,
    v: Option<Spanned<Vec<usize>>>,
    source: &SiteSource,
    has_clicks: bool,
) -> Result<Option<[usize; 2]>> {
    let Some(v) = v else {
        return Ok(None);
    };
    let span = v.span();
    let bad = |why: String| cx.err(&span, "site.initial_cols", why);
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
    if let SiteSource::Synthetic { grid, .. } = source {
        if cols[1] >= *grid {
            return Err(bad(format!(
                "column {} lies outside the {grid}-column grid",
                cols[1]
            )));
        }
    }
    if has_clicks {
        return Err(bad(
            "applies to simulated clicks; this site gives clicks files".into(),
        ));
    }
    Ok(Some(cols))
}

fn sigma(cx: &Ctx<'_>, v: Option<Spanned<f64>>, key: &str) -> Result<Option<f64>> {
    match v {
        Some(s) if !(0.0..=1.0).contains(s.get_ref()) => Err(cx.err(
            &s.span(),
            key,
            format!("{} lies outside [0, 1]", s.get_ref()),
        )),
        other => Ok(other.map(|s| s.into_inner())),
    }
}
