//! bf16 rows and the proven bound on a bf16 cosine's error, which sets the band inside
//! which the AMX engine re-checks a decision in f32 and f64.
//!
//! # The bound
//!
//! Let `x`, `q` be the f32 unit rows (normalised in f64, rounded to f32) and `x̂`, `q̂`
//! their bf16 roundings (round to nearest even, 8 significant bits, subnormals flushed to
//! 0 here so that the residual is exact), with residuals `r_x = x − x̂`, `r_q = q − q̂`
//! (exact in f32: they are the low 16 bits of the significand). Then
//!
//! ```text
//! x·q = x̂·q̂ + r_x·q̂ + x̂·r_q + r_x·r_q
//! ```
//!
//! and, by Cauchy–Schwarz, `|x·q − x̂·q̂| ≤ ‖r_x‖‖q̂‖ + ‖x̂‖‖r_q‖ + ‖r_x‖‖r_q‖`. The
//! products `x̂_i q̂_i` of two 8-bit significands are exact in f32 (16 bits), so the GEMM's
//! only other error is its f32 accumulation, which in any summation order of at most
//! `d + 1` terms (the `d` products and a zero C) is at most `γ_{d+1} Σ|x̂_i q̂_i| ≤
//! γ_{d+1}‖x̂‖‖q̂‖` with `γ_n = n·u/(1 − n·u)`, `u = 2⁻²⁴`. AMX and AVX-512 bf16 flush
//! subnormal products and sums: that adds at most `2d·2⁻¹²⁶`. Finally the f32 unit rows
//! differ from the exact unit vectors by a few f32 roundings, less than `10⁻⁶` on the
//! cosine (the term the f32 engine's epsilon carries too). So, per patch row and class
//! (with `R_c = max ‖r_q‖`, `Q_c = max ‖q̂‖` over the class's exemplars, which also bounds
//! the error of the class's max):
//!
//! ```text
//! E(x, c) = ‖r_x‖·Q_c + ‖x̂‖·R_c + ‖r_x‖·R_c + γ_{d+1}·‖x̂‖·Q_c + 2d·2⁻¹²⁶ + 10⁻⁶
//! ```
//!
//! evaluated in f64 and rounded up. With `|r_i| ≤ 2⁻⁸|x_i|` the worst case over all rows
//! is about `2·2⁻⁸ ≈ 0.0078` ([`worst_case_bound`]); the per-row residual norms are
//! typically about 2⁻⁹·√(2/3)·‖x‖ each, so the per-row bound is about half that.

/// Unit roundoff of bf16 (8 significant bits, round to nearest).
pub const BF16_UNIT_ROUNDOFF: f64 = 1.0 / 256.0;

/// f32 → bf16 bits, round to nearest even; subnormals (and zero) become signed zero.
pub fn to_bf16(v: f32) -> u16 {
    let bits = v.to_bits();
    if bits & 0x7f80_0000 == 0 {
        return ((bits >> 16) & 0x8000) as u16;
    }
    let round = 0x7fff + ((bits >> 16) & 1);
    (bits.wrapping_add(round) >> 16) as u16
}

/// bf16 bits → f32 (exact).
pub fn from_bf16(b: u16) -> f32 {
    f32::from_bits((b as u32) << 16)
}

/// Rows rounded to bf16, with each row's residual norm `‖x − x̂‖` and norm `‖x̂‖`.
#[derive(Debug, Clone, Default)]
pub struct Bf16Rows {
    pub dim: usize,
    pub bits: Vec<u16>,
    pub resid: Vec<f64>,
    pub norm: Vec<f64>,
}

impl Bf16Rows {
    /// Rounds f32 unit rows `[n, dim]`.
    pub fn from_unit(unit: &[f32], dim: usize) -> Self {
        let rows = unit.len() / dim.max(1);
        let mut out = Self {
            dim,
            bits: Vec::with_capacity(unit.len()),
            resid: Vec::with_capacity(rows),
            norm: Vec::with_capacity(rows),
        };
        for row in unit.chunks_exact(dim) {
            out.push_row(row);
        }
        out
    }

    /// Appends one f32 unit row.
    pub fn push_row(&mut self, row: &[f32]) {
        let (mut rr, mut nn) = (0.0f64, 0.0f64);
        for &v in row {
            let b = to_bf16(v);
            let h = from_bf16(b);
            let r = (v - h) as f64; // exact: the low bits of v
            rr += r * r;
            nn += (h as f64) * (h as f64);
            self.bits.push(b);
        }
        self.resid.push(rr.sqrt());
        self.norm.push(nn.sqrt());
    }

