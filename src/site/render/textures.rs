//! The habitats' look: the smooth site-wide fields (habitat logits and light drift)
//! sampled on a lattice, the habitat at a point, and one procedural texture per habitat.

use super::noise::{fbm, grain, hash, lerp, scale, smoothstep, units, value_noise, worley, Rgb};
use super::Geometry;
use crate::site::synthetic::{GroundPlan, Habitat, HABITAT_COUNT};
use rayon::prelude::*;

/// Smooth noise amplitude added to the habitat logits: habitat boundaries meander and
/// mixed areas break into patches.
pub(super) const HABITAT_NOISE: f32 = 1.5;
/// Logit margin over which two habitats blend at their boundary.
pub(super) const HABITAT_BLEND: f32 = 0.12;
/// Spacing (m) of the lattice on which the plan's habitat logits are sampled.
pub(super) const LOGIT_LATTICE_M: f64 = 0.05;

/// Smooth site-wide fields per lattice point: the plan's habitat logits, then the light
/// gain per colour channel (the look's drift across the site).
pub(super) const FIELDS: usize = HABITAT_COUNT + 3;

/// The smooth fields sampled on a lattice over the canvas, bilinearly interpolated.
pub(super) struct Lattice {
    origin: f64,
    n: usize,
    values: Vec<[f32; FIELDS]>,
}

impl Lattice {
    pub(super) fn new(plan: &GroundPlan, geo: &Geometry, seed: u64, drift: f32) -> Lattice {
        // Anchored at the north-up canvas's corner, and reaching back whole lattice steps
        // over a wider margin, so the points (and the reef) do not move with the margin.
        let north_up = (0.5 - geo.north_up_margin as f64) / geo.ppm;
        let wider = (geo.margin - geo.north_up_margin) as f64 / geo.ppm;
        let back = (wider / LOGIT_LATTICE_M).ceil() as usize;
        let origin = north_up - LOGIT_LATTICE_M * (1 + back) as f64;
        let n = ((geo.side as f64 / geo.ppm) / LOGIT_LATTICE_M).ceil() as usize + 3 + back;
        let style = plan.style_scale_m() as f32;
        let values = (0..n * n)
            .into_par_iter()
            .map(|i| {
                let x = origin + (i % n) as f64 * LOGIT_LATTICE_M;
                let y = origin + (i / n) as f64 * LOGIT_LATTICE_M;
                let mut v = [0.0; FIELDS];
                for (o, l) in v.iter_mut().zip(plan.habitat_logits(x, y)) {
                    *o = l as f32;
                }
                let (sx, sy) = (x as f32 / style, y as f32 / style);
                let gain = 1.0 + drift * fbm(seed ^ 7, sx, sy, 2);
                v[HABITAT_COUNT] = gain * (1.0 + 0.5 * drift * fbm(seed ^ 8, sx, sy, 2));
                v[HABITAT_COUNT + 1] = gain;
                v[HABITAT_COUNT + 2] = gain * (1.0 + 0.5 * drift * fbm(seed ^ 9, sx, sy, 2));
                v
            })
            .collect();
        Lattice { origin, n, values }
    }
    pub(super) fn at(&self, x: f64, y: f64) -> [f32; FIELDS] {
        let gx = ((x - self.origin) / LOGIT_LATTICE_M).clamp(0.0, (self.n - 2) as f64);
        let gy = ((y - self.origin) / LOGIT_LATTICE_M).clamp(0.0, (self.n - 2) as f64);
        let (ix, iy) = ((gx as usize).min(self.n - 2), (gy as usize).min(self.n - 2));
        let (tx, ty) = ((gx - ix as f64) as f32, (gy - iy as f64) as f32);
        let v = |dx: usize, dy: usize| &self.values[(iy + dy) * self.n + ix + dx];
        let mut out = [0.0; FIELDS];
        for (h, o) in out.iter_mut().enumerate() {
            let a = v(0, 0)[h] + (v(1, 0)[h] - v(0, 0)[h]) * tx;
            let b = v(0, 1)[h] + (v(1, 1)[h] - v(0, 1)[h]) * tx;
            *o = a + (b - a) * ty;
        }
        out
    }
}

