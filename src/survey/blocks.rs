//! Which sub-block each patch of an image counts in. The survey's 3×3 sub-blocks stand for
//! the cells around the observing image's cell, so they are laid out in the site frame:
//! each patch centre is turned by the image's heading into the site's orientation before
//! it is binned. One table per distinct heading, shared by the images that have it; the
//! engines' per-patch classes are counted through it in one place.
//!
//! A patch whose turned centre falls outside the north-up square of the footprint (the
//! corners of a turned image) belongs to no sub-block ([`NO_BLOCK`]): it still counts in the
//! image's totals, but in none of the cells around it.

use crate::score::{block_bounds, block_of_patch};
use crate::site::heading::normalise_heading;
use crate::site::ImageMeta;
use crate::Result;
use std::collections::HashMap;

/// The sub-block of a patch that lies in none.
pub const NO_BLOCK: u32 = u32::MAX;

/// Per image, the sub-block of each patch (`row_block·split + col_block`, north-west first).
#[derive(Debug, Clone)]
pub struct SubBlocks {
    /// Table 0 is the north-up one.
    tables: Vec<Vec<u32>>,
    of_image: Vec<u32>,
}

impl SubBlocks {
    /// Every image north-up.
    pub fn north_up(side: usize, split: usize) -> Self {
        Self {
            tables: vec![block_of_patch(side, split)],
            of_image: Vec::new(),
        }
    }

    /// One table per distinct heading (degrees clockwise from the site's north).
    pub fn for_headings(side: usize, split: usize, headings: &[f64]) -> Self {
        let mut out = Self::north_up(side, split);
        let mut index: HashMap<u64, u32> = HashMap::new();
        out.of_image = headings
            .iter()
            .map(|&h| {
                let h = normalise_heading(h);
                if h == 0.0 {
                    return 0;
                }
                *index.entry(h.to_bits()).or_insert_with(|| {
                    out.tables.push(turned_block_of_patch(side, split, h));
                    (out.tables.len() - 1) as u32
                })
            })
            .collect();
        out
    }

    /// The tables of images of `patches` patches each, by their headings.
    pub fn for_images(patches: usize, split: usize, images: &[ImageMeta]) -> Result<Self> {
        let side = crate::store::grid_side("image patches", patches)?;
        let headings: Vec<f64> = images.iter().map(|im| im.heading_deg).collect();
        Ok(Self::for_headings(side, split, &headings))
    }

    /// The table of `image`; images past the headings given (the vehicle's own) are
    /// north-up.
    pub fn of(&self, image: usize) -> &[u32] {
        let t = self.of_image.get(image).copied().unwrap_or(0);
        &self.tables[t as usize]
    }
}

/// The sub-block of every patch of a `side × side` image whose top edge points along
/// `heading_deg`: the patch centre turned into the site frame, then binned by the same
/// bounds as a north-up image ([`block_bounds`]).
pub fn turned_block_of_patch(side: usize, split: usize, heading_deg: f64) -> Vec<u32> {
    let bounds = block_bounds(side, split);
    let (sin, cos) = heading_deg.to_radians().sin_cos();
    let half = side as f64 / 2.0;
    let band = |pos: f64| -> Option<usize> {
        if !(0.0..side as f64).contains(&pos) {
            return None;
        }
        (0..split).find(|&b| pos < bounds[b + 1] as f64)
    };
    let mut out = Vec::with_capacity(side * side);
    for r in 0..side {
        for c in 0..side {
            // Image axes: u right, v down, from the image centre, in patches.
            let (u, v) = (c as f64 + 0.5 - half, r as f64 + 0.5 - half);
            let east = u * cos - v * sin;
            let south = u * sin + v * cos;
            out.push(match (band(south + half), band(east + half)) {
                (Some(br), Some(bc)) => (br * split + bc) as u32,
                _ => NO_BLOCK,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn north_up_is_the_image_thirds() {
        for side in [3, 7, 37] {
            assert_eq!(turned_block_of_patch(side, 3, 0.0), block_of_patch(side, 3));
        }
    }

    #[test]
    fn a_quarter_turn_moves_the_top_row_to_the_east() {
        // Heading 90°: the image's top edge points east, so its top row lies in the east
        // column of sub-blocks, its left column in the north row.
        let t = turned_block_of_patch(9, 3, 90.0);
        for (c, b) in t.iter().take(9).enumerate() {
            assert_eq!(b % 3, 2, "top-row patch {c}");
        }
        for r in 0..9 {
            assert_eq!(t[r * 9] / 3, 0, "left-column patch {r}");
        }
        let rev = turned_block_of_patch(9, 3, 180.0);
        assert_eq!(rev[0], 8);
        assert_eq!(rev[80], 0);
    }

    #[test]
    fn corners_of_a_turned_image_fall_outside() {
        let t = turned_block_of_patch(37, 3, 45.0);
        assert_eq!(t[0], NO_BLOCK);
        assert_eq!(t[37 * 37 - 1], NO_BLOCK);
        assert_eq!(t[18 * 37 + 18], 4);
        let kept = t.iter().filter(|&&b| b != NO_BLOCK).count();
        // A square turned by 45° keeps the part inside the upright square: 2(√2 − 1) of it.
        let share = kept as f64 / (37.0 * 37.0);
        assert!((share - 2.0 * (2f64.sqrt() - 1.0)).abs() < 0.03, "{share}");
    }

    #[test]
    fn equal_headings_share_a_table() {
        let shared = SubBlocks::for_headings(5, 3, &[0.0, 90.0, 450.0, 360.0]);
        assert_eq!(shared.tables.len(), 2);
        assert_eq!(shared.of(2), shared.of(1));
        assert_eq!(shared.of(3), shared.of(0));
        assert_eq!(shared.of(99), shared.of(0));
    }
}
