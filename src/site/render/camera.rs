//! The camera model: one jittered camera per cell centre, its image cut from the
//! orthomosaic and degraded like AUV imagery, and `cameras.csv`.

use super::noise::{scale, to_u8, Rgb};
use super::{Geometry, RenderSpec};
use crate::site::manifest::CAMERAS_HEADER;
use crate::util::atomic::write_atomic;
use crate::{Error, Result};
use image::codecs::jpeg::JpegEncoder;
use image::ExtendedColorType;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// A camera: its image's top-left canvas pixel and its file name.
pub(super) struct Shot {
    x0: usize,
    y0: usize,
    name: String,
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
pub(super) fn cameras_csv(spec: &RenderSpec, geo: &Geometry, shots: &[Shot]) -> String {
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
