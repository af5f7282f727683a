//! The synthetic reef as imagery: draws a synthetic site's ground plan (its habitat layout
//! and colony discs, shared with [`super::synthetic::generate`]) into a site directory that
//! [`super::manifest::SiteDir`] loads, so the real pipeline (embed → simulate) runs on
//! pixels instead of generated embeddings.
//!
//! The orthomosaic is rendered at the camera's resolution (`image_px` over a footprint of
//! `footprint_cells` cells), with a margin of half a footprint so edge images are complete.
//! Every pixel is a pure function of its position and the seed: habitats from the plan's
//! habitat logits perturbed by smooth noise, each with its own texture, then the colonies
//! drawn over them with their own shapes, then a slow drift of light and tint across the
//! site. Each camera sits on a cell centre with a few centimetres of jitter (snapped to the
//! pixel grid and written truthfully to `cameras.csv`); its image is cut from the
//! orthomosaic and given an exposure, white balance, depth cast, vignette and sensor noise
//! of its own. Same spec, same bytes.

use super::manifest::CAMERAS_HEADER;
use super::synthetic::{
    Colony, GroundPlan, Habitat, SiteKind, SyntheticSpec, HABITAT_COUNT, SPECIES,
};
use crate::report::write_atomic;
use crate::{Error, Result};
use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Label values of [`SPECIES`] in `labels.png`.
pub const SPECIES_LABELS: [u8; 3] = [1, 2, 3];

/// The label value of a habitat in `labels.png`: 10 + its index.
pub fn habitat_label(h: Habitat) -> u8 {
    10 + h as u8
}

/// What to render. Defaults give the paper's geometry at DINOv2's input size.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderSpec {
    pub kind: SiteKind,
    /// Seeds the layout and colonies (as in the synthetic site) and every texture.
    pub seed: u64,
    /// Cells per side (default 30).
    pub grid: usize,
    /// Side of the site in metres (default 20).
    pub site_m: f64,
    /// Side of each square image in pixels (default 518).
    pub image_px: usize,
    /// Image footprint in cells per side (default 3).
    pub footprint_cells: usize,
    /// Largest camera position jitter in metres along each axis (default 0.03).
    pub jitter_m: f64,
    /// JPEG quality of the images (default 90).
    pub jpeg_quality: u8,
    /// Longest side of `ortho_thumb.png` (default 1024).
    pub thumb_px: usize,
}

impl RenderSpec {
    /// The synthetic site's layout defaults (seed, grid, size, footprint), rendered at
    /// DINOv2's input size.
    pub fn new(kind: SiteKind) -> Self {
        let layout = SyntheticSpec::new(kind);
        Self {
            kind,
            seed: layout.seed,
            grid: layout.grid,
            site_m: layout.site_m,
            image_px: 518,
            footprint_cells: layout.footprint_cells,
            jitter_m: 0.03,
            jpeg_quality: 90,
            thumb_px: 1024,
        }
    }

    fn validate(&self) -> Result<()> {
        if self.grid < 2 {
            return Err(Error::config("grid", self.grid, "must be ≥ 2"));
        }
        if !(self.site_m.is_finite() && self.site_m > 0.0) {
            return Err(Error::config(
                "site_m",
                self.site_m,
                "must be a finite number > 0",
            ));
        }
        if !(16..=4096).contains(&self.image_px) {
            return Err(Error::config(
                "image_px",
                self.image_px,
                "must be in 16..=4096",
            ));
        }
        if self.footprint_cells < 1 {
            return Err(Error::config(
                "footprint_cells",
                self.footprint_cells,
                "must be ≥ 1",
            ));
        }
        let half_cell = self.site_m / self.grid as f64 / 2.0;
        if !(self.jitter_m.is_finite() && (0.0..half_cell).contains(&self.jitter_m)) {
            return Err(Error::config(
                "jitter_m",
                self.jitter_m,
                format!("must be ≥ 0 and under half a cell ({half_cell} m)"),
            ));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(Error::config(
                "jpeg_quality",
                self.jpeg_quality,
                "must be in 1..=100",
            ));
        }
        if self.thumb_px < 16 {
            return Err(Error::config("thumb_px", self.thumb_px, "must be ≥ 16"));
        }
        Ok(())
    }
}

