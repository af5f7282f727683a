//! The operator's clicks: a few patches of the target in one image, which become the
//! target's exemplars.

use crate::score::ExemplarSet;
use crate::store::PatchStore;
use crate::{Error, Result};

/// The operator's picks: one target image and patch indices in it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Clicks {
    pub image: usize,
    pub patches: Vec<usize>,
}

impl Clicks {
    /// Refuses clicks that name an image or patch `store` does not have, or no patch.
    pub fn check(&self, store: &PatchStore) -> Result<()> {
        let (images, patches) = (store.images(), store.patches());
        if self.image >= images {
            return Err(Error::input(
                "exemplar clicks",
                format!("name image {} of {images}", self.image),
            ));
        }
        if self.patches.is_empty() {
            return Err(Error::input("exemplar clicks", "select no patch"));
        }
        if let Some(p) = self.patches.iter().find(|&&p| p >= patches) {
            return Err(Error::input(
                "exemplar clicks",
                format!("name patch {p}; images have {patches}"),
            ));
        }
        Ok(())
    }

    /// The target's exemplars: the clicked patches' embeddings.
    pub fn exemplars(&self, store: &PatchStore) -> Result<ExemplarSet> {
        self.check(store)?;
        ExemplarSet::from_rows(
            "target exemplars",
            self.patches.iter().map(|&p| store.patch(self.image, p)),
            store.dim(),
        )
    }
}
