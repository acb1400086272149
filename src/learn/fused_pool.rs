//! The last shared layer in training as one autodiff op on burn's flex backend: Linear (no
//! bias) → batch norm with batch statistics → max pool over each crop's points.
//!
//! This layer is most of a training step's arithmetic (94 % of the per-point multiply-adds at
//! the paper's width), and written as burn ops its `[B·N, C]` output (134 MB at C = 1024) is
//! stored, normalised, pooled and differentiated through, only for the pool to keep one row
//! per crop and channel. Here nothing of that size exists:
//! - the batch statistics come from the inputs' (mean(z) = Wᵀ μₓ, var(z_j) = w_jᵀ Σₓ w_j, Σₓ the
//!   `[K, K]` covariance of the rows);
//! - the forward GEMM keeps only each column's max and its row, in registers
//!   ([`Dense::argmax_into`]); a column whose batch-norm scale is negative is negated first,
//!   so that its min is found, which is where its normalised max lies;
//! - the output gradient is non-zero only at those rows (G, sparse), so the backward is written
//!   in terms of X: dX = G Wᵀ − 1 (W a)ᵀ − (X − 1 μₓᵀ) Q with Q = W diag(c) Wᵀ `[K, K]`, and
//!   dW = Xᵀ G − M μₓ aᵀ − M Σₓ W diag(c), where a and c are batch norm's per-channel
//!   gradient terms (the same algebra as `fused.rs`'s batch norm backward).
//!
//! So a step costs 2·M·K·C + 2·2·M·K² FLOPs here instead of 3·2·M·K·C (K = 128, C = 1024:
//! 11 against 26 GFLOP per batch of 32 × 1024 points).

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::flex::FlexTensor;
use burn::backend::Flex;
use burn::prelude::*;
use rayon::prelude::*;

use super::fused::{column_means, flex, output_grad, record, scale_shift_grads, values, Ad};
use super::gemm::Dense;

/// Rows per block of the covariance: one f32 partial each, the partials summed in f64 in
/// order (the same result on any thread count).
const COV_ROWS: usize = 1024;

/// A row-major operand of [`sgemm`]: values, row stride, column stride.
type Operand<'a> = (&'a [f32], usize, usize);

/// `A B` (`[m, k]` × `[k, n]`, any strides) into a new row-major `[m, n]`, on matrixmultiply
/// (the small `[K, ·]` products; the big ones run on [`Dense`]).
fn sgemm(m: usize, k: usize, n: usize, a: Operand, b: Operand) -> Vec<f32> {
    let mut out = vec![0.0f32; m * n];
    if m == 0 || k == 0 || n == 0 {
        return out;
    }
    let last = |(v, rs, cs): Operand, rows: usize, cols: usize| {
        assert!(
            (rows - 1) * rs + (cols - 1) * cs < v.len(),
            "operand bounds"
        );
    };
    last(a, m, k);
    last(b, k, n);
    // SAFETY: every element either operand's strides reach lies inside it (checked above), and
    // `out` holds `m × n` floats, row-major.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.0.as_ptr(),
            a.1 as isize,
            a.2 as isize,
            b.0.as_ptr(),
            b.1 as isize,
            b.2 as isize,
            0.0,
            out.as_mut_ptr(),
            n as isize,
            1,
        );
    }
    out
}

/// Column means `[K]` and the covariance `(x − μ)ᵀ (x − μ) / M` `[K, K]` of rows `x` `[M, K]`.
fn covariance(x: &[f32], m: usize, k: usize) -> (Vec<f32>, Vec<f32>) {
    let mu = column_means(x, m, k);
    let parts: Vec<Vec<f32>> = (0..m.div_ceil(COV_ROWS))
        .into_par_iter()
        .map(|i| {
            let rows = i * COV_ROWS..((i + 1) * COV_ROWS).min(m);
            let mut xc = x[rows.start * k..rows.end * k].to_vec();
            for row in xc.chunks_exact_mut(k) {
                for (v, u) in row.iter_mut().zip(&mu) {
                    *v -= u;
                }
            }
            sgemm(k, rows.len(), k, (&xc, 1, k), (&xc, k, 1))
        })
        .collect();
    let mut cov = vec![0.0f64; k * k];
    for p in &parts {
        for (s, v) in cov.iter_mut().zip(p) {
            *s += *v as f64;
        }
    }
    (mu, cov.iter().map(|s| (s / m as f64) as f32).collect())
}

