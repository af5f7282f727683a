//! The label server's state: the site and its store, loaded once, and what no click changes,
//! precomputed at start-up so that a click costs only the scoring it needs.
//!
//! The site map shows, per cell, the detections in the centre sub-block of the cell's
//! candidate image (what the simulator's heatmaps and the planner read). Those patches are
//! copied once into a compact store of their own (about 1/8 of the site's patches for a
//! 37×37 grid), so the map scores only them; the store keeps each row's inverse norm, so
//! nothing is normalised per click.

use crate::score::backend::{make_engine, BackendChoice};
use crate::score::{block_bounds, ScoreEngine};
use crate::sim::SimConfig;
use crate::site::manifest::SiteDir;
use crate::site::Site;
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
    /// site's first species).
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
    pub dir: SiteDir,
    pub site: Site,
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
    /// The default species' index.
    pub species: usize,
    /// The centre sub-block patches of every distinct candidate image, `[candidates,
    /// w², dim]`, with `centre_images[j]` the site image of row j.
    pub centre: PatchStore,
    pub centre_images: Vec<usize>,
    /// Per cell, the row of `centre` that holds its candidate image.
    pub cell_rows: Vec<usize>,
    /// Where the orthomosaic thumbnail is, if the site has one.
    pub thumbnail: Option<PathBuf>,
    /// Seconds the loading and the precomputation took.
    pub load_s: f64,
}

/// Loads a site directory with its store: the one place the label page does, so it is easy
/// to re-point.
fn load(dir: &Path) -> Result<(SiteDir, Site, usize, usize)> {
    let loaded = crate::experiment::source::load_site(dir)?;
    let meta = loaded.store.meta();
    let (size, patch) = (meta.job.size, meta.job.patch_size);
    Ok((loaded.dir, loaded.site, size, patch))
}

impl LabelState {
    /// Loads the site and its store, builds the engine, and precomputes the centre blocks.
    pub fn load(config: LabelConfig) -> Result<LabelState> {
        let start = std::time::Instant::now();
        check_sigma("--sigma", &config.sigma)?;
        if config.k == 0 {
            return Err(Error::config("--k", 0, "must be ≥ 1"));
        }
        let (dir, site, size, patch_size) = load(&config.site)?;
        let species =
            match &config.species {
                Some(name) => dir.species_index(name)?,
                None if dir.species.is_empty() => return Err(Error::format(
                    &dir.manifest_path,
                    "[ground_truth.species] names no species; the page saves clicks per species",
                )),
                None => 0,
            };
        let side = crate::store::grid_side("site store", site.store.patches())?;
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
        let mut centre_images: Vec<usize> = site.candidate.clone();
        centre_images.sort_unstable();
        centre_images.dedup();
        let row_of: HashMap<usize, usize> = centre_images
            .iter()
            .enumerate()
            .map(|(j, &i)| (i, j))
            .collect();
        let cell_rows = site.candidate.iter().map(|i| row_of[i]).collect();
        let dim = site.store.dim();
        let w = hi - lo;
        let mut data = Vec::with_capacity(centre_images.len() * w * w * dim);
        for &image in &centre_images {
            for r in lo..hi {
                for c in lo..hi {
                    data.extend_from_slice(site.store.patch(image, r * side + c));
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
        Ok(LabelState {
            config,
            thumbnail,
            names,
            index,
            size,
            patch_size,
            side,
            species,
            centre,
            centre_images,
            cell_rows,
            engine,
            notice,
            load_s: start.elapsed().as_secs_f64(),
            dir,
            site,
        })
    }

    /// The index of the image named `name`, if the site has it.
    pub fn image_index(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }

    /// The file of image `i`.
    pub fn image_path(&self, i: usize) -> PathBuf {
        self.dir.image_dir.join(&self.names[i])
    }

    /// The species' index, if the site has it.
    pub fn species_index(&self, name: &str) -> Option<usize> {
        self.site.species.iter().position(|s| s == name)
    }

    /// Where the clicks of `species` are saved: `DIR/clicks/<species>.json`.
    pub fn clicks_path(&self, species: &str) -> PathBuf {
        self.dir.dir.join("clicks").join(format!("{species}.json"))
    }

    /// The command line that runs the survey with a saved clicks file.
    pub fn simulate_command(&self, species: &str, clicks: &Path, sigma: [f32; 2]) -> String {
        let site = self.dir.dir.display().to_string();
        let mut cmd = format!(
            "reefscout simulate --site {} --species {} --exemplars {} --sigma {},{}",
            shell_word(&site),
            shell_word(species),
            shell_word(&clicks.display().to_string()),
            sigma[0],
            sigma[1],
        );
        if self.config.seed != SimConfig::DEFAULT_SEED {
            cmd += &format!(" --seed {}", self.config.seed);
        }
        if self.config.k != ContextParams::DEFAULT_K {
            cmd += &format!(" --k {}", self.config.k);
        }
        cmd + &format!(" --out {}", shell_word(&format!("out/{species}")))
    }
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
