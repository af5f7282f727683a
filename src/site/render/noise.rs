//! Procedural noise and colour helpers: pure functions of position and seed, so every
//! pixel of a render can be computed on its own (and in parallel).

pub(super) fn mix64(mut h: u64) -> u64 {
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    h = h.wrapping_mul(0xC4CE_B9FE_1A85_EC53);
    h ^ (h >> 33)
}

pub(super) fn hash(seed: u64, a: i64, b: i64) -> u64 {
    mix64(
        seed ^ (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (b as u64)
                .wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
                .rotate_left(17),
    )
}

/// A uniform value in [0, 1) from a hash.
pub(super) fn unit(h: u64) -> f32 {
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// A hash split into independent uniforms.
pub(super) fn units(h: u64, k: u64) -> f32 {
    unit(mix64(h ^ k.wrapping_mul(0xD6E8_FEB8_6659_FD93)))
}

pub(super) fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Value noise in [-1, 1] with unit lattice spacing.
pub(super) fn value_noise(seed: u64, x: f32, y: f32) -> f32 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = (smooth(x - fx), smooth(y - fy));
    let v = |dx: i64, dy: i64| unit(hash(seed, ix + dx, iy + dy));
    let a = v(0, 0) + (v(1, 0) - v(0, 0)) * tx;
    let b = v(0, 1) + (v(1, 1) - v(0, 1)) * tx;
    2.0 * (a + (b - a) * ty) - 1.0
}

/// Fractal value noise in about [-1, 1]: `octaves` octaves, halving scale and amplitude.
pub(super) fn fbm(seed: u64, x: f32, y: f32, octaves: u32) -> f32 {
    let (mut sum, mut amp, mut freq, mut norm) = (0.0, 1.0, 1.0, 0.0);
    for o in 0..octaves {
        sum += amp * value_noise(seed.wrapping_add(o as u64 * 7919), x * freq, y * freq);
        norm += amp;
        amp *= 0.5;
        freq *= 2.03;
    }
    sum / norm
}

/// Cellular noise with one jittered point per unit cell: distances to the nearest and
/// second-nearest points, the nearest point's id and the offset from it.
pub(super) struct Worley {
    pub(super) f1: f32,
    pub(super) f2: f32,
    pub(super) id: u64,
    pub(super) dx: f32,
    pub(super) dy: f32,
}

pub(super) fn worley(seed: u64, x: f32, y: f32) -> Worley {
    let (ix, iy) = (x.floor() as i64, y.floor() as i64);
    let mut w = Worley {
        f1: f32::MAX,
        f2: f32::MAX,
        id: 0,
        dx: 0.0,
        dy: 0.0,
    };
    for cy in iy - 1..=iy + 1 {
        for cx in ix - 1..=ix + 1 {
            let h = hash(seed, cx, cy);
            let px = cx as f32 + 0.1 + 0.8 * units(h, 1);
            let py = cy as f32 + 0.1 + 0.8 * units(h, 2);
            let (dx, dy) = (x - px, y - py);
            let d = (dx * dx + dy * dy).sqrt();
            if d < w.f1 {
                w.f2 = w.f1;
                w.f1 = d;
                w.id = h;
                w.dx = dx;
                w.dy = dy;
            } else if d < w.f2 {
                w.f2 = d;
            }
        }
    }
    w
}

pub(super) fn smoothstep(a: f32, b: f32, x: f32) -> f32 {
    smooth(((x - a) / (b - a)).clamp(0.0, 1.0))
}

pub(super) type Rgb = [f32; 3];

pub(super) fn lerp(a: Rgb, b: Rgb, t: f32) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

pub(super) fn scale(c: Rgb, k: f32) -> Rgb {
    [c[0] * k, c[1] * k, c[2] * k]
}

/// Fine per-position grain in [-0.5, 0.5), on a lattice of `cell` metres.
pub(super) fn grain(seed: u64, x: f32, y: f32, cell: f32) -> f32 {
    unit(hash(
        seed,
        (x / cell).floor() as i64,
        (y / cell).floor() as i64,
    )) - 0.5
}

/// A colour channel in [0, 1] to 8 bits.
pub(super) fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}
