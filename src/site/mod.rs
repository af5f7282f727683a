//! A survey site: the grid of cells, the images and their patch embeddings, each cell's
//! candidate image, and the ground truth the rewards are scored against.
//!
//! Everything downstream (scoring, planning, rewards) reads a [`Site`], whether it came from
//! the synthetic reef ([`synthetic`]) or from a site directory of imagery ([`manifest`]);
//! [`render`] draws the synthetic reef as such a directory.

pub mod candidates;
pub mod grid;
pub mod heading;
pub mod manifest;
pub mod render;
pub mod synthetic;

pub use candidates::{CandidateRule, Covering};
pub use grid::{Cell, Grid};

use crate::store::PatchStore;
use crate::{Error, Result};

/// Where an image sits in the site frame (metres, x east, y south).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageMeta {
    pub centre: (f64, f64),
    pub footprint: (f64, f64),
    /// Bearing of the image's top edge, degrees clockwise from the site's north; 0 is
    /// north-up.
    pub heading_deg: f64,
}

impl ImageMeta {
    /// A north-up image.
    pub fn north_up(centre: (f64, f64), footprint: f64) -> Self {
        Self {
            centre,
            footprint: (footprint, footprint),
            heading_deg: 0.0,
        }
    }
}

/// A surveyed site with its ground truth.
#[derive(Debug)]
pub struct Site {
    pub name: String,
    pub grid: Grid,
    pub images: Vec<ImageMeta>,
    /// Per cell, the index of its nearest image (nearest centre, ties to the lowest index).
    pub candidate: Vec<usize>,
    /// Per cell, every image whose footprint covers its centre.
    pub covering: Covering,
    /// Patch embeddings `[images, patches, dim]`.
    pub store: PatchStore,
    /// Species names, in the order of the per-species arrays below.
    pub species: Vec<String>,
    /// Ground-truth pixel area of each species' mask in each cell, `[cells, species]`.
    pub gt_area: Vec<f64>,
    /// Ground-truth coverage of each patch by each species in 0..=255, `[images, patches, species]`.
    pub patch_cover: Vec<u8>,
    /// Substrate label per patch (true = hard substrate), `[images, patches]`.
    pub hard_substrate: Vec<bool>,
}

impl Site {
    /// Checks that every array matches the grid, the images and the species.
    pub fn validate(&self) -> Result<()> {
        let what = |field: &str| format!("site {} field {field}", self.name);
        let cells = self.grid.cells();
        let (n_img, p, s) = (
            self.store.images(),
            self.store.patches(),
            self.species.len(),
        );
        let checks = [
            ("images", self.images.len(), n_img),
            ("candidate", self.candidate.len(), cells),
            ("gt_area", self.gt_area.len(), cells * s),
            ("patch_cover", self.patch_cover.len(), n_img * p * s),
            ("hard_substrate", self.hard_substrate.len(), n_img * p),
        ];
        for (field, got, want) in checks {
            if got != want {
                return Err(Error::input(
                    what(field),
                    format!("has {got} entries, expected {want}"),
                ));
            }
        }
        if let Some(c) = self.candidate.iter().position(|&i| i >= n_img) {
            return Err(Error::input(
                what("candidate"),
                format!("cell {c} names image {} of {n_img}", self.candidate[c]),
            ));
        }
        if let Some(v) = self.gt_area.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return Err(Error::input(what("gt_area"), format!("holds {v}")));
        }
        Ok(())
    }

    /// Index of a species by name, or an error listing the known ones.
    pub fn species_index(&self, name: &str) -> Result<usize> {
        self.species.iter().position(|s| s == name).ok_or_else(|| {
            Error::config(
                "species",
                name,
                format!("site {} has {}", self.name, self.species.join(", ")),
            )
        })
    }

    /// Ground-truth area of one species in one cell.
    pub fn gt(&self, cell: usize, species: usize) -> f64 {
        self.gt_area[cell * self.species.len() + species]
    }

    /// Total ground-truth area of one species over the site.
    pub fn gt_total(&self, species: usize) -> f64 {
        (0..self.grid.cells()).map(|c| self.gt(c, species)).sum()
    }

    /// Ground-truth coverage (0..=1) of a patch by a species.
    pub fn cover(&self, image: usize, patch: usize, species: usize) -> f32 {
        let s = self.species.len();
        self.patch_cover[(image * self.store.patches() + patch) * s + species] as f32 / 255.0
    }
}

/// Each cell's candidate image: the image whose centre is nearest the cell's centre, ties
/// going to the lowest index.
pub fn candidate_images(grid: &Grid, images: &[ImageMeta]) -> Vec<usize> {
    (0..grid.cells())
        .map(|cell| {
            let (x, y) = grid.centre(grid.cell(cell));
            let mut best = (f64::INFINITY, 0);
            for (i, im) in images.iter().enumerate() {
                let d = (im.centre.0 - x).powi(2) + (im.centre.1 - y).powi(2);
                if d < best.0 {
                    best = (d, i);
                }
            }
            best.1
        })
        .collect()
}
