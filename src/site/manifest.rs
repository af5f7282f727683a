//! A surveyed site on disk: `site.toml`, `cameras.csv` and a label raster, loaded and
//! validated into the grid, the cameras, each cell's candidate images and the ground truth.
//!
//! The directory format:
//! - `site.toml`: `name`; `[grid] origin = [x, y], cell_size, cols, rows` (site frame: x
//!   east, y north, `origin` the grid's south-west corner, metres); `[images] cameras, dir`;
//!   `[ground_truth] labels` and `[ground_truth.species] name = label value`; optional
//!   `[ground_truth.substrate] hard = [label values]` (the labels that count as hard
//!   substrate for the Segmentation baseline; without it no patch is hard), optional
//!   `[ground_truth.habitats] name = label value` (names of the other labels, for reports),
//!   optional `[ground_truth.display] name = "Display Name"` (how reports name a species or
//!   habitat whose name is a slug), optional `[georef] crs = "EPSG:<code>" or WKT, offset =
//!   [E, N]` (site metres plus the offset are the CRS's coordinates), and optional
//!   `[embeddings] store` (default `embeddings.safetensors`). Paths are relative to the site
//!   directory. Species are ordered by label value.
//! - `cameras.csv`: header `image,x,y,footprint_m`, or `image,x,y,footprint_m,heading_deg`;
//!   one image per row, its centre in site metres, the ground side of its square footprint
//!   and the bearing of its top edge, degrees clockwise from the site's +y (0, north-up,
//!   without the column). For images that are not square, `footprint_m` is the ground side
//!   of the centre-cropped square the model sees. Fields are plain (no quotes); an image
//!   name cannot hold a comma.
//! - the label raster: 8-bit greyscale covering exactly the grid extent, north-up. Pixel
//!   (px, py) of a W×H raster belongs to cell (⌊py·rows/H⌋, ⌊px·cols/W⌋).
//!
//! Inside, positions use the crate's frame (x east, y south, origin at the grid's north-west
//! corner), as [`Grid::centre`] does. A cell is a coverage hole when the Euclidean distance
//! from its centre to its candidate image's centre exceeds half that image's footprint.

