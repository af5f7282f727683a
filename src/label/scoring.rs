//! What one click computes: the clicked image's per-patch target score and classes, and the
//! site map under the Fixed context buffer, exactly as the simulator would see them.
//!
//! The target exemplars are the clicked patches. The Fixed buffer is the simulator's initial
//! sample, drawn by the same [`SampleBank::draw`] from the classes the target alone gives,
//! with the key `util::seeds::Key` of the seed, site and species. The map gives, per cell, the target
//! and context detections (patches of each class after the argmax) in the centre sub-block
//! of the cell's candidate image, which is what the simulator's heatmaps show.

use super::state::LabelState;
use crate::score::{ExemplarSet, Job, ScoreParams};
use crate::survey::context::SampleBank;
use crate::util::seeds::Key;
use crate::Result;
use std::time::Instant;

/// One scoring request, already checked against the site.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreRequest {
    pub image: usize,
    /// Clicked patch indices (distinct, in range).
    pub patches: Vec<usize>,
    /// `[σ_target, σ_context]`.
    pub sigma: [f32; 2],
    /// The species whose seeded sample order is used.
    pub species: usize,
    /// Whether to compute the site map too.
    pub map: bool,
}

/// The image overlay and, when asked, the site map.
#[derive(Debug, Clone, PartialEq)]
pub struct Scored {
    /// Per patch of the clicked image: the target cosine-max, clipped at 0.
    pub target: Vec<f32>,
    /// Per patch: 0 none, 1 target, 2 context, under the target and the Fixed buffer.
    pub classes: Vec<u8>,
    /// The patches of the clicked image in the Fixed buffer.
    pub context_sample: Vec<u32>,
    /// Per cell, row-major: target and context detections in the centre sub-block of its
    /// candidate image.
    pub cells: Option<(Vec<u32>, Vec<u32>)>,
    /// Server time of the overlay and of the map, in milliseconds.
    pub overlay_ms: f64,
    pub map_ms: f64,
}

/// Scores one set of clicks. No clicks give zeros everywhere (no exemplar, no detection).
pub fn score(state: &LabelState, req: &ScoreRequest) -> Result<Scored> {
    let start = Instant::now();
    let store = &state.store;
    let (p, dim) = (store.patches(), store.dim());
    let cells = state.dir.grid.cells();
    if req.patches.is_empty() {
        return Ok(Scored {
            target: vec![0.0; p],
            classes: vec![0; p],
            context_sample: Vec::new(),
            cells: req.map.then(|| (vec![0; cells], vec![0; cells])),
            overlay_ms: 0.0,
            map_ms: 0.0,
        });
    }
    let epsilon = ScoreParams::epsilon_for_dim(dim);
    let target = ExemplarSet::from_rows(
        "clicked patches",
        req.patches.iter().map(|&q| store.patch(req.image, q)),
        dim,
    )?;
    let engine = state.engine.as_ref();
    let alone = Job {
        image: req.image,
        classes: vec![&target],
    };
    // The displayed cosine-max, accurate to f32 on every engine (`score` with threshold 0;
    // `class_maxima` may be as coarse as the engine's band, bf16 on AMX).
    let raw = ScoreParams {
        sigma: vec![0.0],
        split: 1,
        epsilon,
    };
    let target_scores = engine
        .score(store, std::slice::from_ref(&alone), &raw)?
        .pop()
        .map(|s| s.score)
        .unwrap_or_default();
    // The target alone decides which patches the context sample may take.
    let target_only = ScoreParams {
        sigma: vec![req.sigma[0]],
        split: 1,
        epsilon,
    };
    let class_t = engine
        .score(store, std::slice::from_ref(&alone), &target_only)?
        .pop()
        .map(|s| s.class)
        .unwrap_or_default();
    let key = Key::new(state.config.seed, state.name(), &state.species[req.species]);
    let mut bank = SampleBank::new(key, state.config.k, dim);
    let sample = bank.draw(req.image, &class_t, |q| store.patch(req.image, q))?;
    let context = bank.set(sample);
    let picks = bank.patches(sample).1.to_vec();
    let both = ScoreParams {
        sigma: req.sigma.to_vec(),
        split: 1,
        epsilon,
    };
    let classes = engine
        .score(
            store,
            &[Job {
                image: req.image,
                classes: vec![&target, context],
            }],
            &both,
        )?
        .pop()
        .map(|s| s.class)
        .unwrap_or_default();
    let overlay_ms = start.elapsed().as_secs_f64() * 1e3;

    let map_start = Instant::now();
    let cells = if req.map {
        let jobs: Vec<Job> = (0..state.centre_images.len())
            .map(|j| Job {
                image: j,
                classes: vec![&target, context],
            })
            .collect();
        let scored = engine.score(&state.centre, &jobs, &both)?;
        let mut t = Vec::with_capacity(cells);
        let mut c = Vec::with_capacity(cells);
        for &row in &state.cell_rows {
            t.push(scored[row].counts[0]);
            c.push(scored[row].counts[1]);
        }
        Some((t, c))
    } else {
        None
    };
    Ok(Scored {
        target: target_scores,
        classes,
        context_sample: picks,
        cells,
        overlay_ms,
        map_ms: map_start.elapsed().as_secs_f64() * 1e3,
    })
}
