//! The label server's state: the site and its store, loaded once, and what no click changes,
//! precomputed at start-up so that a click costs only the scoring it needs. A site without
//! ground truth (a new survey) opens too: it then has no per-cell truth, and its one target
//! is named by `--species`.
//!
//! The site map shows, per cell, the detections in the centre sub-block of the cell's
//! candidate image (what the simulator's heatmaps and the planner read). Those patches are
//! copied once into a compact store of their own (about 1/8 of the site's patches for a
//! 37×37 grid), so the map scores only them; the store keeps each row's inverse norm, so
//! nothing is normalised per click.

use super::images::BrowserImages;
use crate::experiment::source::SiteLayout;
use crate::score::backend::{make_engine, BackendChoice};
use crate::score::{block_bounds, ScoreEngine};
use crate::sim::SimConfig;
use crate::site::manifest::SiteDir;
use crate::store::PatchStore;
use crate::survey::context::ContextParams;
use crate::survey::scorer::Thresholds;
use crate::{Error, Result};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// How `reefscout label` is configured. Defaults follow `simulate`'s.
#[derive(Debug, Clone)]
pub struct LabelConfig {
    /// The site directory (site.toml, cameras, labels, images, embedding store).
    pub site: PathBuf,
    /// The species the page opens with and the context sample is keyed by (default: the
    /// site's first species; on a site without species, the target's name, default
    /// [`LabelConfig::DEFAULT_TARGET`]).
    pub species: Option<String>,
    /// Default thresholds `[σ_target, σ_context]` (default [`Thresholds::PAPER`]).
    pub sigma: [f32; 2],
    pub backend: BackendChoice,
    /// The seed of the context sample's per-image order, as `simulate --seed`.
    pub seed: u64,
    /// Patches in the Fixed context sample, K, as `simulate --k`.
    pub k: usize,
}

impl LabelConfig {
    /// The TCP port the page is served on unless told otherwise.
    pub const DEFAULT_PORT: u16 = 8787;
    /// The address bound unless told otherwise: loopback only.
    pub const DEFAULT_HOST: &str = "127.0.0.1";
    /// The target's name on a site without species (no ground truth) unless `--species`
    /// names it.
    pub const DEFAULT_TARGET: &str = "target";

    /// `simulate`'s defaults: the paper's thresholds and K, seed 0, the auto backend.
    pub fn new(site: impl Into<PathBuf>) -> Self {
        let sigma = Thresholds::default();
        Self {
            site: site.into(),
            species: None,
            sigma: [sigma.target(), sigma.context()],
            backend: BackendChoice::default(),
            seed: SimConfig::DEFAULT_SEED,
            k: ContextParams::DEFAULT_K,
        }
    }
}

/// Checks a `[σ_target, σ_context]` pair, as every survey command does; `field` names it
/// in the error.
pub fn check_sigma(field: &str, sigma: &[f32]) -> Result<[f32; 2]> {
    Thresholds::from_slice(field, sigma).map(|t| [t.target(), t.context()])
}

/// Everything the routes read; built once, shared by every request.
pub struct LabelState {
    pub config: LabelConfig,
    /// `config.sigma`, checked.
    pub thresholds: Thresholds,
    /// The site directory, ground truth loaded where it has some.
    pub dir: SiteDir,
    /// The patch embeddings, one image per camera in camera order.
    pub store: PatchStore,
    pub engine: Box<dyn ScoreEngine>,
    /// The backend's one-line notice, if `auto` fell back to the CPU engine.
    pub notice: Option<String>,
    /// Image names in store (camera) order, and their indices.
    pub names: Vec<String>,
    index: HashMap<String, usize>,
    /// The store's input size and patch size (pixels), and the patch grid side.
    pub size: usize,
    pub patch_size: usize,
    pub side: usize,
    /// The species the page offers: the site's, or on a site without species the one target
    /// `--species` names (default [`LabelConfig::DEFAULT_TARGET`]).
    pub species: Vec<String>,
    /// The index in `species` the page opens with.
    pub species_default: usize,
    /// Ground-truth area `[cells, species]`, where the site has ground truth for `species`.
    pub truth: Option<Vec<f64>>,
    /// The centre sub-block patches of every distinct candidate image, `[candidates,
    /// w², dim]`, with `centre_images[j]` the site image of row j.
    pub centre: PatchStore,
    pub centre_images: Vec<usize>,
    /// Per cell, the row of `centre` that holds its candidate image.
    pub cell_rows: Vec<usize>,
    /// Where the orthomosaic thumbnail is, if the site has one.
    pub thumbnail: Option<PathBuf>,
    /// The images in the forms the browser is sent, thumbnails cached in memory.
    pub images: BrowserImages,
    /// Seconds the loading and the precomputation took.
    pub load_s: f64,
}

/// Whether `name` can name a file under `clicks/` as it is: ASCII letters, digits, `-`, `_`
/// and `.`, not starting with `.`.
pub fn is_clicks_name(name: &str) -> bool {
    !name.is_empty()
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
}

/// The species the page offers and the one it opens with: the site's, or, where the site
/// names none (no ground truth), the target that `--species` names.
fn species_of(dir: &SiteDir, asked: Option<&str>) -> Result<(Vec<String>, usize)> {
    if dir.species.is_empty() {
        let name = asked.unwrap_or(LabelConfig::DEFAULT_TARGET);
        if !is_clicks_name(name) {
            return Err(Error::config(
                "--species",
                name,
                "names the clicks file clicks/<species>.json: use ASCII letters, digits, \
                 '-', '_' and '.', not starting with '.'",
            ));
        }
        return Ok((vec![name.to_string()], 0));
    }
    let default = match asked {
        Some(name) => dir.species_index(name)?,
        None => 0,
    };
    Ok((dir.species.clone(), default))
}

