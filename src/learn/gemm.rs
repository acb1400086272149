//! Dense layers for the array kernel: the weights packed once, at load, into column panels for a
//! hand-written micro-kernel (chosen at run time: 12 rows × 16 columns on AVX-512F, 6 × 16 on
//! AVX2+FMA, the same sums in the same order) that adds the bias and applies ReLU in its
//! epilogue, or folds its tile into a running max pool; `matrixmultiply` on CPUs without
//! AVX2/FMA and on other targets.

/// Rows of one micro-kernel tile.
pub const MR: usize = 6;
/// Columns of one micro-kernel tile (two 8-float vectors).
const NR: usize = 16;
/// Floats of slack in the panel buffer, to start the panels on a 64-byte boundary.
const SLACK: usize = 16;

/// A dense layer `x W + b` over rows of `x`.
#[derive(Debug)]
pub struct Dense {
    /// Inputs per row.
    pub d_in: usize,
    /// Outputs per row.
    pub d_out: usize,
    /// `[d_in, d_out]`, row-major (the portable path).
    w: Vec<f32>,
    /// `⌈d_out / NR⌉` panels of `d_in × NR` (column block `j` of `W`, row by row), zero past
    /// `d_out`, after up to `SLACK` floats that align the first one to 64 bytes.
    panels: Vec<f32>,
    /// The bias `[d_out]`, zero-padded to whole panels.
    bias: Vec<f32>,
    /// Whether the micro-kernel runs (the CPU has AVX2 and FMA).
    simd: bool,
    /// Whether it runs on 512-bit vectors (the CPU has AVX-512F as well): the same products,
    /// summed in the same order, so the same bits.
    wide: bool,
}

/// A copy packs its panels anew: a copied buffer may start at another offset from a 64-byte
/// boundary than the slack it holds was chosen for.
impl Clone for Dense {
    fn clone(&self) -> Self {
        Dense {
            simd: self.simd,
            wide: self.wide,
            ..Dense::new(self.d_in, self.d_out, self.w.clone(), self.bias().to_vec())
        }
    }
}

impl Dense {
    /// From `w` (`[d_in, d_out]`, row-major) and `b` (`[d_out]`).
    pub fn new(d_in: usize, d_out: usize, w: Vec<f32>, b: Vec<f32>) -> Self {
        assert!(d_in > 0 && d_out > 0, "empty layer");
        assert_eq!(w.len(), d_in * d_out, "weights");
        assert_eq!(b.len(), d_out, "bias");
        let np = d_out.div_ceil(NR);
        let mut panels = vec![0.0f32; np * d_in * NR + SLACK];
        let off = panels.as_ptr().align_offset(64).min(SLACK);
        for j in 0..np {
            for k in 0..d_in {
                for c in 0..NR.min(d_out - j * NR) {
                    panels[off + (j * d_in + k) * NR + c] = w[k * d_out + j * NR + c];
                }
            }
        }
        let mut bias = b;
        bias.resize(np * NR, 0.0);
        Dense {
            d_in,
            d_out,
            w,
            panels,
            bias,
            simd: simd_available(),
            wide: simd_available() && wide_available(),
        }
    }

    /// The same layer on the portable path (`matrixmultiply`), for comparison.
    pub fn portable(&self) -> Self {
        Dense {
            simd: false,
            wide: false,
            ..self.clone()
        }
    }

    /// The same layer on 256-bit vectors only, for comparison.
    pub fn narrow(&self) -> Self {
        Dense {
            wide: false,
            ..self.clone()
        }
    }

    /// Whether this layer runs on 512-bit vectors.
    pub fn wide(&self) -> bool {
        self.wide
    }

    /// Whether this layer runs on the AVX2+FMA micro-kernel.
    pub fn simd(&self) -> bool {
        self.simd
    }

    /// The bias `[d_out]`.
    pub fn bias(&self) -> &[f32] {
        &self.bias[..self.d_out]
    }

