//! Per-cell figures of one site and species, as in the paper: heatmaps of the ground truth
//! and of the target and environment-context detections per cell (beside an orthomosaic
//! thumbnail where the site has one), and the monotonicity scatter of the normalised context
//! score against the normalised target score with its least-squares slope. They show *why* a
//! policy moves the way it does: whether the context signal points toward the target.
//!
//! The heatmaps show detections (patch counts after the argmax), which is what the planner
//! follows. The scatter uses the detection *scores* (mean thresholded cosine-max over the
//! cell, before the argmax): after the argmax, a patch taken by the target cannot count as
//! context, which would make the counts anti-correlated wherever the target is dense.

use std::path::Path;

use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder, RgbImage};
use plotters::prelude::*;
use plotters::style::RGBColor;

use super::plot::{ensure_font, FONT_FAMILY};
use crate::sim::SpeciesRun;
use crate::Error;

/// Side of one heatmap panel in pixels.
const PANEL: u32 = 300;
const GAP: u32 = 24;
const TOP: u32 = 86;
const BOTTOM: u32 = 40;
/// Size of the square scatter figure.
const SCATTER: u32 = 640;

/// One per-cell quantity, row-major over the grid (row 0 north).
pub struct Layer<'a> {
    pub name: &'a str,
    pub unit: &'a str,
    pub values: &'a [f64],
}

/// Everything the heatmap figure shows.
pub struct CellFigure<'a> {
    pub title: &'a str,
    pub rows: usize,
    pub cols: usize,
    /// The orthomosaic, north-up, drawn first when present.
    pub thumbnail: Option<&'a RgbImage>,
    pub layers: Vec<Layer<'a>>,
    /// A cell outlined on every panel (the clicked target image's cell).
    pub marked: Option<usize>,
}

/// A least-squares line `y = intercept + slope·x`, with Pearson's r.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Fit {
    pub slope: f64,
    pub intercept: f64,
    pub r: f64,
    pub n: usize,
}

/// Ordinary least squares of `y` on `x`; `None` with fewer than two points or where `x` is
/// constant.
pub fn least_squares(x: &[f64], y: &[f64]) -> Option<Fit> {
    let n = x.len().min(y.len());
    if n < 2 {
        return None;
    }
    let mx = x[..n].iter().sum::<f64>() / n as f64;
    let my = y[..n].iter().sum::<f64>() / n as f64;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x[..n].iter().zip(&y[..n]) {
        sxx += (a - mx) * (a - mx);
        sxy += (a - mx) * (b - my);
        syy += (b - my) * (b - my);
    }
    if sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    let r = if syy > 0.0 {
        sxy / (sxx * syy).sqrt()
    } else {
        0.0
    };
    Some(Fit {
        slope,
        intercept: my - slope * mx,
        r,
        n,
    })
}

/// Each value divided by the largest (all zeros stay zeros).
pub fn normalised(values: &[f64]) -> Vec<f64> {
    let max = values.iter().copied().fold(0.0f64, f64::max);
    values
        .iter()
        .map(|&v| if max > 0.0 { v / max } else { 0.0 })
        .collect()
}

/// A perceptually ordered colour for `t` in 0..=1 (a viridis-like ramp).
fn ramp(t: f64) -> RGBColor {
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.0, [68.0, 1.0, 84.0]),
        (0.25, [59.0, 82.0, 139.0]),
        (0.5, [33.0, 145.0, 140.0]),
        (0.75, [94.0, 201.0, 98.0]),
        (1.0, [253.0, 231.0, 37.0]),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let i = STOPS.iter().rposition(|s| s.0 <= t).unwrap_or(0).min(3);
    let (t0, a) = STOPS[i];
    let (t1, b) = STOPS[i + 1];
    let f = (t - t0) / (t1 - t0);
    let c = |k: usize| (a[k] + (b[k] - a[k]) * f).round() as u8;
    RGBColor(c(0), c(1), c(2))
}

fn render_error(e: impl std::fmt::Display) -> Error {
    Error::input("cell figure", format!("rendering failed: {e}"))
}

fn encode(rgb: &[u8], w: u32, h: u32) -> crate::Result<Vec<u8>> {
    let mut png = Vec::new();
    PngEncoder::new(&mut png)
        .write_image(rgb, w, h, ExtendedColorType::Rgb8)
        .map_err(|e| Error::input("cell figure", format!("PNG encoding failed: {e}")))?;
    Ok(png)
}

