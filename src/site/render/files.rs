//! The raster files of a site directory (`ortho.png`, `labels.png`, `ortho_thumb.png`)
//! and its `site.toml`.

use super::{habitat_label, Geometry, RenderSpec, SPECIES_LABELS};
use crate::site::synthetic::{Habitat, SPECIES};
use crate::util::atomic::write_atomic;
use crate::{Error, Result};
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use std::fmt::Write as _;
use std::path::Path;

/// The grid extent of a canvas with `channels` channels.
pub(super) fn crop(geo: &Geometry, canvas: &[u8], channels: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(geo.n * geo.n * channels);
    for j in geo.margin..geo.margin + geo.n {
        let start = (j * geo.side + geo.margin) * channels;
        out.extend_from_slice(&canvas[start..start + geo.n * channels]);
    }
    out
}

pub(super) fn png(
    path: &Path,
    pixels: &[u8],
    w: usize,
    h: usize,
    colour: ExtendedColorType,
) -> Result<()> {
    let mut bytes = Vec::new();
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Adaptive)
        .write_image(pixels, w as u32, h as u32, colour)
        .map_err(|e| Error::format(path, format!("cannot encode PNG: {e}")))?;
    write_atomic(path, &bytes)
}

/// `ortho.png` and `labels.png` over the grid extent, and `ortho_thumb.png`.
pub(super) fn write_rasters(
    spec: &RenderSpec,
    geo: &Geometry,
    rgb: &[u8],
    labels: &[u8],
    out: &Path,
) -> Result<()> {
    let n = geo.n;
    let ortho = crop(geo, rgb, 3);
    png(
        &out.join("labels.png"),
        &crop(geo, labels, 1),
        n,
        n,
        ExtendedColorType::L8,
    )?;
    let thumb_side = n.min(spec.thumb_px) as u32;
    let full = image::RgbImage::from_raw(n as u32, n as u32, ortho)
        .ok_or_else(|| Error::input("orthomosaic", "buffer does not match its size"))?;
    let thumb = image::imageops::thumbnail(&full, thumb_side, thumb_side);
    png(
        &out.join("ortho_thumb.png"),
        thumb.as_raw(),
        thumb_side as usize,
        thumb_side as usize,
        ExtendedColorType::Rgb8,
    )?;
    png(
        &out.join("ortho.png"),
        full.as_raw(),
        n,
        n,
        ExtendedColorType::Rgb8,
    )
}

pub(super) fn site_toml(spec: &RenderSpec) -> String {
    let mut t = String::new();
    let turned = match spec.headings {
        super::Headings::NorthUp => String::new(),
        h => format!(" --headings {}", h.name()),
    };
    let _ = writeln!(
        t,
        "# Rendered by `reefscout synth --site {} --seed {}{turned}`.",
        spec.kind.name(),
        spec.seed
    );
    let _ = writeln!(t, "name = \"{}\"\n", spec.kind.name());
    let _ = writeln!(t, "[grid]\norigin = [0.0, 0.0]");
    let _ = writeln!(t, "cell_size = {:?}", spec.site_m / spec.grid as f64);
    let _ = writeln!(t, "cols = {}\nrows = {}\n", spec.grid, spec.grid);
    let _ = writeln!(
        t,
        "[images]\ncameras = \"cameras.csv\"\ndir = \"images\"\nthumbnail = \"ortho_thumb.png\"\n"
    );
    let _ = writeln!(
        t,
        "[ground_truth]\nlabels = \"labels.png\"\n\n[ground_truth.species]"
    );
    for (name, v) in SPECIES.iter().zip(SPECIES_LABELS) {
        let _ = writeln!(t, "{name} = {v}");
    }
    let _ = writeln!(t, "\n[ground_truth.habitats]");
    for h in Habitat::ALL {
        let _ = writeln!(t, "{} = {}", h.name(), habitat_label(h));
    }
    let hard: Vec<String> = Habitat::ALL
        .iter()
        .filter(|h| h.is_hard())
        .map(|&h| habitat_label(h))
        .chain(SPECIES_LABELS)
        .map(|v| v.to_string())
        .collect();
    let _ = writeln!(
        t,
        "\n# Hard habitats, and the colonies, which cover hard bottom.\n[ground_truth.substrate]\nhard = [{}]",
        hard.join(", ")
    );
    t
}
