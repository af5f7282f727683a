//! A site directory with its embedding store, loaded into a [`Site`] the simulator can
//! replay (the synthetic reef comes from `site::synthetic::generate`; `evaluate`'s
//! experiment file names either).

use crate::site::manifest::SiteDir;
use crate::site::Site;
use crate::store::file::StoreFile;
use crate::Result;
use std::path::Path;

/// A loaded site, ready for the simulator, with its orthomosaic thumbnail where it has one.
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