/// `[r, c]` row-major → `[c, r]`.
fn transpose(v: &[f32], r: usize, c: usize) -> Vec<f32> {
    let mut t = vec![0.0f32; v.len()];
    for i in 0..r {
        for j in 0..c {
            t[j * r + i] = v[i * c + j];
        }
    }
    t
}

/// The op's backward (its forward is [`dense_bn_max`]).
#[derive(Debug)]
struct PoolLayerOp;

/// What the backward keeps: the inputs, the statistics and the winners.
#[derive(Clone, Debug)]
struct PoolLayerState {
    /// The rows `[M, K]`.
    x: FlexTensor,
    /// `[K, C]`.
    w: Vec<f32>,
    /// Column means of `x` `[K]`.
    mu_x: Vec<f32>,
    /// Σₓ W `[K, C]`.
    sw: Vec<f32>,
    /// Batch mean of z = x W `[C]`.
    mu: Vec<f32>,
    /// 1 / √(var + eps) `[C]`.
    rstd: Vec<f32>,
    /// Batch norm's scale `[C]`.
    gamma: Vec<f32>,
    /// The winning row of each crop and channel `[B, C]` (a row of `x`).
    arg: Vec<u32>,
    /// z at that row `[B, C]`.
    z: Vec<f32>,
    /// Points per crop.
    n: usize,
}

impl Backward<Flex, 4> for PoolLayerOp {
    type State = PoolLayerState;

    fn backward(self, ops: Ops<PoolLayerState, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = output_grad(&ops, grads);
        let s = ops.state;
        let (dy, x) = (grad.storage::<f32>(), s.x.storage::<f32>());
        let (k, c, n) = (s.mu_x.len(), s.mu.len(), s.n);
        let (m, b) = (x.len() / k, dy.len() / c);
        // Σ g and Σ g·(z − mean) per channel: g is dy at the winning rows, zero elsewhere.
        let (mut sg, mut sgx) = (vec![0.0f64; c], vec![0.0f64; c]);
        for (dr, zr) in dy.chunks_exact(c).zip(s.z.chunks_exact(c)) {
            for j in 0..c {
                sg[j] += dr[j] as f64;
                sgx[j] += dr[j] as f64 * (zr[j] - s.mu[j]) as f64;
            }
        }
        let (dgamma, dbeta) = scale_shift_grads(&sg, &sgx, &s.rstd);
        // dz = kk·g − a − (z − mean)·c per channel, kk = γ·rstd.
        let inv_m = 1.0 / m as f32;
        let kk: Vec<f32> = s.gamma.iter().zip(&s.rstd).map(|(g, r)| g * r).collect();
        let a: Vec<f32> = (0..c).map(|j| kk[j] * dbeta[j] * inv_m).collect();
        let cc: Vec<f32> = (0..c)
            .map(|j| kk[j] * dgamma[j] * s.rstd[j] * inv_m)
            .collect();
        // The winners' kk·g `[B, C]`.
        let gk: Vec<f32> = dy
            .chunks_exact(c)
            .flat_map(|dr| dr.iter().zip(&kk).map(|(d, k)| d * k))
            .collect();
        let [px, pw, pg, pb] = ops.parents;
        if let Some(node) = px {
            // dX = −X Q + 1 (Q μₓ − W a)ᵀ, then G Wᵀ added at the winning rows.
            let wc: Vec<f32> =
                s.w.chunks_exact(c)
                    .flat_map(|row| row.iter().zip(&cc).map(|(w, c)| w * c))
                    .collect();
            let q = sgemm(k, c, k, (&wc, c, 1), (&s.w, 1, c));
            let bias: Vec<f32> = (0..k)
                .map(|i| {
                    let qm: f32 = q[i * k..(i + 1) * k]
                        .iter()
                        .zip(&s.mu_x)
                        .map(|(q, u)| q * u)
                        .sum();
                    let wa: f32 = s.w[i * c..(i + 1) * c]
                        .iter()
                        .zip(&a)
                        .map(|(w, a)| w * a)
                        .sum();
                    qm - wa
                })
                .collect();
            let dense = Dense::new(k, k, q.iter().map(|v| -v).collect(), bias);
            let wt = transpose(&s.w, k, c);
            let mut dx = vec![0.0f32; m * k];
            dx.par_chunks_mut(n * k).enumerate().for_each(|(bi, out)| {
                dense.affine(&x[bi * n * k..(bi + 1) * n * k], n, out, false);
                for j in 0..c {
                    let g = gk[bi * c + j];
                    let row = s.arg[bi * c + j] as usize - bi * n;
                    for (o, w) in out[row * k..(row + 1) * k]
                        .iter_mut()
                        .zip(&wt[j * k..(j + 1) * k])
                    {
                        *o += g * w;
                    }
                }
            });
            grads.register::<Flex>(node.id, flex(dx, &[m, k]));
        }
        if let Some(node) = pw {
            // dW = Xᵀ G − M μₓ aᵀ − M Σₓ W diag(c), a column (a row of dWᵀ) at a time.
            let mf = m as f32;
            let mut dwt = vec![0.0f32; c * k];
            dwt.par_chunks_mut(k).enumerate().for_each(|(j, out)| {
                for bi in 0..b {
                    let g = gk[bi * c + j];
                    let r = s.arg[bi * c + j] as usize;
                    for (o, v) in out.iter_mut().zip(&x[r * k..(r + 1) * k]) {
                        *o += g * v;
                    }
                }
                for (i, o) in out.iter_mut().enumerate() {
                    *o -= mf * (s.mu_x[i] * a[j] + s.sw[i * c + j] * cc[j]);
                }
            });
            grads.register::<Flex>(node.id, flex(transpose(&dwt, c, k), &[k, c]));
        }
        if let Some(node) = pg {
            grads.register::<Flex>(node.id, flex(dgamma, &[c]));
        }
        if let Some(node) = pb {
            grads.register::<Flex>(node.id, flex(dbeta, &[c]));
        }
    }
}