/// What a render produced.
#[derive(Debug, Clone)]
pub struct Rendered {
    pub dir: PathBuf,
    /// Side of the orthomosaic and label raster in pixels (the grid extent).
    pub ortho_px: usize,
    pub px_per_m: f64,
    pub images: usize,
    pub colonies: usize,
    /// Seconds spent in each phase, in order.
    pub timings: Vec<(&'static str, f64)>,
}

/// The pixel geometry of a render: the grid extent is `n` px at `ppm` px/m, inside a canvas
/// with a margin of `margin` px on every side.
struct Geometry {
    n: usize,
    ppm: f64,
    margin: usize,
    side: usize,
}

impl Geometry {
    fn new(spec: &RenderSpec) -> Geometry {
        let cell_m = spec.site_m / spec.grid as f64;
        let nominal_ppm = spec.image_px as f64 / (cell_m * spec.footprint_cells as f64);
        let n = ((spec.site_m * nominal_ppm).round() as usize).max(spec.grid);
        let ppm = n as f64 / spec.site_m;
        let margin = spec.image_px / 2 + (spec.jitter_m * ppm).ceil() as usize + 2;
        Geometry {
            n,
            ppm,
            margin,
            side: n + 2 * margin,
        }
    }
    /// Metres (crate frame) of a canvas pixel's centre along one axis.
    fn metres(&self, i: usize) -> f64 {
        (i as f64 - self.margin as f64 + 0.5) / self.ppm
    }
}

/// Renders the site directory into `out` (created if missing; files are overwritten).
pub fn render_site(spec: &RenderSpec, out: &Path) -> Result<Rendered> {
    spec.validate()?;
    let mut synth = SyntheticSpec::new(spec.kind);
    synth.seed = spec.seed;
    synth.grid = spec.grid;
    synth.site_m = spec.site_m;
    synth.footprint_cells = spec.footprint_cells;
    let plan = GroundPlan::new(&synth);
    let geo = Geometry::new(spec);
    let image_dir = out.join("images");
    std::fs::create_dir_all(&image_dir)
        .map_err(|e| Error::io("create directory", &image_dir, e))?;

    let mut timings = Vec::new();
    let mut clock = std::time::Instant::now();
    let mut lap = |name: &'static str| {
        timings.push((name, clock.elapsed().as_secs_f64()));
        clock = std::time::Instant::now();
    };
    let (rgb, labels) = paint(spec, &plan, &geo);
    lap("paint");
    write_rasters(spec, &geo, &rgb, &labels, out)?;
    drop(labels);
    lap("rasters");
    let cameras = place_cameras(spec, &geo);
    write_images(spec, &geo, &rgb, &cameras, &image_dir)?;
    lap("images");
    // site.toml last: a directory that has one is complete.
    write_atomic(
        &out.join("cameras.csv"),
        cameras_csv(spec, &geo, &cameras).as_bytes(),
    )?;
    write_atomic(&out.join("site.toml"), site_toml(spec).as_bytes())?;
    Ok(Rendered {
        dir: out.to_path_buf(),
        ortho_px: geo.n,
        px_per_m: geo.ppm,
        images: cameras.len(),
        colonies: plan.colonies().len(),
        timings,
    })
}

// ---------------------------------------------------------------------------------------
// Procedural noise: pure functions of position and seed.

fn mix64(mut h: u64) -> u64 {
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    h = h.wrapping_mul(0xC4CE_B9FE_1A85_EC53);
    h ^ (h >> 33)
}

