//! The f32 GEMM under the CPU engine: `c = a · bᵀ` with both operands row-major and
//! contiguous along k, as the store's patches and the exemplar sets are.
//!
//! The thin shapes scoring runs (a few hundred rows of one image against 25–225
//! exemplars) made a packing GEMM spend a quarter of its time copying `a` into panels,
//! once per call. The AVX2+FMA kernel here needs no packing: it keeps a 4×3 block of
//! 8-lane dot accumulators in registers, reads four rows of `a` and three of `b` straight
//! from memory along k, and sums the lanes once at the end. Other CPUs use
//! `matrixmultiply`. Any summation order stays inside the engines' f32 error band.

/// Which kernel [`gemm_nt_with`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GemmKernel {
    /// `matrixmultiply`'s packing sgemm: every CPU.
    Packing,
    /// The unpacked dot-form kernel: x86-64 with AVX2 and FMA.
    Avx2Fma,
}

impl GemmKernel {
    /// The fastest kernel this CPU runs (std caches the feature detection).
    pub fn best() -> Self {
        if Self::Avx2Fma.available() {
            Self::Avx2Fma
        } else {
            Self::Packing
        }
    }

    /// Whether this CPU can run the kernel.
    pub fn available(self) -> bool {
        match self {
            Self::Packing => true,
            #[cfg(target_arch = "x86_64")]
            Self::Avx2Fma => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            Self::Avx2Fma => false,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Packing => "matrixmultiply",
            Self::Avx2Fma => "avx2-fma",
        }
    }
}

/// `c[rows, n] = a[rows, k] · b[n, k]ᵀ`, row-major, single-threaded, on the best kernel.
pub fn gemm_nt(a: &[f32], b: &[f32], rows: usize, n: usize, k: usize, c: &mut [f32]) {
    gemm_nt_with(GemmKernel::best(), a, b, rows, n, k, c)
}