use super::heading::{image_to_site, normalise_heading, site_to_image};
use super::{candidate_images, Covering, Grid, ImageMeta, Site};
use crate::store::PatchStore;
use crate::{Error, Result};
use rayon::prelude::*;
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// The manifest's file name inside a site directory.
pub const SITE_TOML: &str = "site.toml";
/// Where the embedding store lives when `[embeddings] store` is not given.
pub const DEFAULT_STORE: &str = "embeddings.safetensors";
/// The exact header `cameras.csv` must start with, for north-up images.
pub const CAMERAS_HEADER: &str = "image,x,y,footprint_m";
/// The header of a `cameras.csv` that gives each image's heading.
pub const CAMERAS_HEADER_HEADING: &str = "image,x,y,footprint_m,heading_deg";

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SiteToml {
    name: Option<String>,
    grid: GridToml,
    #[serde(default)]
    images: ImagesToml,
    ground_truth: Option<GroundTruthToml>,
    #[serde(default)]
    embeddings: EmbeddingsToml,
    georef: Option<GeorefToml>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GeorefToml {
    crs: String,
    offset: [f64; 2],
}

/// Where the site frame lies on the Earth: site metres (x, y) plus `offset` are
/// coordinates of `crs`.
#[derive(Debug, Clone, PartialEq)]
pub struct Georef {
    /// `EPSG:<code>` or a WKT string.
    pub crs: String,
    pub offset: (f64, f64),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridToml {
    origin: [f64; 2],
    cell_size: f64,
    cols: i64,
    rows: i64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct ImagesToml {
    cameras: String,
    dir: String,
    /// An orthomosaic thumbnail (north-up, covering the grid) for the reports.
    thumbnail: Option<String>,
}

impl Default for ImagesToml {
    fn default() -> Self {
        Self {
            cameras: "cameras.csv".into(),
            dir: "images".into(),
            thumbnail: None,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GroundTruthToml {
    #[serde(default = "default_labels")]
    labels: String,
    species: BTreeMap<String, i64>,
    #[serde(default)]
    substrate: Option<SubstrateToml>,
    #[serde(default)]
    habitats: BTreeMap<String, i64>,
    /// Display names of species and habitats, where they differ from the slug.
    #[serde(default)]
    display: BTreeMap<String, String>,
}

impl GroundTruthToml {
    /// What a site without `[ground_truth]` has: nothing.
    fn absent() -> Self {
        Self {
            labels: default_labels(),
            species: BTreeMap::new(),
            substrate: None,
            habitats: BTreeMap::new(),
            display: BTreeMap::new(),
        }
    }
}

fn default_labels() -> String {
    "labels.png".into()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SubstrateToml {
    hard: Vec<i64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct EmbeddingsToml {
    store: String,
}

impl Default for EmbeddingsToml {
    fn default() -> Self {
        Self {
            store: DEFAULT_STORE.into(),
        }
    }
}

/// One row of `cameras.csv`, in the site frame (x east, y north).
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub image: String,
    pub x: f64,
    pub y: f64,
    pub footprint_m: f64,
    /// Bearing of the image's top edge, degrees clockwise from the site's +y, in [0, 360);
    /// 0 where `cameras.csv` has no `heading_deg` column.
    pub heading_deg: f64,
    /// Line of `cameras.csv` it came from (the header is line 1).
    pub line: usize,
}

/// The ground-truth label raster, row-major from the north-west corner.
#[derive(Debug, Clone)]
pub struct LabelRaster {
    pub path: PathBuf,
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<u8>,
}

/// Per patch ground truth of every image: species coverage and hard substrate.
#[derive(Debug, Clone, PartialEq)]
pub struct PatchTruth {
    /// Patches per side of each image.
    pub side: usize,
    /// `[images, patches, species]`, the share of the patch's label pixels, 0..=255.
    pub cover: Vec<u8>,
    /// `[images, patches]`, true where more than half the patch's pixels are hard labels.
    pub hard: Vec<bool>,
}

/// A site directory, loaded and validated.
#[derive(Debug, Clone)]
pub struct SiteDir {
    pub dir: PathBuf,
    pub name: String,
    pub grid: Grid,
    /// The grid's south-west corner in the site frame (metres).
    pub origin: (f64, f64),
    /// Cameras in `cameras.csv` order.
    pub cameras: Vec<Camera>,
    /// The cameras in the crate's frame (x east, y south from the north-west corner).
    pub images: Vec<ImageMeta>,
    /// Per cell, row-major, the index of its candidate camera.
    pub candidate: Vec<usize>,
    /// Species names ordered by label value, and their label values.
    pub species: Vec<String>,
    pub species_labels: Vec<u8>,
    /// Hard-substrate label values; `None` when `[ground_truth.substrate]` is absent.
    pub hard_labels: Option<Vec<u8>>,
    /// Names of other label values, ordered by value (reports only).
    pub habitat_labels: Vec<(String, u8)>,
    pub labels: LabelRaster,
    /// Whether `site.toml` has `[ground_truth]` (only the vehicle may go without).
    pub has_ground_truth: bool,
    pub manifest_path: PathBuf,
    pub cameras_path: PathBuf,
    pub image_dir: PathBuf,
    /// `[images] thumbnail`: an orthomosaic thumbnail for the reports, if the site has one.
    pub thumbnail: Option<PathBuf>,
    /// The embedding store's path (it need not exist yet).
    pub store_path: PathBuf,
    /// `[georef]`, where the site has one.
    pub georef: Option<Georef>,
    /// `[ground_truth.display]`: display names by species or habitat name.
    pub display: BTreeMap<String, String>,
}

/// A toml deserialisation error as one line naming the file and the line.
fn toml_error(path: &Path, text: &str, e: &toml::de::Error) -> Error {
    let message = e.message().replace('\n', " ");
    match e.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            Error::format(path, format!("line {line}: {message}"))
        }
        None => Error::format(path, message),
    }
}

/// The largest label raster or thumbnail file read (1 GiB).
pub const MAX_RASTER_FILE_BYTES: u64 = 1 << 30;

/// The manifest's contents, parsed and checked on their own (no other file is read).
#[derive(Debug)]
pub struct Manifest {
    toml: SiteToml,
    /// `[ground_truth]`, or an empty one where the site has none.
    ground_truth: GroundTruthToml,
    pub has_ground_truth: bool,
    pub grid: Grid,
    /// The grid's south-west corner in the site frame.
    pub origin: (f64, f64),
    /// (label value, name), ordered by label value.
    pub species: Vec<(u8, String)>,
    pub habitat_labels: Vec<(String, u8)>,
    pub hard_labels: Option<Vec<u8>>,
    pub georef: Option<Georef>,
}

/// Reads and checks `dir/site.toml` alone, no other file of the site: what a run needs to
/// know of a site (its grid, its store) before it loads it.
pub fn read_manifest(dir: &Path) -> Result<Manifest> {
    read_manifest_with(dir, true)
}

fn read_manifest_with(dir: &Path, need_ground_truth: bool) -> Result<Manifest> {
    let manifest_path = dir.join(SITE_TOML);
    let text = crate::util::inputs::read_text(&manifest_path, "file")?;
    parse_manifest_with(&manifest_path, &text, need_ground_truth)
}

impl Manifest {
    /// The embedding store's path, for the site in `dir` (it need not exist yet).
    pub fn store_path(&self, dir: &Path) -> PathBuf {
        dir.join(&self.toml.embeddings.store)
    }
}

/// Parses and checks `site.toml`'s text; `mp` names the file in errors. Pure, so the fuzz
/// targets call it.
pub fn parse_manifest(mp: &Path, text: &str) -> Result<Manifest> {
    parse_manifest_with(mp, text, true)
}

/// [`parse_manifest`], where `[ground_truth]` may be absent unless `need_ground_truth`.
pub fn parse_manifest_with(mp: &Path, text: &str, need_ground_truth: bool) -> Result<Manifest> {
    let mut toml: SiteToml = toml::from_str(text).map_err(|e| toml_error(mp, text, &e))?;
    let has_ground_truth = toml.ground_truth.is_some();
    if need_ground_truth && !has_ground_truth {
        return Err(Error::format(
            mp,
            "section [ground_truth] is missing: rewards need a label raster and species",
        ));
    }
    let ground_truth = toml
        .ground_truth
        .take()
        .unwrap_or_else(GroundTruthToml::absent);
    let bad = |field: &str, v: &dyn std::fmt::Display, why: &str| {
        Error::format(mp, format!("field {field} = {v}: {why}"))
    };

    let g = &toml.grid;
    for (i, v) in g.origin.iter().enumerate() {
        if !v.is_finite() {
            return Err(bad(
                &format!("grid.origin[{i}]"),
                v,
                "must be a finite number",
            ));
        }
    }
    if !(g.cell_size.is_finite() && g.cell_size > 0.0) {
        return Err(bad(
            "grid.cell_size",
            &g.cell_size,
            "must be a finite number > 0",
        ));
    }
    let count = |field: &str, v: i64| -> Result<usize> {
        usize::try_from(v)
            .ok()
            .filter(|&n| (1..=MAX_GRID_SIDE).contains(&n))
            .ok_or_else(|| {
                bad(
                    field,
                    &v,
                    &format!("must be a whole number ≥ 1 and ≤ {MAX_GRID_SIDE}"),
                )
            })
    };
    let grid = Grid {
        rows: count("grid.rows", g.rows)?,
        cols: count("grid.cols", g.cols)?,
        cell_m: g.cell_size,
    };
    let origin = (g.origin[0], g.origin[1]);
    let extent = |n: usize| origin.0.abs().max(origin.1.abs()) + n as f64 * grid.cell_m;
    if !extent(grid.rows.max(grid.cols)).is_finite() {
        return Err(bad(
            "grid.cell_size",
            &g.cell_size,
            "makes the grid's extent overflow",
        ));
    }

    if let Some(n) = toml.name.as_ref().filter(|n| !n.trim().is_empty()) {
        check_name(mp, "name", n)?;
    }
    // Species ordered by label value; every label value names one class.
    let gt = &ground_truth;
    for name in gt.species.keys() {
        check_name(mp, &format!("ground_truth.species.{name:?}"), name)?;
    }
    for name in gt.habitats.keys() {
        check_name(mp, &format!("ground_truth.habitats.{name:?}"), name)?;
    }
    if has_ground_truth && gt.species.is_empty() {
        return Err(Error::format(
            mp,
            "field ground_truth.species: names no species (add `name = label value`)",
        ));
    }
    let mut species: Vec<(u8, String)> = Vec::new();
    let mut named: HashMap<u8, String> = HashMap::new();
    // Each label value names one species or habitat.
    let mut claim = |field: String, v: i64| -> Result<u8> {
        let value = label_value(mp, &field, v)?;
        if let Some(other) = named.insert(value, field.clone()) {
            return Err(bad(
                &field,
                &v,
                &format!("label value already used by {other}"),
            ));
        }
        Ok(value)
    };
    for (name, &v) in &gt.species {
        species.push((
            claim(format!("ground_truth.species.{name}"), v)?,
            name.clone(),
        ));
    }
    species.sort();
    let mut habitat_labels: Vec<(String, u8)> = Vec::new();
    for (name, &v) in &gt.habitats {
        let value = claim(format!("ground_truth.habitats.{name}"), v)?;
        habitat_labels.push((name.clone(), value));
    }
    habitat_labels.sort_by_key(|&(_, v)| v);
    for (name, display) in &gt.display {
        if !gt.species.contains_key(name) && !gt.habitats.contains_key(name) {
            return Err(Error::format(
                mp,
                format!("field ground_truth.display.{name}: names no species or habitat of [ground_truth]"),
            ));
        }
        if display.trim().is_empty() || display.chars().any(char::is_control) {
            return Err(bad(
                &format!("ground_truth.display.{name}"),
                &format!("{display:?}"),
                "must be a non-empty name on one line",
            ));
        }
    }
    let georef = match &toml.georef {
        None => None,
        Some(g) => {
            if g.crs.trim().is_empty() {
                return Err(bad(
                    "georef.crs",
                    &"\"\"",
                    "names no CRS (EPSG:<code> or WKT)",
                ));
            }
            for (i, v) in g.offset.iter().enumerate() {
                if !v.is_finite() {
                    return Err(bad(
                        &format!("georef.offset[{i}]"),
                        v,
                        "must be a finite number",
                    ));
                }
            }
            Some(Georef {
                crs: g.crs.trim().to_string(),
                offset: (g.offset[0], g.offset[1]),
            })
        }
    };
    let hard_labels = match &gt.substrate {
        None => None,
        Some(s) => Some(
            s.hard
                .iter()
                .enumerate()
                .map(|(i, &v)| label_value(mp, &format!("ground_truth.substrate.hard[{i}]"), v))
                .collect::<Result<Vec<u8>>>()?,
        ),
    };
    Ok(Manifest {
        toml,
        ground_truth,
        has_ground_truth,
        grid,
        origin,
        species,
        habitat_labels,
        hard_labels,
        georef,
    })
}

/// Site and species names become parts of output file names (`reward_<site>_<species>.png`),
/// so a name that could leave the output folder or break a line is refused: one holding `/`,
/// `\\`, a control character (a line break, NUL…), or that is empty, `.` or `..`. Commas and
/// quotes are fine (the CSV quotes them).
pub fn check_name(mp: &Path, field: &str, name: &str) -> Result<()> {
    let why = if name.trim().is_empty() {
        Some("is empty")
    } else if name == "." || name == ".." {
        Some("is a directory name")
    } else if name.contains(['/', '\\']) {
        Some("holds a path separator")
    } else if name.chars().any(char::is_control) {
        Some("holds a control character (a line break, tab or NUL)")
    } else {
        None
    };
    match why {
        Some(why) => Err(Error::format(
            mp,
            format!("field {field} = {name:?} {why}; it names output files"),
        )),
        None => Ok(()),
    }
}

/// The most rows or columns a grid may have (a 4096 × 4096 grid is 16.8 M cells).
pub const MAX_GRID_SIDE: usize = 4096;

/// A label value from the manifest, named by its field.
fn label_value(path: &Path, field: &str, v: i64) -> Result<u8> {
    u8::try_from(v).map_err(|_| {
        Error::format(
            path,
            format!("field {field} = {v}: a label value must be in 0..=255 (8-bit labels)"),
        )
    })
}

impl SiteDir {
    /// Loads `dir/site.toml`, its cameras and its label raster, validating each. The image
    /// files themselves are not opened; see [`SiteDir::check_images`].
    pub fn load(dir: &Path) -> Result<SiteDir> {
        Self::load_with(dir, true)
    }

    /// Loads a site for the vehicle, which needs no ground truth: `[ground_truth]` may be
    /// absent, and then the site has no species, labels or substrate.
    pub fn load_layout(dir: &Path) -> Result<SiteDir> {
        Self::load_with(dir, false)
    }

    fn load_with(dir: &Path, need_ground_truth: bool) -> Result<SiteDir> {
        let manifest_path = dir.join(SITE_TOML);
        let manifest = read_manifest_with(dir, need_ground_truth)?;
        let store_path = manifest.store_path(dir);
        let Manifest {
            toml,
            ground_truth,
            has_ground_truth,
            grid,
            origin,
            species,
            habitat_labels,
            hard_labels,
            georef,
        } = manifest;
        let gt = &ground_truth;
        let cameras_path = dir.join(&toml.images.cameras);
        let cameras = read_cameras(&cameras_path, &grid, origin)?;
        let labels = if has_ground_truth {
            read_labels(&dir.join(&gt.labels), &grid)?
        } else {
            LabelRaster {
                path: dir.join(&gt.labels),
                width: 0,
                height: 0,
                pixels: Vec::new(),
            }
        };

        let extent_y = origin.1 + grid.rows as f64 * grid.cell_m;
        let images: Vec<ImageMeta> = cameras
            .iter()
            .map(|c| ImageMeta {
                centre: (c.x - origin.0, extent_y - c.y),
                footprint: (c.footprint_m, c.footprint_m),
                heading_deg: c.heading_deg,
            })
            .collect();
        let name = match &toml.name {
            Some(n) if !n.trim().is_empty() => n.clone(),
            _ => {
                let n = dir
                    .file_name()
                    .map_or_else(|| "site".into(), |n| n.to_string_lossy().into_owned());
                check_name(&manifest_path, "name (absent, so the directory's name)", &n)?;
                n
            }
        };
        if let Some(t) = &toml.images.thumbnail {
            if !dir.join(t).is_file() {
                return Err(Error::format(
                    &manifest_path,
                    format!(
                        "field images.thumbnail: {} is not a file",
                        dir.join(t).display()
                    ),
                ));
            }
        }
        Ok(SiteDir {
            dir: dir.to_path_buf(),
            name,
            candidate: candidate_images(&grid, &images),
            grid,
            origin,
            cameras,
            images,
            species: species.iter().map(|(_, n)| n.clone()).collect(),
            species_labels: species.iter().map(|&(v, _)| v).collect(),
            hard_labels,
            habitat_labels,
            labels,
            has_ground_truth,
            cameras_path,
            image_dir: dir.join(&toml.images.dir),
            thumbnail: toml.images.thumbnail.as_ref().map(|t| dir.join(t)),
            store_path,
            manifest_path,
            georef,
            display: ground_truth.display.clone(),
        })
    }

    /// The name to show for a species or habitat: its display name, else itself.
    pub fn display_name<'n>(&'n self, name: &'n str) -> &'n str {
        self.display.get(name).map_or(name, String::as_str)
    }

    /// Index of a species by name, or an error naming the manifest and the known species.
    pub fn species_index(&self, name: &str) -> Result<usize> {
        self.species.iter().position(|s| s == name).ok_or_else(|| {
            Error::format(
                &self.manifest_path,
                format!(
                    "field ground_truth.species: no species {name:?} (the site has {})",
                    self.species.join(", ")
                ),
            )
        })
    }

    /// Per label value, its pixel count over the raster.
    pub fn label_counts(&self) -> [u64; 256] {
        let mut counts = [0u64; 256];
        for &v in &self.labels.pixels {
            counts[v as usize] += 1;
        }
        counts
    }

    /// Per species, its label pixel count over the site.
    pub fn gt_total(&self) -> Vec<u64> {
        let counts = self.label_counts();
        self.species_labels
            .iter()
            .map(|&v| counts[v as usize])
            .collect()
    }

    /// Ground-truth area `[cells, species]`: each species' label pixels in each cell.
    pub fn gt_area(&self) -> Vec<f64> {
        let lut = self.species_lut();
        let (w, h) = (self.labels.width, self.labels.height);
        let (rows, cols, s) = (self.grid.rows, self.grid.cols, self.species.len());
        let col_of: Vec<usize> = (0..w).map(|px| px * cols / w).collect();
        let mut area = vec![0u64; self.grid.cells() * s];
        for (py, line) in self.labels.pixels.chunks_exact(w).enumerate() {
            let row = py * rows / h;
            for (px, &v) in line.iter().enumerate() {
                if let Some(sp) = lut[v as usize] {
                    area[(row * cols + col_of[px]) * s + sp] += 1;
                }
            }
        }
        area.into_iter().map(|a| a as f64).collect()
    }

    /// Cells (row-major indices) whose candidate image's centre is more than half its
    /// footprint away from the cell's centre (Euclidean distance).
    pub fn hole_cells(&self) -> Vec<usize> {
        (0..self.grid.cells())
            .filter(|&cell| {
                let (x, y) = self.grid.centre(self.grid.cell(cell));
                let im = &self.images[self.candidate[cell]];
                let d = ((im.centre.0 - x).powi(2) + (im.centre.1 - y).powi(2)).sqrt();
                d > im.footprint.0 / 2.0
            })
            .collect()
    }

    /// Warnings that do not stop a site from loading: species that never occur in the
    /// labels, and a missing hard-substrate list.
    pub fn warnings(&self) -> Vec<String> {
        let counts = self.label_counts();
        let mut out: Vec<String> = self
            .species
            .iter()
            .zip(&self.species_labels)
            .filter(|(_, &v)| counts[v as usize] == 0)
            .map(|(name, v)| {
                format!(
                    "species {name} (label {v}) never occurs in {}",
                    self.labels.path.display()
                )
            })
            .collect();
        if self.hard_labels.is_none() {
            out.push(format!(
                "{} has no [ground_truth.substrate] hard list: no patch counts as hard substrate",
                self.manifest_path.display()
            ));
        }
        out.extend(self.undeclared_labels_warning(&counts));
        out.extend(self.read_thumbnail().err().map(Self::thumbnail_warning));
        out
    }

    /// The orthomosaic thumbnail, decoded within the image limits, where the site has one.
    pub fn read_thumbnail(&self) -> Result<Option<image::DynamicImage>> {
        let Some(t) = &self.thumbnail else {
            return Ok(None);
        };
        crate::util::inputs::check_regular_file(t, "thumbnail", MAX_RASTER_FILE_BYTES)?;
        let bytes = std::fs::read(t).map_err(|e| Error::io("read", t, e))?;
        decode_limited(t, &bytes, "thumbnail").map(Some)
    }

    /// What [`SiteDir::read_thumbnail`]'s error means for a run: it goes on without it.
    pub fn thumbnail_warning(e: Error) -> String {
        format!("{e}; the figures go without it")
    }

    /// Label values that occur in the raster but that `site.toml` declares nowhere (as a
    /// species, a habitat or a hard label; 0 is taken as unlabelled), with their pixel
    /// counts: many of them usually mean a lossy-compressed (JPEG-like) mask.
    fn undeclared_labels_warning(&self, counts: &[u64; 256]) -> Option<String> {
        let mut declared = [false; 256];
        declared[0] = true;
        for &v in self
            .species_labels
            .iter()
            .chain(self.habitat_labels.iter().map(|(_, v)| v))
            .chain(self.hard_labels.iter().flatten())
        {
            declared[v as usize] = true;
        }
        let stray: Vec<(usize, u64)> = (0..256)
            .filter(|&v| !declared[v] && counts[v] > 0)
            .map(|v| (v, counts[v]))
            .collect();
        if stray.is_empty() {
            return None;
        }
        let total: u64 = stray.iter().map(|&(_, c)| c).sum();
        let mut listed: Vec<String> = stray
            .iter()
            .take(8)
            .map(|(v, c)| format!("{v} ({c} px)"))
            .collect();
        if stray.len() > 8 {
            listed.push(format!("… {} values in all", stray.len()));
        }
        Some(format!(
            "{}: {total} of {} pixels carry label values that {} does not declare: {}; a lossy-compressed mask?",
            self.labels.path.display(),
            self.labels.pixels.len(),
            SITE_TOML,
            listed.join(", ")
        ))
    }

    /// Checks that every camera's image file exists in the image directory.
    pub fn check_images(&self) -> Result<()> {
        let missing: Vec<&Camera> = self
            .cameras
            .iter()
            .filter(|c| !self.image_dir.join(&c.image).is_file())
            .collect();
        if missing.is_empty() {
            return Ok(());
        }
        let names: Vec<String> = missing
            .iter()
            .take(5)
            .map(|c| {
                format!(
                    "{} ({} line {})",
                    c.image,
                    self.cameras_path.display(),
                    c.line
                )
            })
            .collect();
        let more = if missing.len() > 5 { ", …" } else { "" };
        Err(Error::format(
            &self.image_dir,
            format!(
                "{} of {} camera images are missing: {}{more}",
                missing.len(),
                self.cameras.len(),
                names.join(", ")
            ),
        ))
    }

    /// For each camera, the index of its image in an embedding store's image list; an error
    /// naming the store and the images it lacks.
    pub fn store_order(&self, store_images: &[String], store_path: &Path) -> Result<Vec<usize>> {
        let mut index: HashMap<&str, usize> = HashMap::new();
        for (i, name) in store_images.iter().enumerate() {
            index.entry(name.as_str()).or_insert(i);
        }
        let mut order = Vec::with_capacity(self.cameras.len());
        let mut missing = Vec::new();
        for c in &self.cameras {
            match index.get(c.image.as_str()) {
                Some(&i) => order.push(i),
                None => missing.push(c.image.as_str()),
            }
        }
        if missing.is_empty() {
            return Ok(order);
        }
        let more = if missing.len() > 5 { ", …" } else { "" };
        Err(Error::format(
            store_path,
            format!(
                "{} of {} camera images of {} are not in the store: {}{more}",
                missing.len(),
                self.cameras.len(),
                self.cameras_path.display(),
                missing[..missing.len().min(5)].join(", ")
            ),
        ))
    }

    /// Per label value, its species index.
    fn species_lut(&self) -> [Option<usize>; 256] {
        let mut lut = [None; 256];
        for (i, &v) in self.species_labels.iter().enumerate() {
            lut[v as usize] = Some(i);
        }
        lut
    }

    /// Patch ground truth for `side × side` patches per image. Each image's footprint
    /// square, centred on the camera and north-up, is split into patches with patch row 0
    /// at the north edge. A patch's coverage by a species is the share of the label pixels
    /// whose centres fall in its square; pixel positions outside the raster count as
    /// unlabelled (no species, not hard). A patch smaller than a label pixel takes the pixel
    /// under its centre.
    pub fn patch_truth(&self, side: usize) -> PatchTruth {
        let s = self.species.len();
        let p = side * side;
        let lut = self.species_lut();
        let mut hard_lut = [false; 256];
        for &v in self.hard_labels.iter().flatten() {
            hard_lut[v as usize] = true;
        }
        let (w, h) = (self.labels.width, self.labels.height);
        let px_m = (
            self.grid.cols as f64 * self.grid.cell_m / w as f64,
            self.grid.rows as f64 * self.grid.cell_m / h as f64,
        );
        // Pixel indices whose centres fall in [a, b), not clamped to the raster.
        let span = |a: f64, b: f64, size: f64| -> (i64, i64) {
            let lo = (a / size - 0.5).ceil() as i64;
            let hi = (b / size - 0.5).ceil() as i64;
            if hi > lo {
                (lo, hi)
            } else {
                let c = ((a + b) / 2.0 / size).floor() as i64;
                (c, c + 1)
            }
        };
        let mut cover = vec![0u8; self.images.len() * p * s];
        let mut hard = vec![false; self.images.len() * p];
        cover
            .par_chunks_mut(p * s.max(1))
            .zip(hard.par_chunks_mut(p))
            .zip(self.images.par_iter())
            .for_each(|((cover, hard), im)| {
                let f = im.footprint.0;
                let patch_m = f / side as f64;
                let mut counts = vec![0u64; s];
                for patch in 0..p {
                    let (pr, pc) = (patch / side, patch % side);
                    counts.iter_mut().for_each(|c| *c = 0);
                    let mut hard_n = 0u64;
                    let mut tally = |v: u8| {
                        if let Some(sp) = lut[v as usize] {
                            counts[sp] += 1;
                        }
                        hard_n += hard_lut[v as usize] as u64;
                    };
                    let total = if im.heading_deg == 0.0 {
                        let (x0, y0) = (im.centre.0 - f / 2.0, im.centre.1 - f / 2.0);
                        let xs = span(
                            x0 + pc as f64 * patch_m,
                            x0 + (pc + 1) as f64 * patch_m,
                            px_m.0,
                        );
                        let ys = span(
                            y0 + pr as f64 * patch_m,
                            y0 + (pr + 1) as f64 * patch_m,
                            px_m.1,
                        );
                        // The part of the square inside the raster (possibly empty).
                        let x_lo = xs.0.clamp(0, w as i64) as usize;
                        let x_hi = (xs.1.clamp(0, w as i64) as usize).max(x_lo);
                        for py in ys.0.max(0)..ys.1.min(h as i64) {
                            let line = &self.labels.pixels[py as usize * w..(py as usize + 1) * w];
                            line[x_lo..x_hi].iter().for_each(|&v| tally(v));
                        }
                        ((xs.1 - xs.0) * (ys.1 - ys.0)) as u64
                    } else {
                        let square = PatchSquare {
                            heading_deg: im.heading_deg,
                            centre: im.centre,
                            u0: -f / 2.0 + pc as f64 * patch_m,
                            v0: -f / 2.0 + pr as f64 * patch_m,
                            side_m: patch_m,
                        };
                        square.pixels(px_m, |px, py| {
                            if (0..w as i64).contains(&px) && (0..h as i64).contains(&py) {
                                tally(self.labels.pixels[py as usize * w + px as usize]);
                            }
                        })
                    };
                    for (sp, &c) in counts.iter().enumerate() {
                        cover[patch * s + sp] = (c as f64 / total as f64 * 255.0).round() as u8;
                    }
                    hard[patch] = 2 * hard_n > total;
                }
            });
        PatchTruth { side, cover, hard }
    }

    /// The site with its embeddings: `store` holds one image per camera, in camera order;
    /// the patch grid side comes from the store.
    pub fn into_site(&self, store: PatchStore) -> Result<Site> {
        if store.images() != self.cameras.len() {
            return Err(Error::input(
                format!("embedding store for site {}", self.name),
                format!(
                    "holds {} images but {} lists {} cameras",
                    store.images(),
                    self.cameras_path.display(),
                    self.cameras.len()
                ),
            ));
        }
        let side =
            crate::store::grid_side(&format!("store of site {}", self.name), store.patches())?;
        let truth = self.patch_truth(side);
        let site = Site {
            name: self.name.clone(),
            grid: self.grid,
            images: self.images.clone(),
            candidate: self.candidate.clone(),
            covering: Covering::new(&self.grid, &self.images),
            store,
            species: self.species.clone(),
            gt_area: self.gt_area(),
            patch_cover: truth.cover,
            hard_substrate: truth.hard,
        };
        site.validate()?;
        Ok(site)
    }
}

/// A patch of a turned image: the square `[u0, u0 + side_m) × [v0, v0 + side_m)` in the
/// image's axes (u right, v down, metres from its centre).
struct PatchSquare {
    heading_deg: f64,
    centre: (f64, f64),
    u0: f64,
    v0: f64,
    side_m: f64,
}

impl PatchSquare {
    /// Visits every raster pixel (unclamped indices) whose centre falls in the square, or
    /// the pixel under its centre where none does; returns how many it visited.
    fn pixels(&self, px_m: (f64, f64), mut visit: impl FnMut(i64, i64)) -> u64 {
        let half = self.side_m / 2.0;
        let (du, dv) = image_to_site(self.heading_deg, self.u0 + half, self.v0 + half);
        let (cx, cy) = (self.centre.0 + du, self.centre.1 + dv);
        let r = half * std::f64::consts::SQRT_2;
        let lo = |c: f64, size: f64| ((c - r) / size - 0.5).floor() as i64;
        let hi = |c: f64, size: f64| ((c + r) / size - 0.5).ceil() as i64;
        let mut n = 0u64;
        for py in lo(cy, px_m.1)..=hi(cy, px_m.1) {
            for px in lo(cx, px_m.0)..=hi(cx, px_m.0) {
                let (x, y) = ((px as f64 + 0.5) * px_m.0, (py as f64 + 0.5) * px_m.1);
                let (u, v) = site_to_image(self.heading_deg, x - self.centre.0, y - self.centre.1);
                let inside = (self.u0..self.u0 + self.side_m).contains(&u)
                    && (self.v0..self.v0 + self.side_m).contains(&v);
                if inside {
                    visit(px, py);
                    n += 1;
                }
            }
        }
        if n == 0 {
            visit((cx / px_m.0).floor() as i64, (cy / px_m.1).floor() as i64);
            n = 1;
        }
        n
    }
}

/// Reads and validates `cameras.csv` against the grid (site frame, `origin` south-west).
fn read_cameras(path: &Path, grid: &Grid, origin: (f64, f64)) -> Result<Vec<Camera>> {
    parse_cameras(
        path,
        &crate::util::inputs::read_text(path, "file")?,
        grid,
        origin,
    )
}

/// Parses and checks the text of `cameras.csv` against the grid (site frame, `origin`
/// south-west); `path` names the file in errors. Pure, so the fuzz targets call it.
pub fn parse_cameras(
    path: &Path,
    text: &str,
    grid: &Grid,
    origin: (f64, f64),
) -> Result<Vec<Camera>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim()));
    let header = lines.by_ref().find(|(_, l)| !l.is_empty()).ok_or_else(|| {
        Error::format(
            path,
            format!("is empty; expected the header {CAMERAS_HEADER}"),
        )
    })?;
    let columns: Vec<&str> = header.1.split(',').map(str::trim).collect();
    let joined = columns.join(",");
    let n_fields = if joined == CAMERAS_HEADER {
        4
    } else if joined == CAMERAS_HEADER_HEADING {
        5
    } else {
        return Err(Error::format(
            path,
            format!(
                "line {}: header is {:?}, expected {CAMERAS_HEADER} or {CAMERAS_HEADER_HEADING}",
                header.0, header.1
            ),
        ));
    };
    let header_text = if n_fields == 4 {
        CAMERAS_HEADER
    } else {
        CAMERAS_HEADER_HEADING
    };
    let (x_max, y_max) = (
        origin.0 + grid.cols as f64 * grid.cell_m,
        origin.1 + grid.rows as f64 * grid.cell_m,
    );
    let mut cameras: Vec<Camera> = Vec::new();
    let mut seen: HashMap<String, usize> = HashMap::new();
    for (line, l) in lines.filter(|(_, l)| !l.is_empty()) {
        let at = |why: String| Error::format(path, format!("line {line}: {why}"));
        let fields: Vec<&str> = l.split(',').map(str::trim).collect();
        if fields.len() != n_fields {
            return Err(at(format!(
                "has {} fields, expected {n_fields} ({header_text})",
                fields.len()
            )));
        }
        let image = fields[0];
        if image.is_empty() {
            return Err(at("field image is empty".into()));
        }
        let number = |i: usize, name: &str| -> Result<f64> {
            fields[i]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    at(format!(
                        "field {name} = {:?} is not a finite number",
                        fields[i]
                    ))
                })
        };
        let (x, y, footprint_m) = (number(1, "x")?, number(2, "y")?, number(3, "footprint_m")?);
        if footprint_m <= 0.0 {
            return Err(at(format!("field footprint_m = {footprint_m} must be > 0")));
        }
        let heading_deg = if n_fields == 5 {
            normalise_heading(number(4, "heading_deg")?)
        } else {
            0.0
        };
        if let Some(first) = seen.insert(image.to_string(), line) {
            return Err(at(format!(
                "image {image} is listed again (first on line {first})"
            )));
        }
        if !(origin.0..=x_max).contains(&x) || !(origin.1..=y_max).contains(&y) {
            return Err(at(format!(
                "image {image} at ({x}, {y}) lies outside the grid, x {}..{x_max}, y {}..{y_max}",
                origin.0, origin.1
            )));
        }
        cameras.push(Camera {
            image: image.to_string(),
            x,
            y,
            footprint_m,
            heading_deg,
            line,
        });
    }
    if cameras.is_empty() {
        return Err(Error::format(path, "lists no cameras"));
    }
    Ok(cameras)
}

