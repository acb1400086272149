//! The micro-kernel on 512-bit vectors: one vector per row of an `NR`-column tile, `WR` rows.

use std::arch::x86_64::*;

use super::{Epilogue, NR};

/// Rows of one tile (12 accumulators, one per row).
const WR: usize = 12;

/// As `x86::gemm`, on 512-bit vectors: each output is the same chain of FMAs over `k` in
/// order, so the results are bitwise those of the 256-bit kernel.
///
/// # Safety
/// As `x86::gemm`, and the CPU supports AVX-512F.
#[target_feature(enable = "avx512f,avx2,fma")]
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
    let zero = _mm512_setzero_ps();
    let mut tmp = [0.0f32; NR];
    let mut rows_at = [0i32; NR];
    for j in 0..n.div_ceil(NR) {
        let p = panels.add(j * k * NR);
        let cols = (n - j * NR).min(NR);
        let keep: __mmask16 = if cols == NR {
            0xffff
        } else {
            (1u16 << cols) - 1
        };
        let b = _mm512_loadu_ps(bias.add(j * NR));
        let mut m = _mm512_set1_ps(f32::NEG_INFINITY);
        // The row each lane of `m` last rose at (-1 = not yet).
        let mut at = _mm512_set1_epi32(-1);
        for i in (0..rows).step_by(WR) {
            let a: [*const f32; WR] = std::array::from_fn(|r| x.add((i + r).min(rows - 1) * k));
            let c = tile(a, p, k);
            match epi {
                Epilogue::Max => {
                    for cr in &c {
                        m = _mm512_max_ps(m, *cr);
                    }
                }
                Epilogue::ArgMax { .. } => {
                    // Strictly greater, rows in order: the first of equal values wins.
                    for (r, cr) in c.iter().enumerate() {
                        let up = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(*cr, m);
                        m = _mm512_mask_mov_ps(m, up, *cr);
                        at = _mm512_mask_mov_epi32(at, up, _mm512_set1_epi32((i + r) as i32));
                    }
                }
                Epilogue::Store { relu } => {
                    for (r, cr) in c.iter().enumerate().take(rows - i) {
                        let mut v = _mm512_add_ps(*cr, b);
                        if relu {
                            v = _mm512_max_ps(v, zero);
                        }
                        _mm512_mask_storeu_ps(out.add((i + r) * n + j * NR), keep, v);
                    }
                }
            }
        }
        if !matches!(epi, Epilogue::Store { .. }) {
            _mm512_storeu_ps(tmp.as_mut_ptr(), m);
            _mm512_storeu_epi32(rows_at.as_mut_ptr(), at);
            epi.fold(&tmp, &rows_at, out, j, cols);
        }
    }
}

/// The `WR × NR` tile `A P` of `WR` rows of `x` (`a`, `k` floats each) and one panel `p`
/// (`k × NR`), in 12 vector accumulators.
///
/// # Safety
/// The CPU supports AVX-512F; each `a[r]` points at `k` readable floats; `p` is 64-byte
/// aligned and points at `k × NR` readable floats.
#[inline]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn tile(a: [*const f32; WR], p: *const f32, k: usize) -> [__m512; WR] {
    let mut c = [_mm512_setzero_ps(); WR];
    for kk in 0..k {
        let bv = _mm512_load_ps(p.add(kk * NR));
        for (cr, ar) in c.iter_mut().zip(&a) {
            *cr = _mm512_fmadd_ps(_mm512_set1_ps(*ar.add(kk)), bv, *cr);
        }
    }
    c
}
