//! The reward figure: for one site and species, the percent of target sampled against time
//! (percent of the lawnmower's length), one line per policy and context with a ±1σ band, as in
//! the paper's reward plot. Curves are compared by eye far more easily than in a table.
//!
//! The figure is rendered in memory with plotters' bitmap backend and encoded as PNG with
//! `image`; the font is embedded (DejaVu Sans, see `assets/fonts/`) so rendering does not
//! depend on the fonts of the machine it runs on.

use std::path::Path;
use std::sync::OnceLock;

use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle, RGBColor};

use crate::sim::curves::RewardCurve;
use crate::survey::context::ContextMode;
use crate::survey::policy::PolicyId;
use crate::Error;

/// Width of the figure in pixels.
pub const WIDTH: u32 = 900;
/// Height of the figure in pixels.
pub const HEIGHT: u32 = 600;

/// The embedded font, registered with plotters under the family name [`FONT_FAMILY`].
static DEJAVU_SANS: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
pub(crate) const FONT_FAMILY: &str = "sans-serif";

/// Registers the embedded font once per process.
pub(crate) fn ensure_font() -> crate::Result<()> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| register_font(FONT_FAMILY, FontStyle::Normal, DEJAVU_SANS).is_ok());
    if ok {
        Ok(())
    } else {
        Err(Error::input(
            "reward plot",
            "embedded font DejaVuSans.ttf does not parse",
        ))
    }
}

/// Colour of a policy: fixed for the known policies, so the same policy looks the same in
/// every figure; other names draw from a spare palette by position.
fn policy_colour(policy: &str, spare: &mut usize) -> RGBColor {
    match policy {
        "lawnmower" => RGBColor(90, 90, 90),
        "target" => RGBColor(31, 119, 180),
        "ec" => RGBColor(255, 127, 14),
        "target+ec" => RGBColor(44, 160, 44),
        "segmentation" => RGBColor(148, 103, 189),
        "segmentation+target" => RGBColor(214, 39, 40),
        _ => {
            const SPARE: [RGBColor; 4] = [
                RGBColor(140, 86, 75),
                RGBColor(227, 119, 194),
                RGBColor(188, 189, 34),
                RGBColor(23, 190, 207),
            ];
            let c = SPARE[*spare % SPARE.len()];
            *spare += 1;
            c
        }
    }
}

/// Legend text of a curve: the policy, with its context buffer where it has one.
fn label(curve: &RewardCurve) -> String {
    match curve.policy.context {
        None => curve.policy.policy_name(),
        Some(ctx) => format!("{} ({})", curve.policy.policy_name(), ctx.name()),
    }
}

fn render_error(e: impl std::fmt::Display) -> Error {
    Error::input("reward plot", format!("rendering failed: {e}"))
}

/// Draws `curves` (normally those of one site and species) as a 900×600 PNG: x is time as a
/// percent of the lawnmower's length, y the percent of target sampled, both 0–100. Each curve
/// is a line over a ±1σ band in its policy's colour; `fixed` context buffers are dashed,
/// `running` and context-free policies solid, the study variants of `running` dotted. Returns the encoded PNG.
///
/// Fails if a curve holds a non-finite value or its mean and std lengths differ.
pub fn reward_plot_png(curves: &[RewardCurve], title: &str) -> crate::Result<Vec<u8>> {
    for c in curves {
        let what = || {
            format!(
                "reward curve {}/{}/{}/{}",
                c.site,
                c.species,
                c.policy.policy_name(),
                c.policy.context_name()
            )
        };
        if c.mean_pct.len() != c.std_pct.len() {
            return Err(Error::input(
                what(),
                format!("{} means but {} stds", c.mean_pct.len(), c.std_pct.len()),
            ));
        }
        if c.mean_pct.iter().chain(&c.std_pct).any(|v| !v.is_finite()) {
            return Err(Error::input(what(), "holds a NaN or infinite value"));
        }
    }
    ensure_font()?;

    let mut rgb = vec![0u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (WIDTH, HEIGHT)).into_drawing_area();
        draw(&root, curves, title).map_err(render_error)?;
        root.present().map_err(render_error)?;
    }

    let mut png = Vec::new();
    PngEncoder::new(&mut png)
        .write_image(&rgb, WIDTH, HEIGHT, ExtendedColorType::Rgb8)
        .map_err(|e| Error::input("reward plot", format!("PNG encoding failed: {e}")))?;
    Ok(png)
}