    /// `out = x W + b`, then ReLU when `relu`, for `rows` rows of `x` (`[rows, d_in]`) into
    /// `out` (`[rows, d_out]`).
    pub fn affine(&self, x: &[f32], rows: usize, out: &mut [f32], relu: bool) {
        assert!(x.len() >= rows * self.d_in && out.len() >= rows * self.d_out);
        if rows == 0 {
            return;
        }
        if self.simd {
            self.run_simd(x, rows, out, Epilogue::Store { relu });
            return;
        }
        self.matmul(x, rows, out);
        for row in out[..rows * self.d_out].chunks_exact_mut(self.d_out) {
            for (v, b) in row.iter_mut().zip(&self.bias) {
                *v += b;
                if relu {
                    *v = v.max(0.0);
                }
            }
        }
    }

    /// `g[j] = max(g[j], max over rows of (x W)[r][j])` for `rows` rows of `x`, without the bias;
    /// `scratch` holds the rows' outputs on the portable path only.
    pub fn max_into(&self, x: &[f32], rows: usize, g: &mut [f32], scratch: &mut Vec<f32>) {
        assert!(x.len() >= rows * self.d_in && g.len() >= self.d_out);
        if rows == 0 {
            return;
        }
        if self.simd {
            self.run_simd(x, rows, g, Epilogue::Max);
            return;
        }
        scratch.resize(rows * self.d_out, 0.0);
        self.matmul(x, rows, scratch);
        for row in scratch.chunks_exact(self.d_out) {
            for (m, v) in g.iter_mut().zip(row) {
                *m = m.max(*v);
            }
        }
    }

    /// `g[j] = max(g[j], (x W)[r][j])` over the `rows` rows of `x` without the bias, and
    /// `arg[j]` = the first row `r` that raised it (left as it was where none did): the
    /// training pool's forward, which keeps only the winners.
    pub fn argmax_into(
        &self,
        x: &[f32],
        rows: usize,
        g: &mut [f32],
        arg: &mut [u32],
        scratch: &mut Vec<f32>,
    ) {
        assert!(x.len() >= rows * self.d_in && g.len() >= self.d_out && arg.len() >= self.d_out);
        assert!(u32::try_from(rows).is_ok(), "row index beyond u32");
        if rows == 0 {
            return;
        }
        if self.simd {
            let epi = Epilogue::ArgMax {
                arg: arg.as_mut_ptr(),
            };
            self.run_simd(x, rows, g, epi);
            return;
        }
        scratch.resize(rows * self.d_out, 0.0);
        self.matmul(x, rows, scratch);
        for (r, row) in scratch.chunks_exact(self.d_out).enumerate() {
            for ((m, a), v) in g.iter_mut().zip(arg.iter_mut()).zip(row) {
                if *v > *m {
                    *m = *v;
                    *a = r as u32;
                }
            }
        }
    }