/// The habitat at a point and, near a boundary, the runner-up and its blend weight.
pub(super) fn habitat_at(seed: u64, logits: &[f32], x: f32, y: f32) -> (usize, usize, f32) {
    let top = logits.iter().copied().fold(f32::MIN, f32::max);
    let (mut best, mut second) = ((0, f32::MIN), (0, f32::MIN));
    for (h, &l) in logits.iter().enumerate() {
        // Noise is bounded by HABITAT_NOISE, so a habitat this far behind cannot win.
        if l < top - 2.0 * HABITAT_NOISE {
            continue;
        }
        let s = seed.wrapping_add(101 * h as u64);
        let noise =
            0.6 * value_noise(s, x / 0.3, y / 0.3) + 0.4 * value_noise(s ^ 1, x / 0.09, y / 0.09);
        let score = l + HABITAT_NOISE * noise;
        if score > best.1 {
            second = best;
            best = (h, score);
        } else if score > second.1 {
            second = (h, score);
        }
    }
    let w = if second.1 > f32::MIN {
        0.5 * (1.0 - ((best.1 - second.1) / HABITAT_BLEND).min(1.0))
    } else {
        0.0
    };
    (best.0, second.0, w)
}

pub(super) fn habitat_colour(h: Habitat, seed: u64, x: f32, y: f32) -> Rgb {
    let s = seed ^ (0xA5A5 + h as u64 * 0x1_0000);
    match h {
        Habitat::Sand => sand(s, x, y),
        Habitat::Seagrass => seagrass(s, x, y),
        Habitat::Rubble => rubble(s, x, y),
        Habitat::Pavement => pavement(s, x, y),
        Habitat::Reef => reef(s, x, y),
        Habitat::Sponge => sponge(s, x, y),
        Habitat::Rock => rock(s, x, y),
    }
}

/// Pale fine-grained sand with wave ripples and soft mottling.
pub(super) fn sand(s: u64, x: f32, y: f32) -> Rgb {
    let warp = fbm(s, x / 0.7, y / 0.7, 2);
    let ripple = ((0.8 * x + 0.6 * y) / 0.085 * std::f32::consts::TAU / 6.0 + 4.0 * warp).sin();
    let mottle = fbm(s ^ 2, x / 0.35, y / 0.35, 3);
    let k = 1.0 + 0.05 * ripple + 0.07 * mottle + 0.14 * grain(s ^ 3, x, y, 0.003);
    scale([0.80, 0.76, 0.62], k)
}

/// Seagrass: a dim sand bed under green blades leaning with the current.
pub(super) fn seagrass(s: u64, x: f32, y: f32) -> Rgb {
    let bed = scale(
        [0.55, 0.55, 0.42],
        1.0 + 0.1 * fbm(s, x / 0.3, y / 0.3, 2) + 0.1 * grain(s ^ 1, x, y, 0.004),
    );
    const CELL: f32 = 0.03;
    let (gx, gy) = (x / CELL, y / CELL);
    let (ix, iy) = (gx.floor() as i64, gy.floor() as i64);
    let lean = 0.9 + 0.6 * value_noise(s ^ 2, x / 1.5, y / 1.5);
    let mut out = bed;
    let mut best = f32::MAX;
    for cy in iy - 1..=iy + 1 {
        for cx in ix - 1..=ix + 1 {
            let h = hash(s ^ 3, cx, cy);
            for b in 0..2u64 {
                let ox = (cx as f32 + units(h, 1 + 5 * b)) * CELL;
                let oy = (cy as f32 + units(h, 2 + 5 * b)) * CELL;
                let a = lean + 0.7 * (units(h, 3 + 5 * b) - 0.5);
                let half = CELL * (0.45 + 0.5 * units(h, 4 + 5 * b));
                let (dx, dy) = (a.cos(), a.sin());
                let (px, py) = (x - ox, y - oy);
                let t = (px * dx + py * dy).clamp(-half, half);
                let (ex, ey) = (px - t * dx, py - t * dy);
                let d = (ex * ex + ey * ey).sqrt();
                let along = (t + half) / (2.0 * half);
                let width = 0.0035 * (1.0 - 0.6 * along);
                if d < width && d / width < best {
                    best = d / width;
                    let tone = 0.75 + 0.45 * units(h, 5 + 5 * b);
                    out = scale(lerp([0.18, 0.38, 0.12], [0.42, 0.50, 0.22], along), tone);
                }
            }
        }
    }
    out
}