/// `bn(x W)` with the batch statistics (biased variance), max-pooled over each crop's `n`
/// consecutive rows: rows `[B·N, K]` → `[B, C]` (no ReLU), on autodiff flex tensors; also the
/// batch mean and biased variance of `x W` per channel. `None` off that backend.
pub fn dense_bn_max(
    x: &Tensor<2>,
    w: Tensor<2>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    eps: f64,
    n: usize,
) -> Option<(Tensor<2>, Vec<f32>, Vec<f32>)> {
    let [m, k] = x.dims();
    assert!(n > 0 && m % n == 0, "{m} rows are not crops of {n} points");
    assert!(u32::try_from(m).is_ok(), "row index beyond u32");
    let xa = x.clone().try_into_primitive::<Ad>().ok()?;
    let wa = w.try_into_primitive::<Ad>().ok()?;
    let ga = gamma.try_into_primitive::<Ad>().ok()?;
    let ba = beta.try_into_primitive::<Ad>().ok()?;
    let b = m / n;
    let xv = values(xa.primitive());
    let xs = xv.storage::<f32>();
    let wv = values(wa.primitive()).storage::<f32>().to_vec();
    let c = wv.len() / k;
    let (mu_x, cov) = covariance(xs, m, k);
    let sw = sgemm(k, k, c, (&cov, k, 1), (&wv, c, 1));
    let col = |v: &[f32], u: &[f32], j: usize| -> f64 {
        (0..k).map(|i| v[i * c + j] as f64 * u[i] as f64).sum()
    };
    let mu: Vec<f32> = (0..c).map(|j| col(&wv, &mu_x, j) as f32).collect();
    let var: Vec<f32> = (0..c)
        .map(|j| {
            let v: f64 = (0..k)
                .map(|i| wv[i * c + j] as f64 * sw[i * c + j] as f64)
                .sum();
            v.max(0.0) as f32
        })
        .collect();
    let rstd: Vec<f32> = var.iter().map(|v| 1.0 / (v + eps as f32).sqrt()).collect();
    let gv = values(ga.primitive()).storage::<f32>().to_vec();
    let bv = values(ba.primitive()).storage::<f32>().to_vec();
    let scale: Vec<f32> = gv.iter().zip(&rstd).map(|(g, r)| g * r).collect();
    // −1 where the scale is negative: the normalised max is at z's min there.
    let sign: Vec<f32> = scale
        .iter()
        .map(|&a| if a < 0.0 { -1.0 } else { 1.0 })
        .collect();
    let signed: Vec<f32> = wv
        .chunks_exact(c)
        .flat_map(|row| row.iter().zip(&sign).map(|(w, s)| w * s))
        .collect();
    let dense = Dense::new(k, c, signed, vec![0.0; c]);
    let mut z = vec![f32::NEG_INFINITY; b * c];
    let mut arg = vec![0u32; b * c];
    z.par_chunks_mut(c)
        .zip(arg.par_chunks_mut(c))
        .enumerate()
        .for_each_init(Vec::new, |scratch, (bi, (zb, ab))| {
            dense.argmax_into(&xs[bi * n * k..(bi + 1) * n * k], n, zb, ab, scratch);
            for ((zv, a), s) in zb.iter_mut().zip(ab.iter_mut()).zip(&sign) {
                *zv *= s;
                *a += (bi * n) as u32;
            }
        });
    let y: Vec<f32> = z
        .chunks_exact(c)
        .flat_map(|zr| (0..c).map(|j| (zr[j] - mu[j]) * scale[j] + bv[j]))
        .collect();
    let state = || PoolLayerState {
        x: xv.clone(),
        w: wv,
        mu_x,
        sw,
        mu: mu.clone(),
        rstd,
        gamma: gv,
        arg,
        z,
        n,
    };
    let parents = [xa.node(), wa.node(), ga.node(), ba.node()];
    let out = record(PoolLayerOp, parents, state, flex(y, &[b, c]));
    Some((out, mu, var))
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Gradients as Grads, Tensor};

    use super::super::fused::tests::random;
    use super::*;
    use crate::rng::Rng;

    fn close<const D: usize>(a: Tensor<D>, b: Tensor<D>, tol: f32, what: &str) {
        let (a, b) = (
            a.to_data().try_to_vec::<f32>().unwrap(),
            b.to_data().try_to_vec::<f32>().unwrap(),
        );
        assert_eq!(a.len(), b.len(), "{what}");
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!(
                (x - y).abs() <= tol * (scale + y.abs()),
                "{what}[{i}]: {x} vs {y} (largest {scale})"
            );
        }
    }

    /// `p`'s gradients in two graphs agree.
    fn grads_close<const D: usize>(p: &Tensor<D>, a: &Grads, b: &Grads, what: &str) {
        close(p.grad(a).unwrap(), p.grad(b).unwrap(), 1e-3, what);
    }

    /// The fused layer gives burn's Linear → tensor-op batch norm → `max_dim` over the points:
    /// values, batch statistics and the gradients of the input, weights, scale and shift,
    /// with a negative scale on some channels, sizes off the micro-kernel's tiles and
    /// inputs off zero mean (as after a ReLU).
    #[test]
    fn matches_linear_batch_norm_and_max() {
        let dev = crate::learn::cpu().autodiff();
        let mut rng = Rng::new(5);
        for (b, n, k, c) in [(3, 37, 5, 19), (2, 300, 24, 40), (1, 7, 3, 1)] {
            let m = b * n;
            let x = random(&mut rng, [m, k], &dev)
                .add_scalar(0.6)
                .require_grad();
            let w = random(&mut rng, [k, c], &dev).require_grad();
            let g = random(&mut rng, [c], &dev).add_scalar(0.3).require_grad();
            let beta = random(&mut rng, [c], &dev).require_grad();
            let dp = random(&mut rng, [b, c], &dev);
            let (y, mean, var) =
                dense_bn_max(&x, w.clone(), g.clone(), beta.clone(), 1e-5, n).unwrap();
            let z = x.clone().matmul(w.clone());
            let mu = z.clone().mean_dim(0);
            let zc = z.sub(mu.clone());
            let v = zc.clone().square().mean_dim(0);
            let bn = zc
                .div(v.clone().add_scalar(1e-5).sqrt())
                .mul(g.clone().reshape([1, c]))
                .add(beta.clone().reshape([1, c]));
            let r = bn.reshape([b, n, c]).max_dim(1).reshape([b, c]);
            let what = format!("{b}x{n}x{k}x{c}");
            close(y.clone(), r.clone(), 1e-4, &format!("{what} y"));
            let t = |v: Vec<f32>| Tensor::<1>::from_data(v.as_slice(), &dev);
            close(t(mean), mu.reshape([c]), 1e-4, &format!("{what} mean"));
            close(t(var), v.reshape([c]), 1e-4, &format!("{what} var"));
            let gy = y.mul(dp.clone()).sum().backward();
            let gr = r.mul(dp).sum().backward();
            grads_close(&x, &gy, &gr, &format!("{what} dx"));
            grads_close(&w, &gy, &gr, &format!("{what} dw"));
            grads_close(&g, &gy, &gr, &format!("{what} dgamma"));
            grads_close(&beta, &gy, &gr, &format!("{what} dbeta"));
        }
    }

    /// Off the autodiff backend the op declines (the caller then uses burn's tensor ops).
    #[test]
    fn plain_device_declines() {
        let dev = crate::learn::cpu();
        let x = Tensor::<2>::zeros([4, 2], &dev);
        let g = Tensor::<1>::ones([3], &dev);
        let w = Tensor::<2>::ones([2, 3], &dev);
        assert!(dense_bn_max(&x, w, g.clone(), g, 1e-5, 2).is_none());
    }
}