    /// The micro-kernel path of [`Dense::affine`], [`Dense::max_into`] and
    /// [`Dense::argmax_into`] (bounds checked there).
    fn run_simd(&self, x: &[f32], rows: usize, out: &mut [f32], epi: Epilogue) {
        #[cfg(target_arch = "x86_64")]
        {
            let off = self.panels.as_ptr().align_offset(64);
            assert!(self.simd && rows > 0 && off <= SLACK);
            let panels = &self.panels[off..];
            // SAFETY: `simd` is set only when the CPU reports AVX2 and FMA; `x` holds
            // `rows × d_in` floats and `out` `rows × d_out` (Store) or `d_out` (Max, ArgMax, whose
            // `arg` holds `d_out` too), as the
            // callers assert; `panels` starts 64-byte aligned and holds `⌈d_out / NR⌉ × d_in × NR`
            // floats, `bias` `⌈d_out / NR⌉ × NR` (both built so in `new`).
            // With `wide`, the CPU reports AVX-512F too, and `panels` holds its rows of `NR`
            // floats 64-byte aligned (`NR` × 4 = 64).
            unsafe {
                if self.wide {
                    x86_wide::gemm(
                        x.as_ptr(),
                        rows,
                        self.d_in,
                        self.d_out,
                        panels.as_ptr(),
                        self.bias.as_ptr(),
                        out.as_mut_ptr(),
                        epi,
                    );
                    return;
                }
                x86::gemm(
                    x.as_ptr(),
                    rows,
                    self.d_in,
                    self.d_out,
                    panels.as_ptr(),
                    self.bias.as_ptr(),
                    out.as_mut_ptr(),
                    epi,
                );
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = (x, rows, out, epi);
            unreachable!("the micro-kernel is x86-64 only");
        }
    }

    /// `out = x W` on `matrixmultiply` (`x` `[rows, d_in]`, `out` `[rows, d_out]`).
    fn matmul(&self, x: &[f32], rows: usize, out: &mut [f32]) {
        assert!(x.len() >= rows * self.d_in && out.len() >= rows * self.d_out);
        let (k, n) = (self.d_in, self.d_out);
        // SAFETY: the bounds of all three row-major operands are checked above; `w` is k × n.
        unsafe {
            matrixmultiply::sgemm(
                rows,
                k,
                n,
                1.0,
                x.as_ptr(),
                k as isize,
                1,
                self.w.as_ptr(),
                n as isize,
                1,
                0.0,
                out.as_mut_ptr(),
                n as isize,
                1,
            );
        }
    }
}

/// Whether this CPU runs the micro-kernel (x86-64 with AVX2 and FMA).
pub fn simd_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether this CPU runs the micro-kernel on 512-bit vectors (AVX-512F besides AVX2 and FMA).
pub fn wide_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        simd_available() && is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// What the micro-kernel does with a finished tile.
#[derive(Clone, Copy, Debug)]
enum Epilogue {
    /// Add the bias (then ReLU when set) and store the rows.
    Store { relu: bool },
    /// Fold the rows into the running max of each column.
    Max,
    /// Fold the rows into the running max of each column and note the first row reaching it
    /// (`arg`, one per column).
    ArgMax { arg: *mut u32 },
}

impl Epilogue {
    /// Folds one panel's pooled maxima `m` (and, for `ArgMax`, the rows `at` they rose at, −1
    /// where none did) into columns `j·NR ..` (`cols` of them) of `out` (and `arg`); nothing
    /// for `Store`.
    ///
    /// # Safety
    /// `out` (and `arg`) hold at least `j·NR + cols` values.
    #[cfg(target_arch = "x86_64")]
    unsafe fn fold(self, m: &[f32; NR], at: &[i32; NR], out: *mut f32, j: usize, cols: usize) {
        for c in 0..cols {
            let o = out.add(j * NR + c);
            match self {
                Epilogue::ArgMax { arg } if at[c] >= 0 && m[c] > o.read() => {
                    *o = m[c];
                    *arg.add(j * NR + c) = at[c] as u32;
                }
                Epilogue::Max => *o = o.read().max(m[c]),
                _ => {}
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{Epilogue, MR, NR};

    /// `out = x W + bias` (ReLU) or `out[j] = max(out[j], rows of (x W)[·][j])` over packed
    /// panels: each panel of `W` (`k × NR`, in L1) against all the rows of `x`, `MR` at a time;
    /// a last block of fewer rows repeats its last row (harmless to a max, not stored).
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA; `rows ≥ 1`; `x` holds `rows × k` floats, `panels`
    /// (64-byte aligned) `⌈n / NR⌉ × k × NR`, `bias` `⌈n / NR⌉ × NR`, and `out` `rows × n`
    /// (`Store`) or `n` (`Max`; `ArgMax`, whose `arg` holds `n` too).
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn gemm(
        x: *const f32,
        rows: usize,
        k: usize,
        n: usize,
        panels: *const f32,
        bias: *const f32,
        out: *mut f32,
        epi: Epilogue,
    ) {
        let zero = _mm256_setzero_ps();
        let mut tmp = [0.0f32; NR];
        for j in 0..n.div_ceil(NR) {
            let p = panels.add(j * k * NR);
            let cols = (n - j * NR).min(NR);
            let b = [
                _mm256_loadu_ps(bias.add(j * NR)),
                _mm256_loadu_ps(bias.add(j * NR + 8)),
            ];
            let mut m = [_mm256_set1_ps(f32::NEG_INFINITY); 2];
            // The row each lane of `m` last rose at (as i32 bits; -1 = not yet).
            let mut at = [_mm256_castsi256_ps(_mm256_set1_epi32(-1)); 2];
            for i in (0..rows).step_by(MR) {
                let a: [*const f32; MR] = std::array::from_fn(|r| x.add((i + r).min(rows - 1) * k));
                let c = tile(a, p, k);
                match epi {
                    Epilogue::Max => {
                        for cr in &c {
                            m[0] = _mm256_max_ps(m[0], cr[0]);
                            m[1] = _mm256_max_ps(m[1], cr[1]);
                        }
                    }
                    Epilogue::ArgMax { .. } => {
                        // Strictly greater, rows in order: the first of equal values wins (the
                        // repeated last row of a short block never does).
                        for (r, cr) in c.iter().enumerate() {
                            let row = _mm256_castsi256_ps(_mm256_set1_epi32((i + r) as i32));
                            for h in 0..2 {
                                let up = _mm256_cmp_ps(cr[h], m[h], _CMP_GT_OQ);
                                m[h] = _mm256_blendv_ps(m[h], cr[h], up);
                                at[h] = _mm256_blendv_ps(at[h], row, up);
                            }
                        }
                    }
                    Epilogue::Store { relu } => {
                        for (r, cr) in c.iter().enumerate().take(rows - i) {
                            let mut v = [_mm256_add_ps(cr[0], b[0]), _mm256_add_ps(cr[1], b[1])];
                            if relu {
                                v = [_mm256_max_ps(v[0], zero), _mm256_max_ps(v[1], zero)];
                            }
                            let dst = out.add((i + r) * n + j * NR);
                            if cols == NR {
                                _mm256_storeu_ps(dst, v[0]);
                                _mm256_storeu_ps(dst.add(8), v[1]);
                            } else {
                                _mm256_storeu_ps(tmp.as_mut_ptr(), v[0]);
                                _mm256_storeu_ps(tmp.as_mut_ptr().add(8), v[1]);
                                std::ptr::copy_nonoverlapping(tmp.as_ptr(), dst, cols);
                            }
                        }
                    }
                }
            }
            if !matches!(epi, Epilogue::Store { .. }) {
                let mut rows_at = [0i32; NR];
                _mm256_storeu_ps(tmp.as_mut_ptr(), m[0]);
                _mm256_storeu_ps(tmp.as_mut_ptr().add(8), m[1]);
                _mm256_storeu_si256(rows_at.as_mut_ptr().cast(), _mm256_castps_si256(at[0]));
                _mm256_storeu_si256(
                    rows_at.as_mut_ptr().add(8).cast(),
                    _mm256_castps_si256(at[1]),
                );
                epi.fold(&tmp, &rows_at, out, j, cols);
            }
        }
    }

    /// The `MR × NR` tile `A P` of `MR` rows of `x` (`a`, `k` floats each) and one panel `p`
    /// (`k × NR`), in 12 vector accumulators.
    ///
    /// # Safety
    /// The CPU supports AVX2 and FMA; each `a[r]` points at `k` readable floats; `p` is
    /// 32-byte aligned and points at `k × NR` readable floats.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn tile(a: [*const f32; MR], p: *const f32, k: usize) -> [[__m256; 2]; MR] {
        let mut c = [[_mm256_setzero_ps(); 2]; MR];
        for kk in 0..k {
            let b0 = _mm256_load_ps(p.add(kk * NR));
            let b1 = _mm256_load_ps(p.add(kk * NR + 8));
            for (cr, ar) in c.iter_mut().zip(&a) {
                let av = _mm256_broadcast_ss(&*ar.add(kk));
                cr[0] = _mm256_fmadd_ps(av, b0, cr[0]);
                cr[1] = _mm256_fmadd_ps(av, b1, cr[1]);
            }
        }
        c
    }
}

#[cfg(target_arch = "x86_64")]
mod x86_wide;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn close(a: &[f32], b: &[f32], what: &str) {
        assert_eq!(a.len(), b.len(), "{what}");
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() <= 1e-5 * (1.0 + x.abs()),
                "{what} [{i}]: {x} vs {y}"
            );
        }
    }

