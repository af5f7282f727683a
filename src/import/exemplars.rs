//! CoralNet's point annotations turned into the operator's clicks files of a site
//! (`reefscout import coralnet`), because the points a survey already has are exemplars the
//! survey can start from. Points are not masks: this is no ground truth.
//!
//! What it writes, per species (a label code's species from `--label-map`, else the code
//! itself, through the one slug rule):
//! - `SITE/clicks/<species>/<image>.json`, one file per image holding that species' points,
//!   `{"image": <the camera's image name>, "pixels": [[x, y], …]}` with x = `Column` and
//!   y = `Row` — the format `--exemplars`, `[site.clicks]` and the label page read. The
//!   folder is staged and swapped into place whole;
//! - `SITE/clicks/<species>.json`, the default clicks file: a copy of the image's file with
//!   the most points inside the model's crop (ties: the first in `cameras.csv`).
//!
//! A point counts when its pixel's centre falls in the model's centre crop at `embed`'s
//! default size ([`EmbedConfig::DEFAULT_SIZE`], as [`pixel_to_patch`] maps it, on the
//! image's size after its EXIF orientation); the others are dropped and counted. Points on
//! images that are not cameras of the site are dropped and counted by image.

use crate::embed::preprocess::{pixel_to_patch, PATCH_SIZE};
use crate::embed::EmbedConfig;
use crate::import::coralnet::{read_annotations, read_label_map};
use crate::import::names::slug;
use crate::site::manifest::SiteDir;
use crate::util::atomic::write_atomic;
use crate::util::folder::StagedFolder;
use crate::{Error, Result};
use image::ImageDecoder;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// What `reefscout import coralnet` was asked for.
#[derive(Debug, Clone)]
pub struct CoralnetImport {
    pub annotations: PathBuf,
    pub site: PathBuf,
    pub label_map: Option<PathBuf>,
}

/// One species' clicks files.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeciesClicks {
    pub species: String,
    /// Images with at least one point inside the crop.
    pub images: usize,
    /// Points kept.
    pub points: usize,
    /// The default file's image and its points.
    pub default_image: String,
    pub default_points: usize,
    /// Whether a default file was there before (the label page saves there too).
    pub replaced_default: bool,
}

/// What an import of annotations did.
#[derive(Debug, Clone, PartialEq)]
pub struct CoralnetSummary {
    pub clicks_dir: PathBuf,
    pub species: Vec<SpeciesClicks>,
    /// Points outside the model's crop, dropped.
    pub outside_crop: usize,
    /// Images named in the annotations that are no camera of the site, with their points.
    pub unknown_images: Vec<(String, usize)>,
}

