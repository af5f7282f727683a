//! The camera model: one jittered camera per cell centre, its image cut from the
//! orthomosaic (or sampled from it on the square turned by the camera's heading) and
//! degraded like AUV imagery, and `cameras.csv`.

use super::noise::{scale, to_u8, Rgb};
use super::{Camera, Geometry, Headings, RenderSpec};
use crate::site::manifest::{CAMERAS_HEADER, CAMERAS_HEADER_HEADING};
use crate::util::atomic::write_atomic;
use crate::{Error, Result};
use image::codecs::jpeg::JpegEncoder;
use image::ExtendedColorType;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// The numbered stream of each camera's heading (one stream per camera, apart from the
/// jitter's and the images' streams).
const HEADING_STREAM: u64 = 0x4EAD_1265;

/// A camera: its image's top-left canvas pixel (of the north-up square around its centre),
/// its file name and its heading in degrees.
pub(super) struct Shot {
    x0: usize,
    y0: usize,
    name: String,
    heading_deg: f64,
}

impl Shot {
    /// The canvas position (pixel units, pixel `i` spanning [i, i + 1)) that the centre of
    /// image pixel (`u`, `v`) shows: the image's top edge points along the heading, so its
    /// +u axis is the bearing heading + 90° and its +v axis the bearing heading + 180°.
    pub(super) fn canvas_point(&self, image_px: usize, u: usize, v: usize) -> (f64, f64) {
        let half = image_px as f64 / 2.0;
        let (du, dv) = (u as f64 + 0.5 - half, v as f64 + 0.5 - half);
        let (s, c) = self.heading_deg.to_radians().sin_cos();
        // Canvas columns run east and rows south: bearing b is (sin b, −cos b).
        (
            self.x0 as f64 + half + du * c - dv * s,
            self.y0 as f64 + half + du * s + dv * c,
        )
    }

    /// The camera as row `index` of `cameras.csv` gives it.
    pub(super) fn camera(&self, spec: &RenderSpec, geo: &Geometry, index: usize) -> Camera {
        let half = spec.image_px as f64 / 2.0;
        let y_south = (self.y0 as f64 + half - geo.margin as f64) / geo.ppm;
        Camera {
            image: self.name.clone(),
            x: (self.x0 as f64 + half - geo.margin as f64) / geo.ppm,
            y: spec.site_m - y_south,
            footprint_m: spec.image_px as f64 / geo.ppm,
            heading_deg: self.heading_deg,
            line: index + 2,
        }
    }
}

/// Camera `index`'s heading: uniform in [0, 360) from its own stream, rounded to the
/// micro-degree that `cameras.csv` writes, so the image is turned by what the file says.
fn heading(seed: u64, index: usize) -> f64 {
    let mut rng = crate::util::seeds::stream(seed, HEADING_STREAM, index as u64);
    crate::site::heading::written_heading(rng.random_range(0.0..360.0f64))
}

/// One camera per cell centre, row-major, jittered by up to `jitter_m` and snapped to the
/// pixel grid so the image is an exact cut of the orthomosaic.
pub(super) fn place_cameras(spec: &RenderSpec, geo: &Geometry) -> Vec<Shot> {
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
            let heading_deg = match spec.headings {
                Headings::NorthUp => 0.0,
                Headings::Varied => heading(spec.seed, shots.len()),
            };
            shots.push(Shot {
                x0: (cx - half).round().clamp(0.0, max0) as usize,
                y0: (cy - half).round().clamp(0.0, max0) as usize,
                name: format!("img_{row:03}_{col:03}.jpg"),
                heading_deg,
            });
        }
    }
    shots
}

/// Cuts, degrades like AUV imagery, encodes and writes every camera's image.
pub(super) fn write_images(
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
        let mut source = vec![0f32; px * 3];
        for (v, line) in img.chunks_exact_mut(px * 3).enumerate() {
            match spec.headings {
                Headings::NorthUp => {
                    let src = ((shot.y0 + v) * geo.side + shot.x0) * 3;
                    for (s, &c) in source.iter_mut().zip(&rgb[src..src + px * 3]) {
                        *s = c as f32 / 255.0;
                    }
                }
                Headings::Varied => {
                    for (u, s) in source.chunks_exact_mut(3).enumerate() {
                        let (x, y) = shot.canvas_point(px, u, v);
                        bilinear(rgb, geo.side, x, y, s);
                    }
                }
            }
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
                    let c = source[3 * u + ch];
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

/// The canvas's colour at position (`x`, `y`) (pixel units), bilinear between the four
/// pixel centres around it, in [0, 1].
fn bilinear(rgb: &[u8], side: usize, x: f64, y: f64, out: &mut [f32]) {
    let corner = |p: f64| {
        let f = (p - 0.5).clamp(0.0, (side - 1) as f64);
        let i = (f.floor() as usize).min(side - 2);
        (i, (f - i as f64) as f32)
    };
    let ((i, tx), (j, ty)) = (corner(x), corner(y));
    let at = |i: usize, j: usize, ch: usize| rgb[(j * side + i) * 3 + ch] as f32;
    for (ch, o) in out.iter_mut().enumerate() {
        let top = at(i, j, ch) + (at(i + 1, j, ch) - at(i, j, ch)) * tx;
        let bottom = at(i, j + 1, ch) + (at(i + 1, j + 1, ch) - at(i, j + 1, ch)) * tx;
        *o = (top + (bottom - top) * ty) / 255.0;
    }
}

/// `cameras.csv` in the site frame (origin at the grid's south-west corner, y north), with
/// the `heading_deg` column where the images are turned.
pub(super) fn cameras_csv(spec: &RenderSpec, geo: &Geometry, shots: &[Shot]) -> String {
    let turned = spec.headings != Headings::NorthUp;
    let mut out = if turned {
        format!("{CAMERAS_HEADER_HEADING}\n")
    } else {
        format!("{CAMERAS_HEADER}\n")
    };
    for (i, s) in shots.iter().enumerate() {
        let c = s.camera(spec, geo, i);
        let _ = write!(
            out,
            "{},{:.6},{:.6},{:.6}",
            c.image, c.x, c.y, c.footprint_m
        );
        if turned {
            let _ = write!(out, ",{:.6}", c.heading_deg);
        }
        out.push('\n');
    }
    out
}
