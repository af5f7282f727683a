//! Where a site comes from: the embedded synthetic reef (a kind and a seed) or a site
//! directory with its embedding store, loaded into a [`Site`] the simulator can replay.

use crate::site::manifest::SiteDir;
use crate::site::synthetic::{generate, SyntheticSpec};
use crate::site::Site;
use crate::store::file::StoreFile;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// A site to run.
#[derive(Debug, Clone, PartialEq)]
pub enum SiteSource {
    /// The embedded synthetic reef.
    Synthetic(SyntheticSpec),
    /// A site directory (site.toml, cameras.csv, labels, images, embedding store).
    Dir(PathBuf),
}

/// A site as its source gives it.
pub enum Loaded {
    Synthetic(Box<Site>),
    Dir(Box<LoadedSite>),
}

impl Loaded {
    pub fn site(&self) -> &Site {
        match self {
            Loaded::Synthetic(site) => site,
            Loaded::Dir(loaded) => &loaded.site,
        }
    }
}

impl SiteSource {
    /// Generates or loads the site.
    pub fn load(&self) -> Result<Loaded> {
        Ok(match self {
            SiteSource::Synthetic(spec) => Loaded::Synthetic(Box::new(generate(spec)?)),
            SiteSource::Dir(dir) => Loaded::Dir(Box::new(load_site(dir)?)),
        })
    }
}

/// A loaded site, ready for the simulator, with its orthomosaic thumbnail where it has one.
pub struct LoadedSite {
    pub site: Site,
    pub dir: SiteDir,
    pub store: StoreFile,
    pub thumbnail: Option<image::RgbImage>,
}

/// Loads a site directory and its embedding store, in camera order.
pub fn load_site(dir: &Path) -> Result<LoadedSite> {
    let site_dir = SiteDir::load(dir)?;
    let store = StoreFile::open(&site_dir.store_path)?;
    let order = site_dir.store_order(&store.meta().job.images, &site_dir.store_path)?;
    let patches = store.patch_store(&order)?;
    let site = site_dir.into_site(patches)?;
    let thumbnail = site_dir
        .thumbnail
        .as_ref()
        .map(|p| {
            image::open(p)
                .map(|i| i.to_rgb8())
                .map_err(|e| Error::format(p, format!("[images] thumbnail: not an image: {e}")))
        })
        .transpose()?;
    Ok(LoadedSite {
        site,
        dir: site_dir,
        store,
        thumbnail,
    })
}