    pub fn rows(&self) -> usize {
        self.resid.len()
    }

    pub fn row(&self, i: usize) -> &[u16] {
        &self.bits[i * self.dim..(i + 1) * self.dim]
    }

    /// `(max ‖r‖, max ‖x̂‖)` over rows `lo..hi` (0 for none).
    pub fn class_norms(&self, lo: usize, hi: usize) -> (f64, f64) {
        (lo..hi).fold((0.0, 0.0), |(r, q), j| {
            (r.max(self.resid[j]), q.max(self.norm[j]))
        })
    }
}

/// `γ_n = n·u/(1 − n·u)` with `u = 2⁻²⁴`.
pub fn gamma(n: usize) -> f64 {
    let nu = n as f64 * (f32::EPSILON as f64 / 2.0);
    nu / (1.0 - nu)
}

/// The bound `E(x, c)` of the module docs for a row with residual norm `rx` and norm `nx`
/// against a class with `(R_c, Q_c) = (rq, nq)`, in dimension `dim`, rounded up to f32.
pub fn pair_bound(rx: f64, nx: f64, rq: f64, nq: f64, dim: usize) -> f32 {
    let e = rx * nq + nx * rq + rx * rq + gamma(dim + 1) * nx * nq;
    let e = e * (1.0 + 1e-12) + 2.0 * dim as f64 * 2f64.powi(-126) + 1e-6;
    round_up(e)
}

/// The bound for any rows at all in dimension `dim` (`‖r‖ ≤ 2⁻⁸‖x‖`, `‖x‖ ≤ 1 + 10⁻⁶`):
/// the half-width a caller of `class_maxima` must use around thresholds and ties.
pub fn worst_case_bound(dim: usize) -> f32 {
    let n = 1.0 + 1e-6;
    let r = BF16_UNIT_ROUNDOFF * n;
    pair_bound(
        r,
        n * (1.0 + BF16_UNIT_ROUNDOFF),
        r,
        n * (1.0 + BF16_UNIT_ROUNDOFF),
        dim,
    )
}

/// The smallest f32 ≥ `e`.
fn round_up(e: f64) -> f32 {
    let f = e as f32;
    if (f as f64) < e {
        f32::from_bits(f.to_bits() + 1)
    } else {
        f
    }
}

/// Thresholds and takes the argmax of per-class bf16 scores `s` with per-class error
/// bounds `e`, as [`super::super::decide`](mod@super::super::decide) does, and says whether the outcome could differ
/// for the exact scores: some score within its bound of its threshold, or two thresholded
/// scores within the sum of their bounds (an exact tie goes to the lower class).
pub fn decide_banded(s: &[f32], sigma: &[f32], e: &[f32]) -> super::super::Decision {
    let mut best = 0.0f32;
    let mut class = 0u8;
    let mut near = false;
    for (c, ((&v, &sig), &ec)) in s.iter().zip(sigma).zip(e).enumerate() {
        near |= (v - sig).abs() <= ec;
        let t = if v >= sig { v } else { 0.0 };
        if t > best {
            best = t;
            class = c as u8 + 1;
        }
    }
    if !near && class > 0 {
        let b = class as usize - 1;
        near = s
            .iter()
            .zip(sigma)
            .zip(e)
            .enumerate()
            .any(|(c, ((&v, &sig), &ec))| c != b && v >= sig && best - v <= e[b] + ec);
    }
    super::super::Decision {
        class,
        score: best,
        near,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_is_nearest_even() {
        assert_eq!(from_bf16(to_bf16(1.0)), 1.0);
        // 1 + 2^-8 is halfway between 1 and 1 + 2^-7: ties to even (1.0).
        assert_eq!(from_bf16(to_bf16(1.0 + 1.0 / 256.0)), 1.0);
        assert_eq!(from_bf16(to_bf16(1.0 + 3.0 / 256.0)), 1.0 + 4.0 / 256.0);
        assert_eq!(from_bf16(to_bf16(-0.3)), -0.30078125);
        assert_eq!(to_bf16(1e-40), 0);
        for i in 0..10_000 {
            let v = (i as f32 * 0.37).sin();
            let h = from_bf16(to_bf16(v));
            assert!((v - h).abs() <= v.abs() / 256.0, "{v} {h}");
        }
    }

    #[test]
    fn worst_case_is_about_two_units() {
        let e = worst_case_bound(768) as f64;
        assert!(e > 2.0 / 256.0 && e < 2.1 / 256.0, "{e}");
    }
}