    /// `len` values drawn uniformly from [-1, 1).
    fn uniform(rng: &mut Rng, len: usize) -> Vec<f32> {
        (0..len).map(|_| rng.range(-1.0, 1.0)).collect()
    }

    #[test]
    fn micro_kernel_matches_the_fallback_on_odd_sizes() {
        if !simd_available() {
            eprintln!("no AVX2/FMA: only the portable path runs here");
        }
        let mut rng = Rng::new(7);
        for (rows, k, n) in [
            (1, 1, 1),
            (5, 3, 7),
            (7, 3, 32),
            (13, 17, 33),
            (6, 64, 16),
            (131, 64, 70),
            (128, 32, 64),
            (20, 256, 2),
        ] {
            let w = uniform(&mut rng, k * n);
            let b = uniform(&mut rng, n);
            let x = uniform(&mut rng, rows * k);
            let fast = Dense::new(k, n, w.clone(), b.clone());
            let slow = fast.portable();
            assert_eq!(fast.simd(), simd_available());
            assert!(!slow.simd());
            // Straight from the definition too, so that both paths are held to it.
            let mut want = vec![0.0f32; rows * n];
            for r in 0..rows {
                for c in 0..n {
                    let dot: f32 = (0..k).map(|i| x[r * k + i] * w[i * n + c]).sum();
                    want[r * n + c] = dot + b[c];
                }
            }
            for relu in [false, true] {
                // One float past the rows: the kernel must not write it.
                let mut f = vec![9.0f32; rows * n + 1];
                let mut s = vec![9.0f32; rows * n + 1];
                fast.affine(&x, rows, &mut f, relu);
                slow.affine(&x, rows, &mut s, relu);
                let what = format!("affine {rows}x{k}x{n} relu {relu}");
                assert_eq!(f[rows * n], 9.0, "{what}: wrote past the rows");
                close(&f, &s, &what);
                let want: Vec<f32> = want
                    .iter()
                    .map(|v| if relu { v.max(0.0) } else { *v })
                    .collect();
                close(&s[..rows * n], &want, &what);
            }
            let start: Vec<f32> = (0..n + 1)
                .map(|c| if c % 3 == 0 { 0.5 } else { -9.0 })
                .collect();
            let (mut gf, mut gs) = (start.clone(), start.clone());
            fast.max_into(&x, rows, &mut gf, &mut Vec::new());
            slow.max_into(&x, rows, &mut gs, &mut Vec::new());
            let what = format!("max {rows}x{k}x{n}");
            assert_eq!(gf[n], start[n], "{what}: wrote past the columns");
            close(&gf, &gs, &what);
            for c in 0..n {
                let m = (0..rows)
                    .map(|r| want[r * n + c] - b[c])
                    .fold(start[c], f32::max);
                assert!((gs[c] - m).abs() <= 1e-5 * (1.0 + m.abs()), "{what} [{c}]");
            }
        }
    }
    /// The 512-bit kernel gives bitwise the 256-bit kernel's outputs: stores with and without
    /// ReLU, the max pool and the arg-max pool, on sizes that leave partial tiles both ways.
    #[test]
    fn wide_kernel_gives_the_narrow_kernels_bits() {
        if !wide_available() {
            eprintln!("no AVX-512F: the 256-bit kernel runs on both sides here");
        }
        let mut rng = Rng::new(13);
        for (rows, k, n) in [
            (1, 1, 1),
            (11, 3, 17),
            (12, 5, 16),
            (13, 17, 33),
            (131, 64, 70),
        ] {
            let w = uniform(&mut rng, k * n);
            let b = uniform(&mut rng, n);
            let x = uniform(&mut rng, rows * k);
            let wide = Dense::new(k, n, w, b);
            let narrow = wide.narrow();
            // A copy computes what the original does (its panels packed anew).
            let copy = wide.clone();
            assert_eq!(wide.wide(), wide_available());
            assert!(!narrow.wide());
            let what = format!("{rows}x{k}x{n}");
            for relu in [false, true] {
                let (mut f, mut s) = (vec![9.0f32; rows * n + 1], vec![9.0f32; rows * n + 1]);
                let mut c = f.clone();
                wide.affine(&x, rows, &mut f, relu);
                narrow.affine(&x, rows, &mut s, relu);
                copy.affine(&x, rows, &mut c, relu);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&f), bits(&s), "affine {what} relu {relu}");
                assert_eq!(bits(&f), bits(&c), "affine {what} relu {relu}, a copy");
            }
            let start: Vec<f32> = (0..n + 1)
                .map(|c| if c % 3 == 0 { 0.5 } else { -9.0 })
                .collect();
            let (mut gf, mut gs) = (start.clone(), start.clone());
            wide.max_into(&x, rows, &mut gf, &mut Vec::new());
            narrow.max_into(&x, rows, &mut gs, &mut Vec::new());
            assert_eq!(gf, gs, "max {what}");
            let (mut gf, mut af) = (start.clone(), vec![u32::MAX; n + 1]);
            let (mut gs, mut as_) = (start.clone(), vec![u32::MAX; n + 1]);
            wide.argmax_into(&x, rows, &mut gf, &mut af, &mut Vec::new());
            narrow.argmax_into(&x, rows, &mut gs, &mut as_, &mut Vec::new());
            assert_eq!((gf, af), (gs, as_), "argmax {what}");
        }
    }

    /// The arg-max pool gives each column's max over the rows and the first row reaching it
    /// (rows repeated so that ties occur), on both paths, and leaves columns no row beat as
    /// they were.
    #[test]
    fn argmax_finds_the_first_winning_row() {
        let mut rng = Rng::new(11);
        for (rows, k, n) in [(1, 2, 3), (7, 5, 17), (13, 17, 33), (64, 32, 40)] {
            let w: Vec<f32> = (0..k * n).map(|_| rng.range(-1.0, 1.0)).collect();
            let mut x: Vec<f32> = (0..rows * k).map(|_| rng.range(-1.0, 1.0)).collect();
            for r in (2..rows).step_by(3) {
                let from = r / 2;
                x.copy_within(from * k..(from + 1) * k, r * k);
            }
            let fast = Dense::new(k, n, w.clone(), vec![0.5; n]);
            let slow = fast.portable();
            // Column 0 starts above every row: nothing may move it.
            let mut start = vec![f32::NEG_INFINITY; n + 1];
            start[0] = 1e9;
            let mut want_g = start.clone();
            let mut want_a = vec![u32::MAX; n + 1];
            for r in 0..rows {
                for c in 0..n {
                    let dot: f32 = (0..k).map(|i| x[r * k + i] * w[i * n + c]).sum();
                    if dot > want_g[c] {
                        want_g[c] = dot;
                        want_a[c] = r as u32;
                    }
                }
            }
            for d in [&fast, &slow] {
                let (mut g, mut a) = (start.clone(), vec![u32::MAX; n + 1]);
                d.argmax_into(&x, rows, &mut g, &mut a, &mut Vec::new());
                let what = format!("argmax {rows}x{k}x{n} simd {}", d.simd());
                assert_eq!(
                    (g[n], a[n]),
                    (start[n], u32::MAX),
                    "{what}: past the columns"
                );
                close(&g[..n], &want_g[..n], &what);
                assert_eq!(a, want_a, "{what}");
            }
        }
    }
}