pub(crate) type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;
pub(crate) type DrawResult =
    Result<(), DrawingAreaErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>>;

pub(crate) fn draw(root: &Area<'_>, curves: &[RewardCurve], title: &str) -> DrawResult {
    let names: Vec<String> = curves.iter().map(label).collect();
    draw_named(root, curves, &names, title)
}

/// [`draw`] with each curve's legend text given; a name that is not a known policy draws
/// from the spare palette (the initial-image sensitivity figure names its curves so).
pub(crate) fn draw_named(
    root: &Area<'_>,
    curves: &[RewardCurve],
    names: &[String],
    title: &str,
) -> DrawResult {
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FONT_FAMILY, 26))
        .margin(18)
        .x_label_area_size(52)
        .y_label_area_size(64)
        .build_cartesian_2d(0f64..100f64, 0f64..100f64)?;

    chart
        .configure_mesh()
        .x_desc("time (% of lawnmower length)")
        .y_desc("% of target sampled")
        .axis_desc_style((FONT_FAMILY, 18))
        .label_style((FONT_FAMILY, 15))
        .x_labels(11)
        .y_labels(11)
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .max_light_lines(1)
        .bold_line_style(RGBColor(215, 215, 215))
        .light_line_style(RGBColor(242, 242, 242))
        .axis_style(RGBColor(80, 80, 80))
        .draw()?;

    let mut spare = 0;
    let colours: Vec<RGBColor> = curves
        .iter()
        .zip(names)
        .map(|(c, name)| {
            let key = if *name == label(c) {
                c.policy.policy_name()
            } else {
                name.clone()
            };
            policy_colour(&key, &mut spare)
        })
        .collect();
    let clamp = |v: f64| v.clamp(0.0, 100.0);

    // Bands first, so every line is drawn on top of every band.
    for (c, colour) in curves.iter().zip(&colours) {
        if c.std_pct.iter().all(|&s| s == 0.0) {
            continue;
        }
        let upper = c
            .mean_pct
            .iter()
            .zip(&c.std_pct)
            .enumerate()
            .map(|(t, (m, s))| (t as f64, clamp(m + s)));
        let lower = c
            .mean_pct
            .iter()
            .zip(&c.std_pct)
            .enumerate()
            .rev()
            .map(|(t, (m, s))| (t as f64, clamp(m - s)));
        let outline: Vec<(f64, f64)> = upper.chain(lower).collect();
        chart.draw_series(std::iter::once(Polygon::new(
            outline,
            colour.mix(0.18).filled(),
        )))?;
    }

    for ((c, &colour), name) in curves.iter().zip(&colours).zip(names) {
        let points: Vec<(f64, f64)> = c
            .mean_pct
            .iter()
            .enumerate()
            .map(|(t, &m)| (t as f64, clamp(m)))
            .collect();
        // Fixed dashed, Running solid, the study variants of Running dotted.
        let dash = match c.policy.context {
            Some(ContextMode::Fixed) => Some((9, 6)),
            Some(ContextMode::RunningNovel | ContextMode::RunningKeep) => Some((3, 4)),
            _ => None,
        };
        let style = colour.stroke_width(if c.policy == PolicyId::LAWNMOWER {
            2
        } else {
            3
        });
        let drawn = match dash {
            Some((on, off)) => chart.draw_series(DashedLineSeries::new(points, on, off, style))?,
            None => chart.draw_series(LineSeries::new(points, style))?,
        };
        // The legend swatch: three segments, touching for solid lines, apart for dashed
        // (two long) and dotted (three short) ones.
        let segments: [(i32, i32); 3] = match dash {
            None => [(0, 8), (8, 16), (16, 24)],
            Some((9, _)) => [(0, 11), (16, 27), (27, 27)],
            Some(_) => [(0, 5), (10, 15), (20, 25)],
        };
        drawn.label(name.clone()).legend(move |(x, y)| {
            let style = colour.stroke_width(3);
            let seg = |(a, b): (i32, i32)| PathElement::new(vec![(a, 0), (b, 0)], style);
            EmptyElement::at((x, y)) + seg(segments[0]) + seg(segments[1]) + seg(segments[2])
        });
    }

    if !curves.is_empty() {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .margin(14)
            .legend_area_size(36)
            .label_font((FONT_FAMILY, 15))
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(160, 160, 160))
            .draw()?;
    }
    Ok(())
}

