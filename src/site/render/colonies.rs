//! The colonies' look: sea fans, mounds and plumes drawn over the habitats, with shadows.

use super::noise::{fbm, grain, hash, lerp, scale, units, value_noise, worley, Rgb};
use crate::site::synthetic::Colony;

/// How a colony appears at a point: inside it (with its colour), in its shadow, or neither.
pub(super) enum Hit {
    Inside(Rgb),
    Shadow,
    Miss,
}

/// The colonies' shapes extend at most this far from their centre, in radii (shadow
/// included).
pub(super) const COLONY_REACH: f64 = 1.2;
/// The sun comes from the north-west: shadows fall this many radii to the south-east.
pub(super) const SHADOW_OFFSET: f32 = 0.12;
pub(super) const SHADOW: f32 = 0.68;

pub(super) fn colony_at(seed: u64, index: usize, c: &Colony, x: f32, y: f32, bg: Rgb) -> Hit {
    let h = hash(seed ^ 0xC010_41E5, index as i64, c.species as i64);
    let (dx, dy, r) = (x - c.x as f32, y - c.y as f32, c.r as f32);
    let shape = |dx: f32, dy: f32| match c.species {
        0 => sea_fan(h, dx, dy, r, x, y, bg),
        1 => mound(h, dx, dy, r, x, y),
        _ => plumes(h, dx, dy, r, x, y),
    };
    if let Some(colour) = shape(dx, dy) {
        return Hit::Inside(colour);
    }
    let o = SHADOW_OFFSET * r;
    match shape(dx - o, dy - o) {
        Some(_) => Hit::Shadow,
        None => Hit::Miss,
    }
}

/// Orbicella: a tan-brown massive mound with a lobed outline, dome shading and a bumpy
/// surface of corallites.
pub(super) fn mound(h: u64, dx: f32, dy: f32, r: f32, x: f32, y: f32) -> Option<Rgb> {
    let rho = (dx * dx + dy * dy).sqrt() / r;
    if rho >= 1.0 {
        return None;
    }
    let theta = dy.atan2(dx);
    let k = units(h, 1) * 50.0;
    let edge =
        0.8 + 0.2 * (0.5 + 0.5 * value_noise(h, 1.8 * theta.cos() + k, 1.8 * theta.sin() + k));
    if rho >= edge {
        return None;
    }
    let q = rho / edge;
    let height = (1.0 - q * q).sqrt();
    let base = lerp([0.72, 0.50, 0.24], [0.64, 0.44, 0.20], units(h, 2));
    let lobes = fbm(h ^ 1, x / 0.05, y / 0.05, 2);
    let bumps = worley(h ^ 2, x / 0.015, y / 0.015);
    let lit = -(dx + dy) / (1.414 * r * edge);
    let shade =
        (0.55 + 0.35 * height + 0.25 * lit) * (0.8 + 0.4 * (1.0 - bumps.f1)) * (1.0 + 0.15 * lobes);
    let rim = if q > 0.9 { 1.12 } else { 1.0 };
    Some(scale(base, shade * rim))
}

/// Gorgonia: a purple sea fan, an oval blade of thick branches radiating from its holdfast
/// with a fine mesh between them through which the bottom shows.
#[allow(clippy::too_many_arguments)]
pub(super) fn sea_fan(h: u64, dx: f32, dy: f32, r: f32, x: f32, y: f32, bg: Rgb) -> Option<Rgb> {
    let phi = units(h, 1) * std::f32::consts::TAU;
    let (u, v) = (
        dx * phi.cos() + dy * phi.sin(),
        -dx * phi.sin() + dy * phi.cos(),
    );
    let (a, b) = (r, r * (0.55 + 0.2 * units(h, 2)));
    let e = (u / a).powi(2) + (v / b).powi(2);
    let theta = v.atan2(u);
    let edge = 0.85 + 0.15 * value_noise(h, 2.0 * theta.cos(), 2.0 * theta.sin());
    if e >= edge {
        return None;
    }
    // Polar coordinates about the holdfast at the blade's southern end (v = +b).
    let (bu, bv) = (u, b - v);
    let dist = (bu * bu + bv * bv).sqrt();
    let psi = bu.atan2(bv.max(1e-6));
    let branches = 9.0 + (h % 6) as f32;
    let wobble = 0.2 * value_noise(h ^ 3, dist / 0.04, 0.0);
    let f = psi * branches / std::f32::consts::PI + wobble;
    let off = (f - f.round()).abs() * std::f32::consts::PI / branches * dist;
    let purple = lerp([0.50, 0.19, 0.55], [0.58, 0.24, 0.52], units(h, 4));
    if off < 0.006 || dist < 0.12 * r {
        return Some(scale(purple, 1.15 + 0.1 * grain(h, x, y, 0.004)));
    }
    let mesh = value_noise(h ^ 5, x / 0.006, y / 0.006);
    let cover = if mesh > -0.25 { 0.8 } else { 0.35 };
    Some(lerp(bg, scale(purple, 0.85), cover))
}

/// Antillogorgia: yellow-olive sea plumes, feathery branches radiating from a base.
pub(super) fn plumes(h: u64, dx: f32, dy: f32, r: f32, x: f32, y: f32) -> Option<Rgb> {
    let rho = (dx * dx + dy * dy).sqrt();
    if rho >= r {
        return None;
    }
    let colour = scale([0.72, 0.66, 0.27], 0.85 + 0.3 * units(h, 1));
    if rho < 0.12 * r {
        return Some(scale([0.50, 0.42, 0.20], 1.0 + 0.1 * grain(h, x, y, 0.004)));
    }
    let n = 5 + (h % 5) as usize;
    let mut best: Option<(f32, f32, f32)> = None;
    for k in 0..n {
        let alpha = (k as f32 + 0.6 * units(h, 10 + k as u64)) / n as f32 * std::f32::consts::TAU;
        let length = r * (0.7 + 0.3 * units(h, 30 + k as u64));
        let width = r * (0.15 + 0.07 * units(h, 50 + k as u64));
        let (cx, cy) = (alpha.cos(), alpha.sin());
        let t = dx * cx + dy * cy;
        if t <= 0.0 || t >= length {
            continue;
        }
        let perp = (dy * cx - dx * cy).abs();
        let half = width * (std::f32::consts::PI * t / length).sin().powf(0.6) + 0.01 * r;
        if perp < half && best.is_none_or(|(q, _, _)| perp / half < q) {
            best = Some((perp / half, t, perp));
        }
    }
    let (q, t, perp) = best?;
    if q < 0.12 {
        return Some(scale(colour, 0.72));
    }
    let pinnules = (std::f32::consts::TAU * (t + 0.7 * perp) / 0.011).sin();
    Some(scale(
        colour,
        0.9 + 0.12 * pinnules - 0.15 * q + 0.06 * grain(h ^ 1, x, y, 0.004),
    ))
}