/// Rubble: loose pebbles and coral fragments with dark gaps.
pub(super) fn rubble(s: u64, x: f32, y: f32) -> Rgb {
    const CELL: f32 = 0.035;
    let (wx, wy) = warp(s ^ 2, x, y, 0.05, 0.008);
    let w = worley(s, wx / CELL, wy / CELL);
    let tones: [Rgb; 4] = [
        [0.80, 0.77, 0.70],
        [0.71, 0.62, 0.53],
        [0.62, 0.61, 0.59],
        [0.76, 0.64, 0.63],
    ];
    let tone = tones[(w.id % 4) as usize];
    let pebble = scale(
        tone,
        (0.85 + 0.3 * units(w.id, 7)) * (1.08 - 0.45 * w.f1 * w.f1) + 0.06 * grain(s, x, y, 0.004),
    );
    let gap = scale([0.40, 0.38, 0.31], 1.0 + 0.2 * grain(s ^ 1, x, y, 0.004));
    lerp(gap, pebble, smoothstep(0.05, 0.17, w.f2 - w.f1))
}

/// Pavement: flat coralline crusts in pink-grey patches with turf, speckle, pits and a few
/// meandering cracks.
pub(super) fn pavement(s: u64, x: f32, y: f32) -> Rgb {
    let patches = smoothstep(-0.1, 0.15, fbm(s, x / 0.22, y / 0.22, 3));
    let crust = lerp([0.68, 0.56, 0.56], [0.56, 0.56, 0.43], patches);
    let k = 1.0 + 0.06 * fbm(s ^ 1, x / 0.8, y / 0.8, 2) + 0.08 * grain(s ^ 2, x, y, 0.004);
    let (wx, wy) = warp(s ^ 4, x, y, 0.5, 0.12);
    let cracks = worley(s ^ 3, wx / 0.5, wy / 0.5);
    let mask = smoothstep(0.0, 0.3, fbm(s ^ 5, x / 0.6, y / 0.6, 2));
    let crack = 1.0 - 0.4 * mask * (1.0 - smoothstep(0.0, 0.025, cracks.f2 - cracks.f1));
    let pits = worley(s ^ 6, x / 0.02, y / 0.02);
    let pit = if pits.f1 < 0.12 && units(pits.id, 1) < 0.3 {
        0.7
    } else {
        1.0
    };
    scale(crust, k * crack * pit)
}

/// Coordinates displaced by smooth noise of scale `len` and amplitude `amp` (metres), so
/// cellular patterns lose their straight edges.
pub(super) fn warp(s: u64, x: f32, y: f32, len: f32, amp: f32) -> (f32, f32) {
    (
        x + amp * fbm(s, x / len, y / len, 2),
        y + amp * fbm(s ^ 0x77, x / len, y / len, 2),
    )
}

