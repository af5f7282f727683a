//! The evaluation's figures: the reward-curve grid (a panel per site and species, the
//! policies the paper shows together), the initial-image sensitivity figure, Fixed versus
//! Running, one figure per swept parameter (the value at t = 40 against the parameter, per
//! policy), and each site's heatmaps and monotonicity scatter. Panels reuse the reward
//! plot's style ([`super::plot`]), so a policy looks the same in every figure.

use super::plot::{draw, draw_named, ensure_font, FONT_FAMILY};
use super::record::UnitRecord;
use crate::sim::curves::RewardCurve;
use crate::survey::context::ContextMode;
use crate::Error;
use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder};
use plotters::prelude::*;
use std::path::Path;

/// One panel's side in the grids.
const PANEL: (u32, u32) = (640, 440);
/// The time of the per-parameter figures.
const T_SWEEP: usize = 40;

fn render_error(e: impl std::fmt::Display) -> Error {
    Error::input("evaluation figure", format!("rendering failed: {e}"))
}

fn encode(rgb: &[u8], w: u32, h: u32) -> crate::Result<Vec<u8>> {
    let mut png = Vec::new();
    PngEncoder::new(&mut png)
        .write_image(rgb, w, h, ExtendedColorType::Rgb8)
        .map_err(|e| Error::input("evaluation figure", format!("PNG encoding failed: {e}")))?;
    Ok(png)
}

/// Draws panels of curves on a grid of `cols` columns and writes the PNG.
fn write_panels(path: &Path, panels: &[Panel], cols: usize) -> crate::Result<()> {
    ensure_font()?;
    let cols = cols.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(cols).max(1);
    let (w, h) = (PANEL.0 * cols as u32, PANEL.1 * rows as u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(render_error)?;
        let areas = root.split_evenly((rows, cols));
        for (panel, area) in panels.iter().zip(&areas) {
            match &panel.names {
                Some(names) => draw_named(area, &panel.curves, names, &panel.title),
                None => draw(area, &panel.curves, &panel.title),
            }
            .map_err(render_error)?;
        }
        root.present().map_err(render_error)?;
    }
    super::write_atomic(path, &encode(&rgb, w, h)?)
}

/// One panel of a figure grid: its title, curves and, where the policies do not name them,
/// the curves' legend names.
struct Panel {
    title: String,
    curves: Vec<RewardCurve>,
    names: Option<Vec<String>>,
}

impl Panel {
    fn new(title: String, curves: Vec<RewardCurve>) -> Self {
        Self {
            title,
            curves,
            names: None,
        }
    }
}

/// The records at each (site, species)'s base point: initial image 0 and the first value of
/// every sweep list (records come sorted, so the first one of each pair).
fn base_points(records: &[UnitRecord]) -> Vec<&UnitRecord> {
    let mut out: Vec<&UnitRecord> = Vec::new();
    for r in records.iter().filter(|r| r.unit.init == 0) {
        if !out
            .iter()
            .any(|o| o.unit.site == r.unit.site && o.unit.species == r.unit.species)
        {
            out.push(r);
        }
    }
    out
}

fn same_point(a: &UnitRecord, b: &UnitRecord) -> bool {
    let (a, b) = (&a.unit, &b.unit);
    a.sigma_target == b.sigma_target
        && a.sigma_context == b.sigma_context
        && a.tau == b.tau
        && a.k == b.k
        && a.capacity == b.capacity
}

fn title(r: &UnitRecord) -> String {
    format!("{} site: {}", r.unit.site, r.unit.species)
}

/// The curves the paper shows together: the lawnmower and each signal once, with the
/// method's (Running) buffer where the signal uses one.
pub fn paper_set(curves: &[RewardCurve]) -> Vec<RewardCurve> {
    let mut out: Vec<RewardCurve> = Vec::new();
    for c in curves {
        match out
            .iter()
            .position(|o| o.policy.policy_name() == c.policy.policy_name())
        {
            None => out.push(c.clone()),
            Some(i) if c.policy.context == Some(ContextMode::Running) => out[i] = c.clone(),
            Some(_) => {}
        }
    }
    out
}

/// One site and species' curves under its panel title, for the reward figures.
pub struct RunCurves {
    pub title: String,
    pub curves: Vec<RewardCurve>,
}

