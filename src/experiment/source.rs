//! The one site loader: [`SiteSource::load`] is the only code that generates a synthetic
//! reef, renders and embeds one, or opens a site directory with its store. Every command
//! that runs surveys loads its sites here, so a new kind of site is one new arm.

use super::spec::SiteSource;
use crate::embed::EmbedConfig;
use crate::sim::hard_substrate_blocks;
use crate::sim::SimConfig;
use crate::site::manifest::{SiteDir, DEFAULT_STORE};
use crate::site::render::{render_site, RenderSpec};
use crate::site::synthetic::{generate, SyntheticSpec};
use crate::site::Site;
use crate::store::file::{StoreDtype, StoreFile};
use crate::util::atomic::write_atomic;
use crate::util::hash::file_sha256;
use crate::Result;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The descriptor model of `assets/`, bundled so a rendered site needs no files beside the
/// binary.
pub static DESCRIPTOR_ONNX: &[u8] = include_bytes!("../../assets/descriptor.onnx");

/// A site directory with its embedding store, ground truth included.
pub struct LoadedSite {
    pub site: Site,
    pub dir: SiteDir,
    pub store: StoreFile,
    pub thumbnail: Option<image::RgbImage>,
    /// Why a thumbnail the site names is not there (it does not decode): the run goes on.
    pub thumbnail_warning: Option<String>,
}

impl LoadedSite {
    /// The warning for zero vectors in the store, naming the first one's image and patch.
    pub fn zero_vectors_warning(&self) -> Option<String> {
        let (count, first) = self.site.store.zero_vectors();
        let (image, patch) = first?;
        let name = self
            .dir
            .cameras
            .get(image)
            .map_or("?", |c| c.image.as_str());
        let first = format!("image {name}, patch {patch}");
        let what = self.dir.store_path.display().to_string();
        crate::store::zero_vectors_warning(&what, count, &first)
    }
}

/// Loads a site directory and its embedding store, in camera order.
pub fn load_site(dir: &Path) -> Result<LoadedSite> {
    let site_dir = SiteDir::load(dir)?;
    let store = StoreFile::open(&site_dir.store_path)?;
    let order = site_dir.store_order(&store.meta().job.images, &site_dir.store_path)?;
    let patches = store.patch_store(&order)?;
    let site = site_dir.into_site(patches)?;
    let (thumbnail, thumbnail_warning) = match site_dir.read_thumbnail() {
        Ok(t) => (t.map(|i| i.to_rgb8()), None),
        Err(e) => (None, Some(SiteDir::thumbnail_warning(e))),
    };
    Ok(LoadedSite {
        site,
        dir: site_dir,
        store,
        thumbnail,
        thumbnail_warning,
    })
}

/// A site directory with its store in camera order, ground truth not needed: what the
/// vehicle has on a new reef.
pub struct SiteLayout {
    pub dir: SiteDir,
    pub store: StoreFile,
    pub patches: crate::store::PatchStore,
}

impl SiteLayout {
    pub fn load(dir: &Path) -> Result<Self> {
        let site = SiteDir::load_layout(dir)?;
        let store = StoreFile::open(&site.store_path)?;
        let order = site.store_order(&store.meta().job.images, &site.store_path)?;
        let patches = store.patch_store(&order)?;
        Ok(Self {
            dir: site,
            store,
            patches,
        })
    }
}

/// A site ready for its units: the site, its hard-substrate counts and what identifies it.
pub struct LoadedSource {
    pub site: Site,
    pub hard: Vec<u32>,
    /// The site directory and its store (directory and rendered sites), for clicks files.
    pub files: Option<SiteFiles>,
    /// The model and store identity, for `summary.json`.
    pub info: serde_json::Value,
    /// Warnings about the site's data that do not stop it (zero vectors in the store).
    pub warnings: Vec<String>,
}

/// What a directory or rendered site keeps beside its [`Site`].
pub struct SiteFiles {
    pub dir: SiteDir,
    /// Kept open: the store the site's patches come from.
    pub store: StoreFile,
    pub thumbnail: Option<image::RgbImage>,
}

impl SiteFiles {
    fn split(loaded: LoadedSite) -> (Site, SiteFiles) {
        let files = SiteFiles {
            dir: loaded.dir,
            store: loaded.store,
            thumbnail: loaded.thumbnail,
        };
        (loaded.site, files)
    }

    /// The store's image size and patch size, which clicks files are read against.
    pub fn clicks_geometry(&self) -> (u32, u32) {
        let job = &self.store.meta().job;
        (job.size as u32, job.patch_size as u32)
    }
}

impl LoadedSource {
    fn new(
        site: Site,
        files: Option<SiteFiles>,
        info: serde_json::Value,
        warnings: Vec<String>,
        seed: u64,
    ) -> Result<Self> {
        let mut head = SimConfig::new(site.store.dim());
        head.seed = seed;
        let hard = hard_substrate_blocks(&site, &head)?;
        Ok(LoadedSource {
            site,
            hard,
            files,
            info,
            warnings,
        })
    }

    /// A site directory already loaded, ready for its units (`seed` seeds the substrate
    /// head); its identity names the directory, the grid, the store and the model.
    pub fn from_dir(loaded: LoadedSite, seed: u64) -> Result<Self> {
        let warnings = loaded.zero_vectors_warning().into_iter().collect();
        let meta = loaded.store.meta();
        let site = &loaded.site;
        let info = serde_json::json!({
            "dir": loaded.dir.dir.display().to_string(),
            "rows": site.grid.rows,
            "cols": site.grid.cols,
            "images": site.store.images(),
            "store": loaded.dir.store_path.display().to_string(),
            "store_sha256": file_sha256(&loaded.dir.store_path)?,
            "model": meta.job.model,
            "model_sha256": meta.job.model_sha256,
            "size": meta.job.size,
            "patches_per_image": meta.patches(),
            "dim": meta.dim,
        });
        let (site, files) = SiteFiles::split(loaded);
        Self::new(site, Some(files), info, warnings, seed)
    }

