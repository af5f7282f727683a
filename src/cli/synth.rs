//! `reefscout synth`: renders the embedded synthetic reef as a site directory of imagery
//! (orthomosaic, labels, one JPEG per cell, cameras.csv, site.toml) for the real pipeline,
//! and, with `--export`, the survey files a real survey would bring (`metashape/`).

use super::args::choice;
use crate::import::export::{render_and_export, Export, ExportSpec};
use crate::sim::SimConfig;
use crate::site::render::{render_site, Headings, RenderSpec};
use crate::site::synthetic::{SiteKind, SyntheticSpec};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Clone, clap::Args)]
pub struct SynthArgs {
    /// Which synthetic site to render (sparse, uniform, patchy or drift).
    #[arg(long, value_parser = choice::<SiteKind>())]
    pub site: SiteKind,
    /// Site directory to write (created if missing; files are overwritten).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the layout, colonies and textures (the same seed as `demo` gives the same
    /// layout and colonies).
    #[arg(long, default_value_t = SimConfig::DEFAULT_SEED)]
    pub seed: u64,
    /// Cells per side of the grid.
    #[arg(long, default_value_t = SyntheticSpec::DEFAULT_GRID)]
    pub grid: usize,
    /// Side of the site in metres.
    #[arg(long, default_value_t = SyntheticSpec::DEFAULT_SITE_M)]
    pub site_m: f64,
    /// Side of each square image in pixels (DINOv2: 518).
    #[arg(long, default_value_t = RenderSpec::DEFAULT_IMAGE_PX)]
    pub image_px: usize,
    /// Image footprint in cells per side.
    #[arg(long, default_value_t = SyntheticSpec::DEFAULT_FOOTPRINT_CELLS)]
    pub footprint_cells: usize,
    /// Largest camera position jitter along each axis, in centimetres.
    #[arg(long, default_value_t = RenderSpec::DEFAULT_JITTER_CM)]
    pub jitter_cm: f64,
    /// JPEG quality of the images (1–100).
    #[arg(long, default_value_t = RenderSpec::DEFAULT_JPEG_QUALITY)]
    pub quality: u8,
    /// Longest side of ortho_thumb.png in pixels.
    #[arg(long, default_value_t = RenderSpec::DEFAULT_THUMB_PX)]
    pub thumb_px: usize,
    /// Which way the images face: north-up, or each turned by its own heading (then
    /// cameras.csv has a heading_deg column).
    #[arg(long, value_parser = choice::<Headings>(), default_value_t = Headings::default())]
    pub headings: Headings,
    /// Also write the site as a survey's files, into SITE/metashape/: camera XML,
    /// orthomosaic and DEM GeoTIFFs, TagLab project, colour label map, CoralNet points.
    #[arg(long, value_parser = choice::<Export>())]
    pub export: Option<Export>,
}

pub fn run(args: &SynthArgs) -> anyhow::Result<()> {
    let spec = RenderSpec {
        kind: args.site,
        seed: args.seed,
        grid: args.grid,
        site_m: args.site_m,
        image_px: args.image_px,
        footprint_cells: args.footprint_cells,
        jitter_m: args.jitter_cm / 100.0,
        jpeg_quality: args.quality,
        thumb_px: args.thumb_px,
        headings: args.headings,
    };
    let start = Instant::now();
    let canvas = spec.canvas_bytes().map_err(|e| name_flag(e, args))?;
    crate::util::memory::check_estimate(
        &format!(
            "--grid {} --site-m {} --image-px {} --footprint-cells {}",
            args.grid,
            crate::error::compact_number(args.site_m.to_string()),
            args.image_px,
            args.footprint_cells
        ),
        "the orthomosaic and its label raster",
        canvas,
    )?;
    let named = |e| name_flag(e, args);
    let (r, exported) = match args.export {
        None => (render_site(&spec, &args.out).map_err(named)?, None),
        Some(Export::Metashape) => {
            let (r, x) =
                render_and_export(&spec, &ExportSpec::default(), &args.out).map_err(named)?;
            (r, Some(x))
        }
    };
    println!(
        "rendered site {} into {}: {} images of {} px, orthomosaic {} px ({:.1} px/m), {} colonies, in {:.1} s",
        args.site.name(),
        r.dir.display(),
        r.images,
        args.image_px,
        r.ortho_px,
        r.px_per_m,
        r.colonies,
        start.elapsed().as_secs_f64()
    );
    let phases: Vec<String> = r
        .timings
        .iter()
        .map(|(name, s)| format!("{name} {s:.1} s"))
        .collect();
    println!("  ({})", phases.join(", "));
    if let Some(x) = exported {
        for n in &x.notices {
            eprintln!("{n}");
        }
        println!(
            "exported the survey into {}: {} ({} cameras, {} TagLab regions, {} CoralNet points in {} images)",
            x.dir.display(),
            x.files.join(", "),
            x.cameras,
            x.regions,
            x.points,
            x.annotated_images
        );
    }
    Ok(())
}

/// A render setting's error, named by the flag and the value as the user typed them.
fn name_flag(e: crate::Error, args: &SynthArgs) -> crate::Error {
    let crate::Error::Config { field, value, why } = e else {
        return e;
    };
    let (flag, typed) = match field.as_str() {
        "grid" => ("--grid", args.grid.to_string()),
        "site_m" => (
            "--site-m",
            crate::error::compact_number(args.site_m.to_string()),
        ),
        "image_px" => ("--image-px", args.image_px.to_string()),
        "footprint_cells" => ("--footprint-cells", args.footprint_cells.to_string()),
        "jitter_m" => (
            "--jitter-cm",
            crate::error::compact_number(args.jitter_cm.to_string()),
        ),
        "jpeg_quality" => ("--quality", args.quality.to_string()),
        "thumb_px" => ("--thumb-px", args.thumb_px.to_string()),
        _ => return crate::Error::Config { field, value, why },
    };
    crate::Error::Config {
        field: flag.into(),
        value: typed,
        why,
    }
}