/// Renders [`reward_plot_png`] and writes it to `path` with [`super::write_atomic`].
pub fn write_reward_plot(path: &Path, curves: &[RewardCurve], title: &str) -> crate::Result<()> {
    let png = reward_plot_png(curves, title)?;
    super::write_atomic(path, &png)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::curves::TIME_POINTS;

    /// Curves shaped like the paper's: greedy policies rise fast and saturate, the lawnmower
    /// climbs linearly.
    pub(crate) fn sample_curves() -> Vec<RewardCurve> {
        let mk = |policy: &str, context: &str, rate: f64, spread: f64| RewardCurve {
            site: "palau".into(),
            species: "acropora".into(),
            policy: PolicyId::from_columns(policy, context).unwrap(),
            mean_pct: (0..TIME_POINTS)
                .map(|t| {
                    let t = t as f64 / 100.0;
                    if rate == 0.0 {
                        100.0 * t
                    } else {
                        100.0 * (1.0 - (-rate * t).exp()) / (1.0 - (-rate).exp())
                    }
                })
                .collect(),
            std_pct: (0..TIME_POINTS)
                .map(|t| spread * (std::f64::consts::PI * t as f64 / 100.0).sin())
                .collect(),
            trials: if rate == 0.0 { 1 } else { 20 },
        };
        vec![
            mk("lawnmower", "none", 0.0, 0.0),
            mk("target", "fixed", 2.0, 6.0),
            mk("ec", "fixed", 1.2, 5.0),
            mk("ec", "running", 1.6, 5.0),
            mk("target+ec", "fixed", 3.0, 5.0),
            mk("target+ec", "running", 4.0, 4.0),
            mk("segmentation", "none", 2.5, 7.0),
            mk("segmentation+target", "fixed", 3.5, 6.0),
        ]
    }

    #[test]
    fn png_decodes_with_right_size_and_content() {
        let png = reward_plot_png(&sample_curves(), "palau — acropora").unwrap();
        let img = image::load_from_memory_with_format(&png, image::ImageFormat::Png)
            .unwrap()
            .to_rgb8();
        assert_eq!(img.dimensions(), (WIDTH, HEIGHT));
        let first = *img.get_pixel(0, 0);
        assert!(img.pixels().any(|p| *p != first), "image is uniform");
        // The policies' colours appear (the lines are drawn in them exactly).
        let has = |c: RGBColor| img.pixels().any(|p| p.0 == [c.0, c.1, c.2]);
        assert!(has(RGBColor(44, 160, 44)), "target+ec green missing");
        assert!(
            has(RGBColor(214, 39, 40)),
            "segmentation+target red missing"
        );

        if let Ok(dir) = std::env::var("REEFSCOUT_PLOT_DIR") {
            std::fs::write(Path::new(&dir).join("reward_plot_test.png"), &png).unwrap();
        }
    }

    #[test]
    fn empty_curves_still_render_axes() {
        let png = reward_plot_png(&[], "empty").unwrap();
        let img = image::load_from_memory(&png).unwrap();
        assert_eq!((img.width(), img.height()), (WIDTH, HEIGHT));
    }

    #[test]
    fn non_finite_values_are_refused() {
        let mut curves = sample_curves();
        curves[1].mean_pct[10] = f64::NAN;
        let err = reward_plot_png(&curves, "bad").unwrap_err().to_string();
        assert!(err.contains("palau/acropora/target/fixed"), "{err}");
    }

    #[test]
    fn write_reward_plot_writes_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("reward.png");
        write_reward_plot(&path, &sample_curves(), "palau — acropora").unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"));
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