    /// The orthomosaic thumbnail, where the site has one.
    pub fn thumbnail(&self) -> Option<&image::RgbImage> {
        self.files.as_ref().and_then(|d| d.thumbnail.as_ref())
    }
}

/// Where a rendered site is written: a named folder that stays (`demo` keeps it beside its
/// outputs), or a scratch folder removed once the site is loaded.
pub enum RenderInto<'a> {
    Folder(&'a Path),
    Scratch,
}

impl SiteSource {
    /// The species of the site, in its order, without loading it.
    pub fn species(&self) -> Result<Vec<String>> {
        match self {
            SiteSource::Synthetic { .. } | SiteSource::Rendered { .. } => {
                Ok(crate::site::synthetic::SPECIES
                    .iter()
                    .map(|s| s.to_string())
                    .collect())
            }
            SiteSource::Dir { dir } => Ok(SiteDir::load(dir)?.species),
        }
    }

    /// Cells of the site's grid, read from its manifest alone for a directory.
    pub fn cells(&self) -> Result<usize> {
        match self {
            SiteSource::Synthetic { grid, .. } | SiteSource::Rendered { grid, .. } => {
                Ok(grid * grid)
            }
            SiteSource::Dir { dir } => Ok(crate::site::manifest::read_manifest(dir)?.grid.cells()),
        }
    }

    /// Loads the site named `name`. A synthetic or directory site keeps the name its
    /// source gives it (the kind's, or `site.toml`'s), so its random streams are those of
    /// `simulate`; a rendered site takes `name`. `seed` seeds the substrate head.
    pub fn load(&self, name: &str, seed: u64, render: RenderInto<'_>) -> Result<LoadedSource> {
        let (site, files, info) = match self {
            &SiteSource::Synthetic {
                kind,
                seed,
                dim,
                grid,
                patch_side,
            } => {
                let site = generate(&SyntheticSpec {
                    seed,
                    dim,
                    grid,
                    patch_side,
                    ..SyntheticSpec::new(kind)
                })?;
                let info = serde_json::json!({"synthetic": kind.name(), "seed": seed, "dim": dim,
                    "grid": grid, "patch_side": patch_side});
                (site, None, info)
            }
            SiteSource::Dir { dir } => return LoadedSource::from_dir(load_site(dir)?, seed),
            SiteSource::Rendered { .. } => {
                let (loaded, info) = self.render(name, render)?;
                let (mut site, files) = SiteFiles::split(loaded);
                site.name = name.to_string();
                (site, Some(files), info)
            }
        };
        LoadedSource::new(site, files, info, Vec::new(), seed)
    }

    /// Renders a rendered site as imagery, embeds it with the descriptor model and loads it.
    fn render(&self, name: &str, into: RenderInto<'_>) -> Result<(LoadedSite, serde_json::Value)> {
        let &SiteSource::Rendered {
            kind,
            seed,
            grid,
            site_m,
            image_px,
        } = self
        else {
            unreachable!("render is called for rendered sites")
        };
        crate::embed::onnx::find_onnxruntime()?;
        let start = Instant::now();
        let scratch = match into {
            RenderInto::Folder(dir) => Scratch::keep(dir.to_path_buf()),
            RenderInto::Scratch => Scratch::temporary(name),
        };
        let site_dir = scratch.path.join("site");
        render_site(
            &RenderSpec {
                seed,
                grid,
                site_m,
                image_px,
                ..RenderSpec::new(kind)
            },
            &site_dir,
        )?;
        let model = scratch.path.join("descriptor.onnx");
        write_atomic(&model, DESCRIPTOR_ONNX)?;
        let embedded = crate::embed::run(
            &EmbedConfig {
                model,
                images: site_dir.join("images"),
                out: site_dir.join(DEFAULT_STORE),
                batch: 8,
                size: image_px as u32,
                dtype: StoreDtype::F32,
                inference: Default::default(),
                progress: false,
            },
            &mut |_| {},
        )?;
        let loaded = load_site(&site_dir)?;
        let meta = loaded.store.meta();
        let info = serde_json::json!({
            "rendered": kind.name(),
            "dir": site_dir.display().to_string(),
            "grid": grid,
            "site_m": site_m,
            "image_px": image_px,
            "model": meta.job.model,
            "model_sha256": meta.job.model_sha256,
            "dim": meta.dim,
            "patches_per_image": meta.patches(),
            "embed_images_per_s": embedded.images_per_s(),
            "wall_s": start.elapsed().as_secs_f64(),
        });
        Ok((loaded, info))
    }
}

/// A render's folder, removed on drop where it is scratch (the store stays mapped, which
/// Linux allows after the unlink).
struct Scratch {
    path: PathBuf,
    remove: bool,
}

impl Scratch {
    fn keep(path: PathBuf) -> Self {
        Scratch {
            path,
            remove: false,
        }
    }

    fn temporary(name: &str) -> Self {
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!(
            "reefscout-render-{}-{n}-{name}",
            std::process::id()
        ));
        Scratch { path, remove: true }
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if self.remove {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}