/// Reef framework: knobbly dead and living coral of mixed sizes with deep, irregular
/// crevices and patches of algal film.
pub(super) fn reef(s: u64, x: f32, y: f32) -> Rgb {
    let (wx, wy) = warp(s ^ 3, x, y, 0.15, 0.06);
    let crevice = 0.08 + 0.25 * (0.5 + 0.5 * value_noise(s ^ 8, x / 0.08, y / 0.08));
    // Knobs of one scale: dome shading lit from the north-west, dark crevices between.
    let knobs = |seed: u64, cell: f32| {
        let w = worley(seed, wx / cell, wy / cell);
        let lit = -(w.dx + w.dy) / (w.f1 * 1.414 + 1e-3) * w.f1;
        let shade = (0.45 + 0.6 * (1.0 - w.f1 * w.f1) + 0.3 * lit)
            * (0.2 + 0.8 * smoothstep(0.0, crevice, w.f2 - w.f1));
        (shade, units(w.id, 4))
    };
    // Coarse heads in some places, fine branching knobs in others.
    let coarse = smoothstep(-0.2, 0.2, fbm(s ^ 7, x / 0.5, y / 0.5, 2));
    let (fine_shade, fine_id) = knobs(s, 0.045);
    let (big_shade, big_id) = knobs(s ^ 9, 0.1);
    let shade = fine_shade + (big_shade - fine_shade) * coarse;
    let id = if coarse > 0.5 { big_id } else { fine_id };
    let (vx, vy) = warp(s ^ 4, x, y, 0.05, 0.012);
    let small = worley(s ^ 1, vx / 0.02, vy / 0.02);
    let algae = smoothstep(-0.2, 0.3, fbm(s ^ 2, x / 0.25, y / 0.25, 3));
    let tone = lerp([0.60, 0.48, 0.32], [0.46, 0.40, 0.35], id);
    let base = lerp(tone, [0.40, 0.45, 0.25], algae);
    let relief = 0.85 + 0.3 * fbm(s ^ 5, x / 0.4, y / 0.4, 2);
    let shade = shade * (0.75 + 0.4 * (1.0 - small.f1)) * relief;
    scale(base, shade.max(0.04) + 0.05 * grain(s ^ 6, x, y, 0.004))
}

/// Sponge garden: dark rock with orange, red-brown and grey tube sponges.
pub(super) fn sponge(s: u64, x: f32, y: f32) -> Rgb {
    let rock = scale(
        [0.42, 0.40, 0.36],
        1.0 + 0.15 * fbm(s, x / 0.2, y / 0.2, 3) + 0.1 * grain(s ^ 1, x, y, 0.004),
    );
    let w = worley(s ^ 2, x / 0.09, y / 0.09);
    let radius = 0.28 + 0.17 * units(w.id, 1);
    if w.f1 >= radius {
        return rock;
    }
    let tones: [Rgb; 3] = [[0.85, 0.45, 0.17], [0.60, 0.24, 0.15], [0.50, 0.40, 0.36]];
    let tone = tones[(w.id % 3) as usize];
    if w.f1 < 0.38 * radius {
        return scale([0.12, 0.07, 0.05], 1.0 + 0.5 * w.f1 / radius);
    }
    scale(
        tone,
        0.75 + 0.45 * (w.f1 / radius) + 0.08 * grain(s ^ 3, x, y, 0.004),
    )
}

/// Bare rock: grey boulders with cracks, grain and faint lichen-like film.
pub(super) fn rock(s: u64, x: f32, y: f32) -> Rgb {
    let (wx, wy) = warp(s ^ 4, x, y, 0.6, 0.15);
    let w = worley(s, wx / 0.45, wy / 0.45);
    let film = smoothstep(0.2, 0.5, fbm(s ^ 1, x / 0.3, y / 0.3, 3));
    let base = lerp([0.50, 0.50, 0.49], [0.45, 0.48, 0.42], film);
    let tone = 0.85 + 0.25 * units(w.id, 3);
    let k = tone * (1.05 - 0.35 * w.f1 * w.f1) * (1.0 + 0.15 * fbm(s ^ 2, x / 0.5, y / 0.5, 3))
        + 0.1 * grain(s ^ 3, x, y, 0.004);
    let crack = 1.0 - 0.55 * (1.0 - smoothstep(0.0, 0.03, w.f2 - w.f1));
    scale(base, k * crack)
}
