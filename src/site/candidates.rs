//! Which images a visit to a cell may observe. A real survey overlaps five to ten times, so a
//! cell's candidates are every image whose footprint covers its centre; the candidate rule
//! says which of them one visit observes.

use super::heading::site_to_image;
use super::{Grid, ImageMeta};
use crate::util::choice::named_choice;
use rand::Rng;

/// Which of a cell's candidate images a visit observes.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Default,
    PartialOrd,
    Ord,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum CandidateRule {
    /// The image whose centre is nearest the cell's centre (ties to the lowest index), also
    /// where no footprint covers the cell.
    #[default]
    Nearest,
    /// One of the covering images, drawn per trial and visit from the trial's own
    /// `candidates` stream; a cell no footprint covers takes the nearest image.
    Random,
}

impl CandidateRule {
    pub const ALL: [CandidateRule; 2] = [CandidateRule::Nearest, CandidateRule::Random];

    pub fn name(self) -> &'static str {
        match self {
            CandidateRule::Nearest => "nearest",
            CandidateRule::Random => "random",
        }
    }
}

named_choice!(CandidateRule, {
    CandidateRule::Nearest => "the image whose centre is nearest the cell's centre",
    CandidateRule::Random => "one of the images covering the cell's centre, drawn per trial and visit",
});

/// Every cell's covering images, row-major, each list in image order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Covering {
    start: Vec<u32>,
    images: Vec<u32>,
}

impl Covering {
    /// The images whose footprint (a square turned by the image's heading) covers each
    /// cell's centre.
    pub fn new(grid: &Grid, images: &[ImageMeta]) -> Self {
        let mut per_cell: Vec<Vec<u32>> = vec![Vec::new(); grid.cells()];
        for (i, im) in images.iter().enumerate() {
            let half = im.footprint.0 / 2.0;
            // The turned square lies inside the disc of radius half·√2.
            let reach = half * std::f64::consts::SQRT_2;
            let span = |c: f64, n: usize| {
                let lo = ((c - reach) / grid.cell_m - 0.5).ceil().max(0.0) as usize;
                let hi = ((c + reach) / grid.cell_m - 0.5).floor();
                (
                    lo,
                    if hi < 0.0 {
                        0
                    } else {
                        (hi as usize + 1).min(n)
                    },
                )
            };
            let (c0, c1) = span(im.centre.0, grid.cols);
            let (r0, r1) = span(im.centre.1, grid.rows);
            for row in r0..r1 {
                for col in c0..c1 {
                    let cell = super::Cell { row, col };
                    let (x, y) = grid.centre(cell);
                    if covers(im, x, y) {
                        per_cell[grid.index(cell)].push(i as u32);
                    }
                }
            }
        }
        let mut start = Vec::with_capacity(per_cell.len() + 1);
        let mut flat = Vec::new();
        start.push(0);
        for list in per_cell {
            flat.extend(list);
            start.push(flat.len() as u32);
        }
        Self {
            start,
            images: flat,
        }
    }

    /// The images covering cell `index`.
    pub fn of(&self, index: usize) -> &[u32] {
        match (self.start.get(index), self.start.get(index + 1)) {
            (Some(&a), Some(&b)) => &self.images[a as usize..b as usize],
            _ => &[],
        }
    }

    /// The mean number of images over the cells that any covers.
    pub fn mean_overlap(&self) -> f64 {
        let covered = self.start.windows(2).filter(|w| w[1] > w[0]).count();
        self.images.len() as f64 / covered.max(1) as f64
    }

    /// The image a visit to cell `index` observes under `rule`; `nearest` is the cell's
    /// nearest image and `rng` the trial's candidate stream (drawn from only by `random`).
    pub fn pick(
        &self,
        rule: CandidateRule,
        index: usize,
        nearest: usize,
        rng: &mut impl Rng,
    ) -> usize {
        match rule {
            CandidateRule::Nearest => nearest,
            CandidateRule::Random => match self.of(index) {
                [] => nearest,
                list => list[rng.random_range(0..list.len())] as usize,
            },
        }
    }
}

/// Whether `im`'s footprint covers the point (x east, y south, metres).
pub fn covers(im: &ImageMeta, x: f64, y: f64) -> bool {
    let (u, v) = site_to_image(im.heading_deg, x - im.centre.0, y - im.centre.1);
    let half = im.footprint.0 / 2.0;
    u.abs() <= half && v.abs() <= half
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(x: f64, y: f64, f: f64, h: f64) -> ImageMeta {
        ImageMeta {
            centre: (x, y),
            footprint: (f, f),
            heading_deg: h,
        }
    }

    #[test]
    fn a_three_cell_footprint_covers_its_nine_cells() {
        let grid = Grid {
            rows: 5,
            cols: 5,
            cell_m: 1.0,
        };
        let c = Covering::new(&grid, &[image(2.5, 2.5, 3.0, 0.0)]);
        let covered: Vec<usize> = (0..25).filter(|&i| !c.of(i).is_empty()).collect();
        assert_eq!(covered, vec![6, 7, 8, 11, 12, 13, 16, 17, 18]);
        // Turned by 45°, it reaches the cells two away along the axes (their centres map
        // to |u| = |v| = √2 ≤ 1.5) but not the grid's corner cells (2√2 away).
        let t = Covering::new(&grid, &[image(2.5, 2.5, 3.0, 45.0)]);
        assert!(!t.of(2).is_empty() && !t.of(10).is_empty());
        assert!(t.of(0).is_empty());
    }

    #[test]
    fn random_draws_only_covering_images_and_holes_fall_back() {
        let grid = Grid {
            rows: 1,
            cols: 4,
            cell_m: 1.0,
        };
        let ims = [image(0.5, 0.5, 1.2, 0.0), image(1.0, 0.5, 1.2, 0.0)];
        let c = Covering::new(&grid, &ims);
        assert_eq!(c.of(0), &[0, 1]);
        assert_eq!(c.of(3), &[] as &[u32]);
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let picks: Vec<usize> = (0..64)
            .map(|_| c.pick(CandidateRule::Random, 0, 0, &mut rng))
            .collect();
        assert!(picks.contains(&0) && picks.contains(&1));
        assert_eq!(c.pick(CandidateRule::Random, 3, 1, &mut rng), 1);
        assert_eq!(c.pick(CandidateRule::Nearest, 0, 1, &mut rng), 1);
    }
}
