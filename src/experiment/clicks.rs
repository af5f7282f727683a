//! The operator's clicks file (`simulate --exemplars`, `online --exemplars`, and what the
//! label page saves): an image by name and its patches, or pixel clicks mapped through the
//! store's resize and centre crop.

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
}

/// Reads a clicks file and maps it onto the site: the image by name, pixel clicks through the
/// store's resize and centre crop onto patch indices (duplicates merged, order kept).
pub fn read_clicks(path: &Path, site: &SiteDir, size: u32, patch: u32) -> Result<Clicks> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("read", path, e))?;
    let file: ClicksFile = serde_json::from_str(&text)
        .map_err(|e| Error::format(path, format!("not a clicks file: {e}")))?;
    let image = site
        .cameras
        .iter()
        .position(|c| c.image == file.image)
        .ok_or_else(|| {
            Error::format(
                path,
                format!(
                    "field image: {} is not a camera of {}",
                    file.image,
                    site.cameras_path.display()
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
            let img_path = site.image_dir.join(&file.image);
            let (w, h) = {
                let img = load_image(&img_path)?;
                (img.width(), img.height())
            };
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
    let grid_patches = ((size / patch) * (size / patch)) as usize;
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