fn check_layers(fig: &CellFigure<'_>) -> crate::Result<()> {
    let cells = fig.rows * fig.cols;
    if cells == 0 {
        return Err(Error::input("cell figure", "the grid has no cells"));
    }
    for layer in &fig.layers {
        if layer.values.len() != cells {
            return Err(Error::input(
                format!("cell figure layer {}", layer.name),
                format!("{} values for {cells} cells", layer.values.len()),
            ));
        }
        if layer.values.iter().any(|v| !v.is_finite()) {
            return Err(Error::input(
                format!("cell figure layer {}", layer.name),
                "holds a NaN or infinite value",
            ));
        }
    }
    Ok(())
}

/// Renders the heatmap figure: one square panel per layer (after the thumbnail), each scaled
/// to its own maximum, which its caption gives. Returns the encoded PNG.
pub fn heatmap_png(fig: &CellFigure<'_>) -> crate::Result<Vec<u8>> {
    check_layers(fig)?;
    ensure_font()?;
    let panels = fig.layers.len() as u32 + u32::from(fig.thumbnail.is_some());
    let width = GAP + panels.max(1) * (PANEL + GAP);
    let height = TOP + PANEL + BOTTOM;
    let mut rgb = vec![0u8; (width * height * 3) as usize];
    // Where each panel's square lies, in pixels.
    let origin = |k: u32| ((GAP + k * (PANEL + GAP)) as i32, TOP as i32);
    let (rows, cols) = (fig.rows, fig.cols);
    let cell_px = (PANEL as f64 / rows.max(cols) as f64).max(1.0);
    let (pw, ph) = (
        (cell_px * cols as f64).round() as i32,
        (cell_px * rows as f64).round() as i32,
    );
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(render_error)?;
        let title = TextStyle::from((FONT_FAMILY, 22).into_font()).color(&BLACK);
        root.draw_text(fig.title, &title, (GAP as i32, 12))
            .map_err(render_error)?;
        let caption = TextStyle::from((FONT_FAMILY, 15).into_font()).color(&BLACK);
        let mut k = 0;
        if fig.thumbnail.is_some() {
            let (x, y) = origin(0);
            root.draw_text("orthomosaic", &caption, (x, y - 24))
                .map_err(render_error)?;
            k = 1;
        }
        for layer in &fig.layers {
            let (x0, y0) = origin(k);
            let max = layer.values.iter().copied().fold(0.0f64, f64::max);
            let text = format!("{} (max {} {})", layer.name, fmt_value(max), layer.unit);
            root.draw_text(&text, &caption, (x0, y0 - 24))
                .map_err(render_error)?;
            for (cell, &v) in layer.values.iter().enumerate() {
                let (r, c) = ((cell / cols) as f64, (cell % cols) as f64);
                let a = (x0 + (c * cell_px) as i32, y0 + (r * cell_px) as i32);
                let b = (
                    x0 + ((c + 1.0) * cell_px) as i32,
                    y0 + ((r + 1.0) * cell_px) as i32,
                );
                let t = if max > 0.0 { v / max } else { 0.0 };
                root.draw(&Rectangle::new([a, b], ramp(t).filled()))
                    .map_err(render_error)?;
            }
            k += 1;
        }
        if let Some(cell) = fig.marked.filter(|&c| c < rows * cols) {
            let (r, c) = ((cell / cols) as f64, (cell % cols) as f64);
            for k in 0..panels {
                let (x0, y0) = origin(k);
                let a = (x0 + (c * cell_px) as i32 - 1, y0 + (r * cell_px) as i32 - 1);
                let b = (
                    x0 + ((c + 1.0) * cell_px) as i32 + 1,
                    y0 + ((r + 1.0) * cell_px) as i32 + 1,
                );
                root.draw(&Rectangle::new([a, b], RED.stroke_width(2)))
                    .map_err(render_error)?;
            }
        }
        let note = TextStyle::from((FONT_FAMILY, 13).into_font()).color(&RGBColor(90, 90, 90));
        root.draw_text(
            "north up; each panel scaled to its own maximum; red: the clicked target image's cell",
            &note,
            (GAP as i32, (TOP + PANEL + 14) as i32),
        )
        .map_err(render_error)?;
        root.present().map_err(render_error)?;
    }
    if let Some(thumb) = fig.thumbnail {
        let (x0, y0) = origin(0);
        blit_scaled(
            &mut rgb, width, thumb, x0 as u32, y0 as u32, pw as u32, ph as u32,
        );
    }
    encode(&rgb, width, height)
}