/// The reward figure, drawn alike by `evaluate`, `demo` and `simulate`: one panel per site
/// and species, `cols` to a row, each with the lawnmower and each signal once (the Running
/// buffer where the signal uses one, as the paper's reward figure) over ±1σ bands.
pub fn write_reward_grid(path: &Path, runs: &[RunCurves], cols: usize) -> crate::Result<()> {
    let panels: Vec<Panel> = runs
        .iter()
        .map(|r| Panel::new(r.title.clone(), paper_set(&r.curves)))
        .collect();
    write_panels(path, &panels, cols)
}

/// Fixed (dashed) against Running (solid) for EC and Target+EC, one panel per site and
/// species (the paper's Fixed-versus-Running figure). Writes nothing and returns false
/// where no run has such a curve.
pub fn write_fixed_vs_running(path: &Path, runs: &[RunCurves], cols: usize) -> crate::Result<bool> {
    let panels: Vec<Panel> = runs
        .iter()
        .map(|r| {
            let curves = r
                .curves
                .iter()
                .filter(|c| {
                    let name = c.policy.policy_name();
                    (name == "target+ec" || name == "ec") && c.policy.context.is_some()
                })
                .cloned()
                .collect();
            Panel::new(format!("{}: Fixed vs Running", r.title), curves)
        })
        .collect();
    if panels.iter().all(|p| p.curves.is_empty()) {
        return Ok(false);
    }
    write_panels(path, &panels, cols)?;
    Ok(true)
}

/// Panels per row for runs in site order: the species count of the first site.
pub fn species_columns(runs: &[crate::sim::SpeciesRun]) -> usize {
    runs.iter()
        .filter(|r| runs.first().is_some_and(|f| f.site == r.site))
        .count()
        .max(1)
}

/// Writes the reward grid and the Fixed-versus-Running figure of a run of surveys
/// (`demo`, `simulate`), as `evaluate` draws them; returns the files written.
pub fn write_run_grids(dir: &Path, runs: &[crate::sim::SpeciesRun]) -> crate::Result<Vec<String>> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io("create directory", dir, e))?;
    let groups: Vec<RunCurves> = runs
        .iter()
        .map(|r| RunCurves {
            title: super::run_title(r),
            curves: r.curves.clone(),
        })
        .collect();
    let cols = species_columns(runs);
    let mut written = Vec::new();
    if groups.is_empty() {
        return Ok(written);
    }
    write_reward_grid(&dir.join("reward_grid.png"), &groups, cols)?;
    written.push("reward_grid.png".to_string());
    if write_fixed_vs_running(&dir.join("fixed_vs_running.png"), &groups, cols)? {
        written.push("fixed_vs_running.png".to_string());
    }
    Ok(written)
}