/// Writes the clicks files of `cfg.annotations` into the site.
pub fn import_coralnet(
    cfg: &CoralnetImport,
    notice: &mut dyn FnMut(String),
) -> Result<CoralnetSummary> {
    let site = SiteDir::load_layout(&cfg.site)?;
    let clicks_dir = site.dir.join("clicks");
    let mut inputs: Vec<&Path> = vec![&cfg.annotations];
    if let Some(m) = &cfg.label_map {
        inputs.push(m);
    }
    crate::util::paths::check_folder_output("--site", &clicks_dir, &inputs)?;
    let points = read_annotations(&cfg.annotations)?;
    let codes = match &cfg.label_map {
        Some(m) => read_label_map(m)?,
        None => BTreeMap::new(),
    };

    // Camera images by name, file name and stem.
    let mut by_name: HashMap<&str, usize> = HashMap::new();
    let mut by_stem: HashMap<&str, Vec<usize>> = HashMap::new();
    for (i, c) in site.cameras.iter().enumerate() {
        by_name.insert(c.image.as_str(), i);
        if let Some((stem, _)) = c.image.rsplit_once('.') {
            by_stem.entry(stem).or_default().push(i);
        }
    }
    let camera_of = |name: &str| -> Option<usize> {
        let base = name.rsplit(['/', '\\']).next().unwrap_or(name);
        by_name
            .get(name)
            .or_else(|| by_name.get(base))
            .copied()
            .or_else(|| match by_stem.get(base).map(Vec::as_slice) {
                Some([one]) => Some(*one),
                _ => None,
            })
    };

    let mut slugs: HashMap<String, String> = HashMap::new();
    let mut sizes: HashMap<usize, (u32, u32)> = HashMap::new();
    let mut unknown: BTreeMap<String, usize> = BTreeMap::new();
    let mut outside_crop = 0usize;
    // species → camera index → pixels.
    let mut kept: BTreeMap<String, BTreeMap<usize, Vec<[f64; 2]>>> = BTreeMap::new();
    for p in &points {
        let Some(cam) = camera_of(&p.image) else {
            *unknown.entry(p.image.clone()).or_default() += 1;
            continue;
        };
        let species = match slugs.get(&p.label) {
            Some(s) => s.clone(),
            None => {
                let name = codes.get(&p.label).unwrap_or(&p.label);
                let s = slug(name).map_err(|e| {
                    let file = match codes.get(&p.label) {
                        Some(_) => cfg.label_map.as_deref().unwrap_or(&cfg.annotations),
                        None => &cfg.annotations,
                    };
                    Error::format(file, format!("label {:?}: {e}", p.label))
                })?;
                slugs.insert(p.label.clone(), s.clone());
                s
            }
        };
        let (w, h) = match sizes.get(&cam) {
            Some(&s) => s,
            None => {
                let s = oriented_size(&site.image_dir.join(&site.cameras[cam].image))?;
                sizes.insert(cam, s);
                s
            }
        };
        let (x, y) = (p.x.floor() + 0.5, p.y.floor() + 0.5);
        if pixel_to_patch(w, h, EmbedConfig::DEFAULT_SIZE, PATCH_SIZE, x, y).is_none() {
            outside_crop += 1;
            continue;
        }
        kept.entry(species)
            .or_default()
            .entry(cam)
            .or_default()
            .push([p.x, p.y]);
    }
    if kept.is_empty() {
        return Err(Error::format(
            &cfg.annotations,
            format!(
                "no point lies inside the model's crop of a camera image of {} ({} points, {} outside the crop, {} on images that are not cameras of the site)",
                site.cameras_path.display(),
                points.len(),
                outside_crop,
                unknown.values().sum::<usize>()
            ),
        ));
    }

    // Everything is known: write.
    std::fs::create_dir_all(&clicks_dir)
        .map_err(|e| Error::io("create directory", &clicks_dir, e))?;
    let mut species = Vec::with_capacity(kept.len());
    for (name, images) in &kept {
        let staged = StagedFolder::begin(&clicks_dir.join(name), notice)?;
        let mut best: Option<(usize, usize)> = None;
        for (&cam, pixels) in images {
            let image = &site.cameras[cam].image;
            let json = clicks_json(image, pixels);
            let file = staged.path().join(format!("{image}.json"));
            if let Some(parent) = file.parent() {
                std::fs::create_dir_all(parent)
                    .map_err(|e| Error::io("create directory", parent, e))?;
            }
            write_atomic(&file, json.as_bytes())?;
            if best.is_none_or(|(_, n)| pixels.len() > n) {
                best = Some((cam, pixels.len()));
            }
        }
        staged.commit()?;
        let (cam, n) = best.expect("a species has an image");
        let image = &site.cameras[cam].image;
        let default = clicks_dir.join(format!("{name}.json"));
        let replaced_default = default.exists();
        write_atomic(&default, clicks_json(image, &images[&cam]).as_bytes())?;
        species.push(SpeciesClicks {
            species: name.clone(),
            images: images.len(),
            points: images.values().map(Vec::len).sum(),
            default_image: image.clone(),
            default_points: n,
            replaced_default,
        });
    }
    Ok(CoralnetSummary {
        clicks_dir,
        species,
        outside_crop,
        unknown_images: unknown.into_iter().collect(),
    })
}

fn clicks_json(image: &str, pixels: &[[f64; 2]]) -> String {
    let v = serde_json::json!({ "image": image, "pixels": pixels });
    serde_json::to_string_pretty(&v).expect("JSON of plain values") + "\n"
}

/// An image's size as displayed (after its EXIF orientation), from its header.
fn oriented_size(path: &Path) -> Result<(u32, u32)> {
    crate::util::inputs::check_regular_file(
        path,
        "image",
        crate::embed::preprocess::MAX_FILE_BYTES,
    )?;
    let bad =
        |e: image::ImageError| Error::format(path, format!("cannot read the image header: {e}"));
    let mut reader = image::ImageReader::open(path)
        .map_err(|e| Error::io("open image", path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io("read image", path, e))?;
    reader.limits(crate::util::inputs::decoder_limits());
    let mut decoder = reader.into_decoder().map_err(bad)?;
    let (w, h) = decoder.dimensions();
    let turned = matches!(
        decoder.orientation().map_err(bad)?,
        image::metadata::Orientation::Rotate90
            | image::metadata::Orientation::Rotate270
            | image::metadata::Orientation::Rotate90FlipH
            | image::metadata::Orientation::Rotate270FlipH
    );
    Ok(if turned { (h, w) } else { (w, h) })
}