impl LabelState {
    /// Loads the site (with or without ground truth) and its store, builds the engine, and
    /// precomputes the centre blocks.
    pub fn load(config: LabelConfig) -> Result<LabelState> {
        let start = std::time::Instant::now();
        let thresholds = Thresholds::from_slice("--sigma", &config.sigma)?;
        if config.k == 0 {
            return Err(Error::config("--k", 0, "must be ≥ 1"));
        }
        let SiteLayout {
            dir,
            store: file,
            patches: store,
        } = SiteLayout::load(&config.site)?;
        let (size, patch_size) = (file.meta().job.size, file.meta().job.patch_size);
        drop(file);
        let (species, species_default) = species_of(&dir, config.species.as_deref())?;
        let truth = (dir.has_ground_truth && !dir.species.is_empty()).then(|| dir.gt_area());
        let side = crate::store::grid_side("site store", store.patches())?;
        if side < 3 {
            return Err(Error::input(
                "site store",
                format!("a {side}×{side} patch grid has no 3×3 sub-blocks"),
            ));
        }
        let names: Vec<String> = dir.cameras.iter().map(|c| c.image.clone()).collect();
        let index = names
            .iter()
            .enumerate()
            .map(|(i, n)| (n.clone(), i))
            .collect();

        // The centre sub-block of each distinct candidate image, copied once.
        let bounds = block_bounds(side, 3);
        let (lo, hi) = (bounds[1], bounds[2]);
        let mut centre_images: Vec<usize> = dir.candidate.clone();
        centre_images.sort_unstable();
        centre_images.dedup();
        let row_of: HashMap<usize, usize> = centre_images
            .iter()
            .enumerate()
            .map(|(j, &i)| (i, j))
            .collect();
        let cell_rows = dir.candidate.iter().map(|i| row_of[i]).collect();
        let dim = store.dim();
        let w = hi - lo;
        let mut data = Vec::with_capacity(centre_images.len() * w * w * dim);
        for &image in &centre_images {
            for r in lo..hi {
                for c in lo..hi {
                    data.extend_from_slice(store.patch(image, r * side + c));
                }
            }
        }
        let centre = PatchStore::new(
            "centre sub-blocks of the candidate images",
            data,
            centre_images.len(),
            w * w,
            dim,
        )?;
        let (engine, notice) = make_engine(config.backend)?;
        let thumbnail = dir.thumbnail.clone();
        let images = BrowserImages::new(names.len());
        Ok(LabelState {
            config,
            thresholds,
            thumbnail,
            names,
            index,
            size,
            patch_size,
            side,
            species,
            species_default,
            truth,
            centre,
            centre_images,
            cell_rows,
            engine,
            notice,
            images,
            load_s: start.elapsed().as_secs_f64(),
            dir,
            store,
        })
    }

    /// The site's name.
    pub fn name(&self) -> &str {
        &self.dir.name
    }

    /// The index of the image named `name`, if the site has it.
    pub fn image_index(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }

    /// The file of image `i`.
    pub fn image_path(&self, i: usize) -> PathBuf {
        self.dir.image_dir.join(&self.names[i])
    }

    /// The file of image `i` as a clicks file records it: relative to the site directory
    /// where it lies under it (`images/a.tif`), else as the site names it.
    pub fn image_file(&self, i: usize) -> String {
        let path = self.image_path(i);
        path.strip_prefix(&self.dir.dir)
            .unwrap_or(&path)
            .display()
            .to_string()
    }

    /// The species' index in [`LabelState::species`], if the page offers it.
    pub fn species_index(&self, name: &str) -> Option<usize> {
        self.species.iter().position(|s| s == name)
    }

    /// Ground-truth area of `species` in every cell, where the site has ground truth.
    pub fn gt_cells(&self, species: usize) -> Option<Vec<f64>> {
        let truth = self.truth.as_ref()?;
        let n = self.species.len();
        Some(
            (0..self.dir.grid.cells())
                .map(|c| truth[c * n + species])
                .collect(),
        )
    }

    /// Where the clicks of `species` are saved: `DIR/clicks/<species>.json`, absolute.
    pub fn clicks_path(&self, species: &str) -> PathBuf {
        absolute(&self.dir.dir.join("clicks").join(format!("{species}.json")))
    }

    /// The command that runs the survey with a saved clicks file at thresholds `sigma`, every
    /// path in it absolute: `simulate` where the site has ground truth to reward, else the
    /// vehicle's `online`.
    pub fn survey_command(&self, species: &str, clicks: &Path, sigma: Thresholds) -> String {
        let site = absolute(&self.dir.dir).display().to_string();
        let verb = if self.truth.is_some() {
            "simulate"
        } else {
            "online"
        };
        let mut cmd = format!(
            "reefscout {verb} --site {} --species {} --exemplars {} --sigma {}",
            shell_word(&site),
            shell_word(species),
            shell_word(&absolute(clicks).display().to_string()),
            sigma.flag_text(),
        );
        if self.config.seed != SimConfig::DEFAULT_SEED {
            cmd += &format!(" --seed {}", self.config.seed);
        }
        if self.config.k != ContextParams::DEFAULT_K {
            cmd += &format!(" --k {}", self.config.k);
        }
        if self.truth.is_some() {
            let out = absolute(&Path::new("out").join(species));
            cmd += &format!(" --out {}", shell_word(&out.display().to_string()));
        }
        cmd
    }
}

/// `path` made absolute against the working directory (not resolving links), or as it is
/// where that fails.
fn absolute(path: &Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

/// Quotes a word for a POSIX shell where it needs quoting.
fn shell_word(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./,:=+@".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}