/// Reads an 8-bit greyscale label raster and checks its aspect against the grid.
fn read_labels(path: &Path, grid: &Grid) -> Result<LabelRaster> {
    crate::util::inputs::check_regular_file(path, "label raster", MAX_RASTER_FILE_BYTES)?;
    let bytes = std::fs::read(path).map_err(|e| Error::io("read", path, e))?;
    decode_labels(path, &bytes, grid)
}

/// Decodes a raster's bytes with the image decoders' memory limits
/// ([`crate::util::inputs::decoder_limits`]), refusing a header that claims more.
fn decode_limited(path: &Path, bytes: &[u8], what: &str) -> Result<image::DynamicImage> {
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| Error::io("read", path, e))?;
    reader.limits(crate::util::inputs::decoder_limits());
    reader
        .decode()
        .map_err(|e| Error::format(path, format!("cannot decode the {what}: {e}")))
}

/// Decodes and checks a label raster's bytes against the grid; `path` names them in
/// errors. Pure, so the fuzz targets call it.
pub fn decode_labels(path: &Path, bytes: &[u8], grid: &Grid) -> Result<LabelRaster> {
    let img = decode_limited(path, bytes, "label raster")?;
    let colour = img.color();
    let image::DynamicImage::ImageLuma8(buf) = img else {
        return Err(Error::format(
            path,
            format!("label raster must be 8-bit greyscale (one channel), found {colour:?}; a palette PNG reads as colour"),
        ));
    };
    let (w, h) = (buf.width() as usize, buf.height() as usize);
    if w < grid.cols || h < grid.rows {
        return Err(Error::format(
            path,
            format!(
                "label raster is {w}×{h} px, smaller than the {}×{} grid of {}",
                grid.cols, grid.rows, SITE_TOML
            ),
        ));
    }
    // The raster covers the grid exactly: W/H = cols/rows, to within a pixel of rounding.
    let want_h = w as f64 * grid.rows as f64 / grid.cols as f64;
    let want_w = h as f64 * grid.cols as f64 / grid.rows as f64;
    if (h as f64 - want_h).abs() > 1.0 && (w as f64 - want_w).abs() > 1.0 {
        return Err(Error::format(
            path,
            format!(
                "label raster is {w}×{h} px but the grid is {} cols × {} rows: the aspect ratio must match ({w} px wide needs {want_h:.0} px high)",
                grid.cols, grid.rows
            ),
        ));
    }
    Ok(LabelRaster {
        path: path.to_path_buf(),
        width: w,
        height: h,
        pixels: buf.into_raw(),
    })
}