/// Writes every evaluation figure into `dir` and returns their file names.
pub fn write_evaluation_figures(dir: &Path, records: &[UnitRecord]) -> crate::Result<Vec<String>> {
    let mut written = Vec::new();
    let bases = base_points(records);
    if bases.is_empty() {
        return Ok(written);
    }
    let species_per_site = bases
        .iter()
        .filter(|b| b.unit.site == bases[0].unit.site)
        .count();
    let cols = species_per_site.max(1);

    let groups: Vec<RunCurves> = bases
        .iter()
        .map(|r| {
            Ok(RunCurves {
                title: title(r),
                curves: r.reward_curves()?,
            })
        })
        .collect::<crate::Result<_>>()?;
    write_reward_grid(&dir.join("reward_grid.png"), &groups, cols)?;
    written.push("reward_grid.png".to_string());

    // Target+EC (Running where present) under each initial image.
    let mut sens = Vec::new();
    for b in &bases {
        let (mut curves, mut names) = (Vec::new(), Vec::new());
        for r in records.iter().filter(|r| {
            r.unit.site == b.unit.site && r.unit.species == b.unit.species && same_point(r, b)
        }) {
            let cs = paper_set(&r.reward_curves()?);
            if let Some(c) = cs
                .into_iter()
                .find(|c| c.policy.policy_name() == "target+ec")
            {
                curves.push(c);
                names.push(format!("initial image {}", r.unit.init));
            }
        }
        if curves.len() > 1 {
            sens.push(Panel {
                title: format!("{}: Target+EC", title(b)),
                curves,
                names: Some(names),
            });
        }
    }
    if !sens.is_empty() {
        write_panels(&dir.join("sensitivity.png"), &sens, cols)?;
        written.push("sensitivity.png".to_string());
    }

    if write_fixed_vs_running(&dir.join("fixed_vs_running.png"), &groups, cols)? {
        written.push("fixed_vs_running.png".to_string());
    }

    // One figure per swept parameter.
    type Getter = fn(&UnitRecord) -> f64;
    let params: [(&str, Getter); 5] = [
        ("sigma_target", |r| r.unit.sigma_target),
        ("sigma_context", |r| r.unit.sigma_context),
        ("tau", |r| r.unit.tau as f64),
        ("k", |r| r.unit.k as f64),
        ("capacity", |r| r.unit.capacity as f64),
    ];
    for (i, (name, get)) in params.iter().enumerate() {
        let mut values: Vec<f64> = records.iter().map(get).collect();
        values.sort_by(f64::total_cmp);
        values.dedup();
        if values.len() < 2 {
            continue;
        }
        // Vary this parameter; hold the others at each pair's base point.
        let others = |r: &UnitRecord, b: &UnitRecord| {
            params
                .iter()
                .enumerate()
                .all(|(j, (_, g))| j == i || g(r) == g(b))
        };
        let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
        for &v in &values {
            let mut sums: Vec<(String, f64, usize)> = Vec::new();
            for b in &bases {
                for r in records.iter().filter(|r| {
                    r.unit.site == b.unit.site
                        && r.unit.species == b.unit.species
                        && r.unit.init == 0
                        && get(r) == v
                        && others(r, b)
                }) {
                    for c in &r.curves {
                        let label = if c.context == "none" {
                            c.policy.clone()
                        } else {
                            format!("{} ({})", c.policy, c.context)
                        };
                        match sums.iter_mut().find(|s| s.0 == label) {
                            Some(s) => {
                                s.1 += c.mean_pct[T_SWEEP];
                                s.2 += 1;
                            }
                            None => sums.push((label, c.mean_pct[T_SWEEP], 1)),
                        }
                    }
                }
            }
            for (label, sum, n) in sums {
                let point = (v, sum / n as f64);
                match series.iter_mut().find(|s| s.0 == label) {
                    Some(s) => s.1.push(point),
                    None => series.push((label, vec![point])),
                }
            }
        }
        let file = format!("sweep_{name}.png");
        write_sweep(&dir.join(&file), name, &series)?;
        written.push(file);
    }

    for b in &bases {
        super::heatmap::write_cell_figures(dir, &b.species_run()?, None)?;
        written.push(format!("heatmap_{}_{}.png", b.unit.site, b.unit.species));
        written.push(format!("scatter_{}_{}.png", b.unit.site, b.unit.species));
    }
    Ok(written)
}

/// The per-parameter figure: the value at t = 40 (mean over sites and species) against the
/// parameter, one line per policy.
fn write_sweep(path: &Path, name: &str, series: &[(String, Vec<(f64, f64)>)]) -> crate::Result<()> {
    ensure_font()?;
    let (w, h) = (900u32, 600u32);
    let xs: Vec<f64> = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.0))
        .collect();
    let (lo, hi) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let pad = ((hi - lo) * 0.05).max(1e-6);
    let palette = [
        RGBColor(90, 90, 90),
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(214, 39, 40),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(render_error)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("% of target sampled at t={T_SWEEP} against {name}"),
                (FONT_FAMILY, 24),
            )
            .margin(18)
            .x_label_area_size(52)
            .y_label_area_size(64)
            .build_cartesian_2d((lo - pad)..(hi + pad), 0f64..100f64)
            .map_err(render_error)?;
        chart
            .configure_mesh()
            .x_desc(name)
            .y_desc(format!("% of target sampled at t={T_SWEEP}"))
            .axis_desc_style((FONT_FAMILY, 18))
            .label_style((FONT_FAMILY, 15))
            .draw()
            .map_err(render_error)?;
        for (i, (label, points)) in series.iter().enumerate() {
            let colour = palette[i % palette.len()];
            chart
                .draw_series(LineSeries::new(points.clone(), colour.stroke_width(3)))
                .map_err(render_error)?
                .label(label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
                });
            chart
                .draw_series(points.iter().map(|&p| Circle::new(p, 4, colour.filled())))
                .map_err(render_error)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT_FAMILY, 14))
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(160, 160, 160))
            .draw()
            .map_err(render_error)?;
        root.present().map_err(render_error)?;
    }
    super::write_atomic(path, &encode(&rgb, w, h)?)
}
