//! Simulated clicks: the operator's picks drawn from ground truth, as in the paper (a target
//! image among the richest in the target, then patches whose coverage is at least 50%).

use crate::site::Site;
use crate::survey::clicks::Clicks;
use crate::{Error, Result};
use rand::Rng;

/// How simulated clicks are drawn.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ClickParams {
    /// Patches clicked (default 5).
    pub clicks: usize,
    /// Ground-truth coverage a patch needs to be clickable, 0..=1 (default 0.5).
    pub min_cover: f32,
    /// The target image is drawn among this many images richest in the target (default 5).
    pub richest: usize,
}

impl Default for ClickParams {
    fn default() -> Self {
        Self {
            clicks: 5,
            min_cover: 0.5,
            richest: 5,
        }
    }
}

/// Ranks images by ground-truth target area (sum of patch coverage), richest first.
pub fn richest_images(site: &Site, species: usize) -> Vec<usize> {
    let p = site.store.patches();
    let mut area: Vec<(f32, usize)> = (0..site.store.images())
        .map(|i| ((0..p).map(|q| site.cover(i, q, species)).sum(), i))
        .collect();
    area.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    area.into_iter().map(|(_, i)| i).collect()
}

/// Picks a target image at random among the richest, then `clicks` patches of it whose
/// coverage is at least `min_cover`.
pub fn simulate_clicks<R: Rng>(
    site: &Site,
    species: usize,
    params: &ClickParams,
    rng: &mut R,
) -> Result<Clicks> {
    simulate_clicks_among(site, species, params, |_| true, rng)
}

/// [`simulate_clicks`] among the images that `allowed` admits (an experiment's region of
/// initial images); with every image allowed it is exactly [`simulate_clicks`].
pub fn simulate_clicks_among<R: Rng>(
    site: &Site,
    species: usize,
    params: &ClickParams,
    allowed: impl Fn(usize) -> bool,
    rng: &mut R,
) -> Result<Clicks> {
    let clickable = |i: usize| -> Vec<usize> {
        (0..site.store.patches())
            .filter(|&q| site.cover(i, q, species) >= params.min_cover)
            .collect()
    };
    let ranked: Vec<usize> = richest_images(site, species)
        .into_iter()
        .filter(|&i| allowed(i) && !clickable(i).is_empty())
        .take(params.richest.max(1))
        .collect();
    if ranked.is_empty() {
        return Err(Error::input(
            format!("site {} species {}", site.name, site.species[species]),
            format!("no patch has ground-truth coverage ≥ {}", params.min_cover),
        ));
    }
    let image = ranked[rng.random_range(0..ranked.len())];
    let mut pool = clickable(image);
    let n = params.clicks.min(pool.len());
    for i in 0..n {
        let j = rng.random_range(i..pool.len());
        pool.swap(i, j);
    }
    pool.truncate(n);
    Ok(Clicks {
        image,
        patches: pool,
    })
}