/// Nearest-neighbour copy of `src` into the `w × h` rectangle at `(x0, y0)` of `dst`.
fn blit_scaled(dst: &mut [u8], dst_w: u32, src: &RgbImage, x0: u32, y0: u32, w: u32, h: u32) {
    let (sw, sh) = src.dimensions();
    if sw == 0 || sh == 0 {
        return;
    }
    for y in 0..h {
        let sy = ((y as u64 * sh as u64) / h.max(1) as u64) as u32;
        for x in 0..w {
            let sx = ((x as u64 * sw as u64) / w.max(1) as u64) as u32;
            let p = src.get_pixel(sx.min(sw - 1), sy.min(sh - 1)).0;
            let at = (((y0 + y) * dst_w + x0 + x) * 3) as usize;
            if at + 3 <= dst.len() {
                dst[at..at + 3].copy_from_slice(&p);
            }
        }
    }
}

fn fmt_value(v: f64) -> String {
    if v >= 100.0 || v.fract() == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.2}")
    }
}

/// Renders the monotonicity scatter: one point per cell at (normalised target score,
/// normalised context score), with the least-squares line and its slope in the caption.
pub fn scatter_png(
    title: &str,
    target: &[f64],
    context: &[f64],
) -> crate::Result<(Vec<u8>, Option<Fit>)> {
    if target.len() != context.len() {
        return Err(Error::input(
            "scatter",
            format!(
                "{} target and {} context values",
                target.len(),
                context.len()
            ),
        ));
    }
    if target.iter().chain(context).any(|v| !v.is_finite()) {
        return Err(Error::input("scatter", "holds a NaN or infinite value"));
    }
    ensure_font()?;
    let (x, y) = (normalised(target), normalised(context));
    let fit = least_squares(&x, &y);
    let mut rgb = vec![0u8; (SCATTER * SCATTER * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (SCATTER, SCATTER)).into_drawing_area();
        root.fill(&WHITE).map_err(render_error)?;
        let caption = match fit {
            Some(f) => format!("{title}: slope {:.2}, r {:.2}, n {}", f.slope, f.r, f.n),
            None => format!("{title}: slope undefined (target score constant)"),
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(caption, (FONT_FAMILY, 18))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(56)
            .build_cartesian_2d(-0.02f64..1.02f64, -0.02f64..1.02f64)
            .map_err(render_error)?;
        chart
            .configure_mesh()
            .x_desc("target detection score per cell (normalised)")
            .y_desc("context detection score per cell (normalised)")
            .axis_desc_style((FONT_FAMILY, 16))
            .label_style((FONT_FAMILY, 13))
            .max_light_lines(1)
            .bold_line_style(RGBColor(220, 220, 220))
            .light_line_style(RGBColor(245, 245, 245))
            .draw()
            .map_err(render_error)?;
        let dot = RGBColor(31, 119, 180).mix(0.45).filled();
        chart
            .draw_series(x.iter().zip(&y).map(|(&a, &b)| Circle::new((a, b), 3, dot)))
            .map_err(render_error)?;
        if let Some(f) = fit {
            let line = [(0.0, f.intercept), (1.0, f.intercept + f.slope)];
            chart
                .draw_series(LineSeries::new(line, RGBColor(214, 39, 40).stroke_width(3)))
                .map_err(render_error)?;
        }
        root.present().map_err(render_error)?;
    }
    Ok((encode(&rgb, SCATTER, SCATTER)?, fit))
}

/// Writes `heatmap_<site>_<species>.png` and `scatter_<site>_<species>.png` for one run into
/// `dir`, and returns the scatter's fit.
pub fn write_cell_figures(
    dir: &Path,
    run: &SpeciesRun,
    thumbnail: Option<&RgbImage>,
) -> crate::Result<Option<Fit>> {
    let maps = &run.maps;
    let target: Vec<f64> = maps.target.iter().map(|&v| v as f64).collect();
    let context: Vec<f64> = maps.context.iter().map(|&v| v as f64).collect();
    let target_score = &maps.target_score;
    let context_score = &maps.context_score;
    let title = super::run_title(run);
    let fig = CellFigure {
        title: &title,
        rows: maps.rows,
        cols: maps.cols,
        thumbnail,
        layers: vec![
            Layer {
                name: "ground truth",
                unit: "px",
                values: &maps.gt,
            },
            Layer {
                name: "target detections",
                unit: "patches",
                values: &target,
            },
            Layer {
                name: "EC detections",
                unit: "patches",
                values: &context,
            },
        ],
        marked: maps.clicked_cell,
    };
    let stem = format!("{}_{}", run.site, run.species);
    super::write_atomic(
        &dir.join(format!("heatmap_{stem}.png")),
        &heatmap_png(&fig)?,
    )?;
    let (png, fit) = scatter_png(&title, target_score, context_score)?;
    super::write_atomic(&dir.join(format!("scatter_{stem}.png")), &png)?;
    Ok(fit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn least_squares_recovers_a_line_and_refuses_constant_x() {
        let x = [0.0, 1.0, 2.0, 3.0];
        let y: Vec<f64> = x.iter().map(|v| 0.5 + 2.0 * v).collect();
        let f = least_squares(&x, &y).unwrap();
        assert!((f.slope - 2.0).abs() < 1e-12 && (f.intercept - 0.5).abs() < 1e-12);
        assert!((f.r - 1.0).abs() < 1e-12);
        assert!(least_squares(&[1.0, 1.0], &[0.0, 3.0]).is_none());
        let noisy = least_squares(&x, &[1.0, 0.0, 1.0, 0.0]).unwrap();
        assert!(noisy.slope < 0.0 && noisy.r < 0.0);
    }

    #[test]
    fn heatmap_draws_values_in_their_cells() {
        // 2×3 grid: only cell (1, 2) is non-zero, so it gets the top colour.
        let values = [0.0, 0.0, 0.0, 0.0, 0.0, 7.0];
        let thumb = RgbImage::from_pixel(8, 8, image::Rgb([255, 0, 255]));
        let fig = CellFigure {
            title: "test",
            rows: 2,
            cols: 3,
            thumbnail: Some(&thumb),
            layers: vec![Layer {
                name: "gt",
                unit: "px",
                values: &values,
            }],
            marked: None,
        };
        let png = heatmap_png(&fig).unwrap();
        let img = image::load_from_memory(&png).unwrap().to_rgb8();
        let cell = PANEL as f64 / 3.0;
        let x0 = (GAP + PANEL + GAP) as f64;
        let at = |r: f64, c: f64| {
            img.get_pixel(
                (x0 + (c + 0.5) * cell) as u32,
                (TOP as f64 + (r + 0.5) * cell) as u32,
            )
            .0
        };
        let top = ramp(1.0);
        let bottom = ramp(0.0);
        assert_eq!(at(1.0, 2.0), [top.0, top.1, top.2]);
        assert_eq!(at(0.0, 0.0), [bottom.0, bottom.1, bottom.2]);
        // The thumbnail is copied into the first panel.
        assert_eq!(img.get_pixel(GAP + 10, TOP + 10).0, [255, 0, 255]);
    }

    #[test]
    fn mismatched_layers_are_refused() {
        let fig = CellFigure {
            title: "bad",
            rows: 2,
            cols: 2,
            thumbnail: None,
            layers: vec![Layer {
                name: "target",
                unit: "patches",
                values: &[1.0],
            }],
            marked: None,
        };
        let err = heatmap_png(&fig).unwrap_err().to_string();
        assert!(
            err.contains("target") && err.contains("1 values for 4 cells"),
            "{err}"
        );
    }

    #[test]
    fn scatter_reports_the_fit() {
        let t = [0.0, 2.0, 4.0, 8.0];
        let c = [1.0, 2.0, 3.0, 5.0];
        let (png, fit) = scatter_png("s", &t, &c).unwrap();
        assert!(png.starts_with(b"\x89PNG"));
        let f = fit.unwrap();
        let direct = least_squares(&normalised(&t), &normalised(&c)).unwrap();
        assert_eq!(f, direct);
        assert!(f.slope > 0.0);
    }
}
