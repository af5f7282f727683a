//! The operator's clicks file (`simulate --exemplars`, `online --exemplars`, an experiment's
//! `[site.clicks]`, and what the label page saves): an image by name and its patches, or pixel
//! clicks mapped through the store's resize and centre crop. The page also records the
//! thresholds it showed (`sigma`) and the image's file (`file`); both are information for the
//! reader of the file and change no run: the σ a run uses is its `--sigma` or its sweep's.

use crate::embed::preprocess::{load_image, pixel_to_patch};
use crate::site::manifest::SiteDir;
use crate::survey::clicks::Clicks;
use crate::{Error, Result};
use std::path::Path;

/// The `--exemplars` file.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ClicksFile {
    image: String,
    #[serde(default)]
    pixels: Option<Vec<[f64; 2]>>,
    #[serde(default)]
    patches: Option<Vec<usize>>,
    /// `[σ_target, σ_context]` the clicks were made at: checked for its shape, never used.
    #[serde(default, rename = "sigma")]
    _sigma: Option<[f32; 2]>,
    /// The image's file, as the label page found it: never used.
    #[serde(default, rename = "file")]
    _file: Option<String>,
}

/// Reads a clicks file and maps it onto the site: the image by name, pixel clicks through the
/// store's resize and centre crop onto patch indices (duplicates merged, order kept).
pub fn read_clicks(path: &Path, site: &SiteDir, size: u32, patch: u32) -> Result<Clicks> {
    let text = crate::util::inputs::read_text(path, "clicks file")?;
    let images: Vec<&str> = site.cameras.iter().map(|c| c.image.as_str()).collect();
    parse_clicks(
        path,
        &text,
        &images,
        &site.cameras_path,
        size,
        patch,
        |name| {
            let img = load_image(&site.image_dir.join(name))?;
            Ok((img.width(), img.height()))
        },
    )
}

/// The pure part of [`read_clicks`] (what the fuzz target drives): `text` is the file at
/// `path`, `images` the site's camera image names in order (from `cameras_path`), and
/// `dims(name)` an image's size in pixels, asked only for pixel clicks.
pub fn parse_clicks(
    path: &Path,
    text: &str,
    images: &[&str],
    cameras_path: &Path,
    size: u32,
    patch: u32,
    dims: impl FnOnce(&str) -> Result<(u32, u32)>,
) -> Result<Clicks> {
    let file: ClicksFile = serde_json::from_str(text)
        .map_err(|e| Error::format(path, format!("not a clicks file: {e}")))?;
    let image = images
        .iter()
        .position(|&c| c == file.image)
        .ok_or_else(|| {
            Error::format(
                path,
                format!(
                    "field image: {} is not a camera of {}",
                    file.image,
                    cameras_path.display()
                ),
            )
        })?;
    let patches = match (file.pixels, file.patches) {
        (Some(_), Some(_)) | (None, None) => {
            return Err(Error::format(
                path,
                "give exactly one of the fields pixels and patches",
            ))
        }
        (None, Some(p)) => p,
        (Some(pixels), None) => {
            let (w, h) = dims(&file.image)?;
            let mut out = Vec::new();
            for (k, [x, y]) in pixels.into_iter().enumerate() {
                let q = pixel_to_patch(w, h, size, patch, x.floor() + 0.5, y.floor() + 0.5)
                    .ok_or_else(|| {
                        Error::format(
                            path,
                            format!(
                                "field pixels[{k}] = [{x}, {y}] falls outside the {size}×{size} \
                                 centre crop of {} ({w}×{h})",
                                file.image
                            ),
                        )
                    })?;
                if !out.contains(&q) {
                    out.push(q);
                }
            }
            out
        }
    };
    // Checked: the sizes come from a store's metadata, so a zero or huge one must not panic.
    let side = size.checked_div(patch).unwrap_or(0) as usize;
    let grid_patches = side.saturating_mul(side);
    if patches.is_empty() {
        return Err(Error::format(path, "field patches: no patch is selected"));
    }
    if let Some(q) = patches.iter().find(|&&q| q >= grid_patches) {
        return Err(Error::format(
            path,
            format!("field patches: {q} is not a patch of a {grid_patches}-patch image"),
        ));
    }
    Ok(Clicks { image, patches })
}