/// [`gemm_nt`] on a chosen kernel; one this CPU lacks falls back to [`GemmKernel::Packing`].
pub fn gemm_nt_with(
    kernel: GemmKernel,
    a: &[f32],
    b: &[f32],
    rows: usize,
    n: usize,
    k: usize,
    c: &mut [f32],
) {
    assert!(a.len() >= rows * k && b.len() >= n * k && c.len() >= rows * n);
    if rows == 0 || n == 0 {
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if kernel == GemmKernel::Avx2Fma && kernel.available() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above), and the assert bounds
        // every row the kernel reads or writes.
        unsafe { avx2::gemm_nt(a, b, rows, n, k, c) };
        return;
    }
    let _ = kernel;
    // SAFETY: the assert above bounds every access of the strided views.
    unsafe {
        matrixmultiply::sgemm(
            rows,
            k,
            n,
            1.0,
            a.as_ptr(),
            k as isize,
            1,
            b.as_ptr(),
            1,
            k as isize,
            0.0,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// Rows of `a` and of `b` per register block: 12 accumulators and 4 row vectors fill
    /// the 16 ymm registers.
    const MR: usize = 3;
    const NR: usize = 4;

    /// # Safety
    /// The CPU must have AVX2 and FMA; `a`, `b` and `c` must hold `rows·k`, `n·k` and
    /// `rows·n` values.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn gemm_nt(a: &[f32], b: &[f32], rows: usize, n: usize, k: usize, c: &mut [f32]) {
        // b in column groups of about 192 KiB, so that a group stays in L2 while every
        // row block of a passes over it.
        let group = (192 * 1024 / (4 * k.max(1))).clamp(NR, n.max(NR)) / NR * NR;
        let mut j0 = 0;
        while j0 < n {
            let j1 = (j0 + group).min(n);
            let mut i = 0;
            while i < rows {
                let mr = MR.min(rows - i);
                let mut j = j0;
                while j < j1 {
                    let nr = NR.min(j1 - j);
                    let at = Span { i, j, n, k };
                    // SAFETY: rows i..i+mr of a, rows j..j+nr of b and the block of c are
                    // in bounds by the caller's contract.
                    unsafe {
                        match (mr, nr) {
                            (3, 4) => block::<3, 4>(a, b, c, at),
                            (3, 3) => block::<3, 3>(a, b, c, at),
                            (3, 2) => block::<3, 2>(a, b, c, at),
                            (3, 1) => block::<3, 1>(a, b, c, at),
                            (2, 4) => block::<2, 4>(a, b, c, at),
                            (2, 3) => block::<2, 3>(a, b, c, at),
                            (2, 2) => block::<2, 2>(a, b, c, at),
                            (2, 1) => block::<2, 1>(a, b, c, at),
                            (1, 4) => block::<1, 4>(a, b, c, at),
                            (1, 3) => block::<1, 3>(a, b, c, at),
                            (1, 2) => block::<1, 2>(a, b, c, at),
                            _ => block::<1, 1>(a, b, c, at),
                        }
                    }
                    j += nr;
                }
                i += mr;
            }
            j0 = j1;
        }
    }

    /// Where a register block lies: rows `i..` of `a` and `c`, rows `j..` of `b`.
    #[derive(Clone, Copy)]
    struct Span {
        i: usize,
        j: usize,
        n: usize,
        k: usize,
    }

    /// `c[i+r][j+s] = a[i+r] · b[j+s]` for `r < R`, `s < S`.
    // Indexed loops on purpose: one `b` vector live at a time keeps the block in the 16
    // ymm registers (loading all of `b` first, as iterators would, spills and halves speed).
    #[allow(clippy::needless_range_loop)]
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn block<const R: usize, const S: usize>(a: &[f32], b: &[f32], c: &mut [f32], at: Span) {
        let Span { i, j, n, k } = at;
        let pa = a.as_ptr().add(i * k);
        let pb = b.as_ptr().add(j * k);
        let mut acc = [[_mm256_setzero_ps(); S]; R];
        let t8 = k - k % 8;
        let mut t = 0;
        while t < t8 {
            let mut av = [_mm256_setzero_ps(); R];
            for (r, v) in av.iter_mut().enumerate() {
                *v = _mm256_loadu_ps(pa.add(r * k + t));
            }
            for s in 0..S {
                let bv = _mm256_loadu_ps(pb.add(s * k + t));
                for r in 0..R {
                    acc[r][s] = _mm256_fmadd_ps(av[r], bv, acc[r][s]);
                }
            }
            t += 8;
        }
        for (r, row) in acc.iter().enumerate() {
            for (s, &cell) in row.iter().enumerate() {
                let mut dot = hsum(cell);
                for u in t8..k {
                    dot = (*pa.add(r * k + u)).mul_add(*pb.add(s * k + u), dot);
                }
                let out = c.get_unchecked_mut((i + r) * n + j + s);
                *out = dot;
            }
        }
    }

    /// The sum of a vector's 8 lanes, as a pairwise tree.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn hsum(v: __m256) -> f32 {
        let quad = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
        let pair = _mm_add_ps(quad, _mm_movehl_ps(quad, quad));
        let one = _mm_add_ss(pair, _mm_shuffle_ps(pair, pair, 1));
        _mm_cvtss_f32(one)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Every kernel against an f64 GEMM, over shapes that are not multiples of the block
    /// or of the vector width, within the f32 bound `γ_k·Σ|aᵢbᵢ|`.
    #[test]
    fn kernels_match_f64_within_the_f32_bound() {
        let mut rng = ChaCha8Rng::seed_from_u64(0x6e6d);
        for &(rows, n, k) in &[
            (1, 1, 1),
            (3, 2, 7),
            (5, 4, 8),
            (9, 7, 17),
            (37, 25, 384),
            (13, 11, 769),
            (4, 3, 48),
        ] {
            let a: Vec<f32> = (0..rows * k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let b: Vec<f32> = (0..n * k).map(|_| rng.random_range(-1.0..1.0)).collect();
            for kernel in [GemmKernel::Packing, GemmKernel::Avx2Fma] {
                if !kernel.available() {
                    eprintln!("{}: not on this CPU, skipped", kernel.as_str());
                    continue;
                }
                let mut c = vec![f32::NAN; rows * n];
                gemm_nt_with(kernel, &a, &b, rows, n, k, &mut c);
                let gamma = k as f64 * f32::EPSILON as f64 / 2.0 * 1.01;
                for r in 0..rows {
                    for s in 0..n {
                        let (x, y) = (&a[r * k..(r + 1) * k], &b[s * k..(s + 1) * k]);
                        let exact: f64 = x.iter().zip(y).map(|(&p, &q)| p as f64 * q as f64).sum();
                        let abs: f64 = x
                            .iter()
                            .zip(y)
                            .map(|(&p, &q)| (p as f64 * q as f64).abs())
                            .sum();
                        let got = c[r * n + s] as f64;
                        assert!(
                            (got - exact).abs() <= gamma * abs + 1e-30,
                            "{} {rows}×{n}×{k} at ({r},{s}): {got} against {exact}",
                            kernel.as_str()
                        );
                    }
                }
            }
        }
    }
}
