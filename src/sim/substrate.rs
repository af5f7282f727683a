//! The Segmentation baseline's substrate head: a linear classifier fitted per site on patch
//! embeddings and substrate labels (ridge regression on unit embeddings), whose hard-
//! substrate counts per sub-block stand in for a manual definition of context.

use crate::site::Site;
use crate::survey::blocks::{SubBlocks, NO_BLOCK};
use crate::{Error, Result};
use rand::Rng;
use rayon::prelude::*;

/// A linear head `hard ⇔ w·x̂ + b ≥ 0.5` on unit-normalised embeddings.
#[derive(Debug, Clone)]
pub struct SubstrateHead {
    pub weights: Vec<f32>,
    pub bias: f32,
}

/// Fitting settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadParams {
    /// Patches sampled for the fit (default 20 000).
    pub samples: usize,
    /// Ridge penalty (default 1.0).
    pub ridge: f64,
}

impl Default for HeadParams {
    fn default() -> Self {
        Self {
            samples: 20_000,
            ridge: 1.0,
        }
    }
}

impl SubstrateHead {
    /// Fits the head on a random sample of the site's labelled patches.
    pub fn fit<R: Rng>(site: &Site, params: &HeadParams, rng: &mut R) -> Result<Self> {
        let store = &site.store;
        let (d, total) = (store.dim(), store.images() * store.patches());
        let n = params.samples.min(total).max(1);
        let cols = d + 1;
        let mut x = vec![0.0f64; n * cols];
        let mut y = vec![0.0f64; n];
        for (row, label) in x.chunks_exact_mut(cols).zip(y.iter_mut()) {
            let flat = rng.random_range(0..total);
            let (img, p) = (flat / store.patches(), flat % store.patches());
            let inv = store.inv_norms(img)[p] as f64;
            for (o, &v) in row.iter_mut().zip(store.patch(img, p)) {
                *o = v as f64 * inv;
            }
            row[d] = 1.0;
            *label = if site.hard_substrate[flat] { 1.0 } else { 0.0 };
        }
        // Normal equations (XᵀX + λI) w = Xᵀy, solved by Cholesky.
        let mut a = vec![0.0f64; cols * cols];
        // SAFETY: x is n×cols row-major and a is cols×cols; strides describe exactly those.
        unsafe {
            matrixmultiply::dgemm(
                cols,
                n,
                cols,
                1.0,
                x.as_ptr(),
                1,
                cols as isize,
                x.as_ptr(),
                cols as isize,
                1,
                0.0,
                a.as_mut_ptr(),
                cols as isize,
                1,
            );
        }
        for i in 0..d {
            a[i * cols + i] += params.ridge;
        }
        let mut rhs = vec![0.0f64; cols];
        for (row, &label) in x.chunks_exact(cols).zip(&y) {
            for (r, &v) in rhs.iter_mut().zip(row) {
                *r += v * label;
            }
        }
        let w = cholesky_solve(&mut a, &mut rhs, cols).ok_or_else(|| {
            Error::input(
                format!("site {} substrate labels", site.name),
                "the substrate head's normal equations are singular",
            )
        })?;
        Ok(Self {
            weights: w[..d].iter().map(|&v| v as f32).collect(),
            bias: w[d] as f32,
        })
    }

    /// Whether each patch of an image is hard substrate.
    pub fn classify(&self, site: &Site, image: usize) -> Vec<bool> {
        let store = &site.store;
        let inv = store.inv_norms(image);
        (0..store.patches())
            .map(|p| {
                let dot: f32 = store
                    .patch(image, p)
                    .iter()
                    .zip(&self.weights)
                    .map(|(a, b)| a * b)
                    .sum();
                dot * inv[p] + self.bias >= 0.5
            })
            .collect()
    }

    /// Hard-substrate patches per sub-block of every image, `[images, split·split]`.
    pub fn block_counts(&self, site: &Site, split: usize) -> Result<Vec<u32>> {
        let blocks = SubBlocks::for_images(site.store.patches(), split, &site.images)?;
        let per_image: Vec<Vec<u32>> = (0..site.store.images())
            .into_par_iter()
            .map(|img| {
                let mut counts = vec![0u32; split * split];
                for (hard, &b) in self.classify(site, img).into_iter().zip(blocks.of(img)) {
                    if b != NO_BLOCK {
                        counts[b as usize] += hard as u32;
                    }
                }
                counts
            })
            .collect();
        Ok(per_image.concat())
    }
}

/// Solves `a·x = b` for symmetric positive definite `a` (`n×n`, overwritten).
fn cholesky_solve(a: &mut [f64], b: &mut [f64], n: usize) -> Option<Vec<f64>> {
    for j in 0..n {
        let mut diag = a[j * n + j];
        for k in 0..j {
            diag -= a[j * n + k] * a[j * n + k];
        }
        if diag <= 0.0 || !diag.is_finite() {
            return None;
        }
        let l = diag.sqrt();
        a[j * n + j] = l;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / l;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    Some(b.to_vec())
}