fn hash(seed: u64, a: i64, b: i64) -> u64 {
    mix64(
        seed ^ (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (b as u64)
                .wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
                .rotate_left(17),
    )
}

/// A uniform value in [0, 1) from a hash.
fn unit(h: u64) -> f32 {
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// A hash split into independent uniforms.
fn units(h: u64, k: u64) -> f32 {
    unit(mix64(h ^ k.wrapping_mul(0xD6E8_FEB8_6659_FD93)))
}

fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Value noise in [-1, 1] with unit lattice spacing.
fn value_noise(seed: u64, x: f32, y: f32) -> f32 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = (smooth(x - fx), smooth(y - fy));
    let v = |dx: i64, dy: i64| unit(hash(seed, ix + dx, iy + dy));
    let a = v(0, 0) + (v(1, 0) - v(0, 0)) * tx;
    let b = v(0, 1) + (v(1, 1) - v(0, 1)) * tx;
    2.0 * (a + (b - a) * ty) - 1.0
}

/// Fractal value noise in about [-1, 1]: `octaves` octaves, halving scale and amplitude.
fn fbm(seed: u64, x: f32, y: f32, octaves: u32) -> f32 {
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
struct Worley {
    f1: f32,
    f2: f32,
    id: u64,
    dx: f32,
    dy: f32,
}

fn worley(seed: u64, x: f32, y: f32) -> Worley {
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

fn smoothstep(a: f32, b: f32, x: f32) -> f32 {
    smooth(((x - a) / (b - a)).clamp(0.0, 1.0))
}

type Rgb = [f32; 3];

fn lerp(a: Rgb, b: Rgb, t: f32) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn scale(c: Rgb, k: f32) -> Rgb {
    [c[0] * k, c[1] * k, c[2] * k]
}

/// Fine per-position grain in [-0.5, 0.5), on a lattice of `cell` metres.
fn grain(seed: u64, x: f32, y: f32, cell: f32) -> f32 {
    unit(hash(
        seed,
        (x / cell).floor() as i64,
        (y / cell).floor() as i64,
    )) - 0.5
}

// ---------------------------------------------------------------------------------------
// Habitats.

/// Smooth noise amplitude added to the habitat logits: habitat boundaries meander and
/// mixed areas break into patches.
const HABITAT_NOISE: f32 = 1.5;
/// Logit margin over which two habitats blend at their boundary.
const HABITAT_BLEND: f32 = 0.12;
/// Spacing (m) of the lattice on which the plan's habitat logits are sampled.
const LOGIT_LATTICE_M: f64 = 0.05;

/// Smooth site-wide fields per lattice point: the plan's habitat logits, then the light
/// gain per colour channel (the look's drift across the site).
const FIELDS: usize = HABITAT_COUNT + 3;

/// The smooth fields sampled on a lattice over the canvas, bilinearly interpolated.
struct Lattice {
    origin: f64,
    n: usize,
    values: Vec<[f32; FIELDS]>,
}

impl Lattice {
    fn new(plan: &GroundPlan, geo: &Geometry, seed: u64, drift: f32) -> Lattice {
        let origin = geo.metres(0) - LOGIT_LATTICE_M;
        let n = ((geo.side as f64 / geo.ppm) / LOGIT_LATTICE_M).ceil() as usize + 3;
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
    fn at(&self, x: f64, y: f64) -> [f32; FIELDS] {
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
fn habitat_at(seed: u64, logits: &[f32], x: f32, y: f32) -> (usize, usize, f32) {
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

fn habitat_colour(h: Habitat, seed: u64, x: f32, y: f32) -> Rgb {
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
fn sand(s: u64, x: f32, y: f32) -> Rgb {
    let warp = fbm(s, x / 0.7, y / 0.7, 2);
    let ripple = ((0.8 * x + 0.6 * y) / 0.085 * std::f32::consts::TAU / 6.0 + 4.0 * warp).sin();
    let mottle = fbm(s ^ 2, x / 0.35, y / 0.35, 3);
    let k = 1.0 + 0.05 * ripple + 0.07 * mottle + 0.14 * grain(s ^ 3, x, y, 0.003);
    scale([0.80, 0.76, 0.62], k)
}

/// Seagrass: a dim sand bed under green blades leaning with the current.
fn seagrass(s: u64, x: f32, y: f32) -> Rgb {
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
fn rubble(s: u64, x: f32, y: f32) -> Rgb {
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
fn pavement(s: u64, x: f32, y: f32) -> Rgb {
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
fn warp(s: u64, x: f32, y: f32, len: f32, amp: f32) -> (f32, f32) {
    (
        x + amp * fbm(s, x / len, y / len, 2),
        y + amp * fbm(s ^ 0x77, x / len, y / len, 2),
    )
}

/// Reef framework: knobbly dead and living coral of mixed sizes with deep, irregular
/// crevices and patches of algal film.
fn reef(s: u64, x: f32, y: f32) -> Rgb {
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
fn sponge(s: u64, x: f32, y: f32) -> Rgb {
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
fn rock(s: u64, x: f32, y: f32) -> Rgb {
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

// ---------------------------------------------------------------------------------------
// Colonies.

/// How a colony appears at a point: inside it (with its colour), in its shadow, or neither.
enum Hit {
    Inside(Rgb),
    Shadow,
    Miss,
}

/// The colonies' shapes extend at most this far from their centre, in radii (shadow
/// included).
const COLONY_REACH: f64 = 1.2;
/// The sun comes from the north-west: shadows fall this many radii to the south-east.
const SHADOW_OFFSET: f32 = 0.12;
const SHADOW: f32 = 0.68;

fn colony_at(seed: u64, index: usize, c: &Colony, x: f32, y: f32, bg: Rgb) -> Hit {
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
fn mound(h: u64, dx: f32, dy: f32, r: f32, x: f32, y: f32) -> Option<Rgb> {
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
fn sea_fan(h: u64, dx: f32, dy: f32, r: f32, x: f32, y: f32, bg: Rgb) -> Option<Rgb> {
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
fn plumes(h: u64, dx: f32, dy: f32, r: f32, x: f32, y: f32) -> Option<Rgb> {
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

// ---------------------------------------------------------------------------------------
// Painting, cameras and files.

/// The canvas: RGB and labels, row-major from the north-west corner of the margin.
fn paint(spec: &RenderSpec, plan: &GroundPlan, geo: &Geometry) -> (Vec<u8>, Vec<u8>) {
    let seed = mix64(spec.seed ^ 0x005E_ED0F_0A11);
    let side = geo.side;
    // The look of the seafloor drifts across the site: strongly at sparse, little at uniform.
    let drift = match spec.kind {
        SiteKind::Sparse => 0.22,
        SiteKind::Uniform => 0.07,
    };
    let lattice = Lattice::new(plan, geo, seed, drift);
    let colonies = plan.colonies();
    let mut rgb = vec![0u8; side * side * 3];
    let mut labels = vec![0u8; side * side];
    rgb.par_chunks_mut(side * 3)
        .zip(labels.par_chunks_mut(side))
        .enumerate()
        .for_each(|(j, (row, label_row))| {
            let ym = geo.metres(j);
            let near: Vec<(usize, &Colony)> = colonies
                .iter()
                .enumerate()
                .filter(|(_, c)| (c.y - ym).abs() <= COLONY_REACH * c.r)
                .collect();
            let y = ym as f32;
            for i in 0..side {
                let xm = geo.metres(i);
                let x = xm as f32;
                let fields = lattice.at(xm, ym);
                let (h1, h2, w) = habitat_at(seed, &fields[..HABITAT_COUNT], x, y);
                let mut c = habitat_colour(Habitat::ALL[h1], seed, x, y);
                if w > 0.0 {
                    c = lerp(c, habitat_colour(Habitat::ALL[h2], seed, x, y), w);
                }
                let mut label = habitat_label(Habitat::ALL[h1]);
                for &(k, col) in &near {
                    if (col.x - xm).abs() > COLONY_REACH * col.r {
                        continue;
                    }
                    match colony_at(seed, k, col, x, y, c) {
                        Hit::Inside(colour) => {
                            c = colour;
                            label = SPECIES_LABELS[col.species];
                        }
                        Hit::Shadow => c = scale(c, SHADOW),
                        Hit::Miss => {}
                    }
                }
                for ch in 0..3 {
                    row[3 * i + ch] = to_u8(c[ch] * fields[HABITAT_COUNT + ch]);
                }
                label_row[i] = label;
            }
        });
    (rgb, labels)
}

fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// The grid extent of a canvas with `channels` channels.
fn crop(geo: &Geometry, canvas: &[u8], channels: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(geo.n * geo.n * channels);
    for j in geo.margin..geo.margin + geo.n {
        let start = (j * geo.side + geo.margin) * channels;
        out.extend_from_slice(&canvas[start..start + geo.n * channels]);
    }
    out
}

fn png(path: &Path, pixels: &[u8], w: usize, h: usize, colour: ExtendedColorType) -> Result<()> {
    let mut bytes = Vec::new();
    PngEncoder::new_with_quality(&mut bytes, CompressionType::Fast, FilterType::Adaptive)
        .write_image(pixels, w as u32, h as u32, colour)
        .map_err(|e| Error::format(path, format!("cannot encode PNG: {e}")))?;
    write_atomic(path, &bytes)
}

/// `ortho.png` and `labels.png` over the grid extent, and `ortho_thumb.png`.
fn write_rasters(
    spec: &RenderSpec,
    geo: &Geometry,
    rgb: &[u8],
    labels: &[u8],
    out: &Path,
) -> Result<()> {
    let n = geo.n;
    let ortho = crop(geo, rgb, 3);
    png(
        &out.join("labels.png"),
        &crop(geo, labels, 1),
        n,
        n,
        ExtendedColorType::L8,
    )?;
    let thumb_side = n.min(spec.thumb_px) as u32;
    let full = image::RgbImage::from_raw(n as u32, n as u32, ortho)
        .ok_or_else(|| Error::input("orthomosaic", "buffer does not match its size"))?;
    let thumb = image::imageops::thumbnail(&full, thumb_side, thumb_side);
    png(
        &out.join("ortho_thumb.png"),
        thumb.as_raw(),
        thumb_side as usize,
        thumb_side as usize,
        ExtendedColorType::Rgb8,
    )?;
    png(
        &out.join("ortho.png"),
        full.as_raw(),
        n,
        n,
        ExtendedColorType::Rgb8,
    )
}

/// A camera: its image's top-left canvas pixel and its file name.
struct Shot {
    x0: usize,
    y0: usize,
    name: String,
}

/// One camera per cell centre, row-major, jittered by up to `jitter_m` and snapped to the
/// pixel grid so the image is an exact cut of the orthomosaic.
fn place_cameras(spec: &RenderSpec, geo: &Geometry) -> Vec<Shot> {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    rng.set_stream(0x00CA_3E7A);
    let jitter = spec.jitter_m * geo.ppm;
    let cell_px = geo.n as f64 / spec.grid as f64;
    let half = spec.image_px as f64 / 2.0;
    let max0 = (geo.side - spec.image_px) as f64;
    let mut shots = Vec::with_capacity(spec.grid * spec.grid);
    for row in 0..spec.grid {
        for col in 0..spec.grid {
            let (jx, jy) = if jitter > 0.0 {
                (
                    rng.random_range(-jitter..=jitter),
                    rng.random_range(-jitter..=jitter),
                )
            } else {
                (0.0, 0.0)
            };
            let cx = geo.margin as f64 + (col as f64 + 0.5) * cell_px + jx;
            let cy = geo.margin as f64 + (row as f64 + 0.5) * cell_px + jy;
            shots.push(Shot {
                x0: (cx - half).round().clamp(0.0, max0) as usize,
                y0: (cy - half).round().clamp(0.0, max0) as usize,
                name: format!("img_{row:03}_{col:03}.jpg"),
            });
        }
    }
    shots
}

/// Cuts, degrades like AUV imagery, encodes and writes every camera's image.
fn write_images(
    spec: &RenderSpec,
    geo: &Geometry,
    rgb: &[u8],
    shots: &[Shot],
    dir: &Path,
) -> Result<()> {
    let px = spec.image_px;
    shots.par_iter().enumerate().try_for_each(|(index, shot)| {
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
        rng.set_stream(0x1_0000_0000 + index as u64);
        let exposure: f32 = rng.random_range(0.82..1.18);
        let wb: Rgb = [
            rng.random_range(0.94..1.06),
            rng.random_range(0.97..1.03),
            rng.random_range(0.94..1.06),
        ];
        let depth: f32 = rng.random_range(0.12..0.32);
        let vignette: f32 = rng.random_range(0.25..0.5);
        let (vx, vy): (f32, f32) = (rng.random_range(-0.08..0.08), rng.random_range(-0.08..0.08));
        let sigma: f32 = rng.random_range(1.0..3.0) / 255.0;
        // Water absorbs red first; scattered light adds a blue-green veil.
        let keep: Rgb = [1.0 - 0.9 * depth, 1.0 - 0.25 * depth, 1.0 - 0.1 * depth];
        let veil: Rgb = scale([0.02, 0.22, 0.26], 0.5 * depth);
        let mut img = vec![0u8; px * px * 3];
        for (v, line) in img.chunks_exact_mut(px * 3).enumerate() {
            let src = ((shot.y0 + v) * geo.side + shot.x0) * 3;
            let source = &rgb[src..src + px * 3];
            let fy = (v as f32 + 0.5) / px as f32 - 0.5 - vy;
            for u in 0..px {
                let fx = (u as f32 + 0.5) / px as f32 - 0.5 - vx;
                let gain = exposure * (1.0 - vignette * (fx * fx + fy * fy) * 2.0);
                // Sensor noise: per channel the sum of two 16-bit uniforms (triangular,
                // scaled to standard deviation sigma), six of them from two draws.
                let bits = [rng.random::<u64>(), rng.random::<u64>()];
                for ch in 0..3 {
                    let pick = |k: usize| (bits[k / 4] >> (16 * (k % 4))) as u16 as f32 / 65536.0;
                    let noise = (pick(2 * ch) + pick(2 * ch + 1) - 1.0) * 2.45 * sigma;
                    let c = source[3 * u + ch] as f32 / 255.0;
                    line[3 * u + ch] = to_u8((c * wb[ch] * keep[ch] + veil[ch]) * gain + noise);
                }
            }
        }
        let path = dir.join(&shot.name);
        let mut bytes = Vec::with_capacity(px * px / 2);
        JpegEncoder::new_with_quality(&mut bytes, spec.jpeg_quality)
            .encode(&img, px as u32, px as u32, ExtendedColorType::Rgb8)
            .map_err(|e| Error::format(&path, format!("cannot encode JPEG: {e}")))?;
        write_atomic(&path, &bytes)
    })
}

/// `cameras.csv` in the site frame (origin at the grid's south-west corner, y north).
fn cameras_csv(spec: &RenderSpec, geo: &Geometry, shots: &[Shot]) -> String {
    let half = spec.image_px as f64 / 2.0;
    let footprint = spec.image_px as f64 / geo.ppm;
    let mut out = format!("{CAMERAS_HEADER}\n");
    for s in shots {
        let x = (s.x0 as f64 + half - geo.margin as f64) / geo.ppm;
        let y_south = (s.y0 as f64 + half - geo.margin as f64) / geo.ppm;
        let _ = writeln!(
            out,
            "{},{:.6},{:.6},{:.6}",
            s.name,
            x,
            spec.site_m - y_south,
            footprint
        );
    }
    out
}

fn site_toml(spec: &RenderSpec) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# Rendered by `reefscout synth --site {} --seed {}`.",
        spec.kind.name(),
        spec.seed
    );
    let _ = writeln!(t, "name = \"{}\"\n", spec.kind.name());
    let _ = writeln!(t, "[grid]\norigin = [0.0, 0.0]");
    let _ = writeln!(t, "cell_size = {:?}", spec.site_m / spec.grid as f64);
    let _ = writeln!(t, "cols = {}\nrows = {}\n", spec.grid, spec.grid);
    let _ = writeln!(
        t,
        "[images]\ncameras = \"cameras.csv\"\ndir = \"images\"\nthumbnail = \"ortho_thumb.png\"\n"
    );
    let _ = writeln!(
        t,
        "[ground_truth]\nlabels = \"labels.png\"\n\n[ground_truth.species]"
    );
    for (name, v) in SPECIES.iter().zip(SPECIES_LABELS) {
        let _ = writeln!(t, "{name} = {v}");
    }
    let _ = writeln!(t, "\n[ground_truth.habitats]");
    for h in Habitat::ALL {
        let _ = writeln!(t, "{} = {}", h.name(), habitat_label(h));
    }
    let hard: Vec<String> = Habitat::ALL
        .iter()
        .filter(|h| h.is_hard())
        .map(|&h| habitat_label(h))
        .chain(SPECIES_LABELS)
        .map(|v| v.to_string())
        .collect();
    let _ = writeln!(
        t,
        "\n# Hard habitats, and the colonies, which cover hard bottom.\n[ground_truth.substrate]\nhard = [{}]",
        hard.join(", ")
    );
    t
}
