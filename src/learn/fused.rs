//! Training-only fused ops for the per-point layers on burn's flex backend, recorded in burn's
//! autodiff graph with hand-written backward passes: batch norm with batch statistics (and an
//! optional ReLU), and the max pool over a crop's points.
//!
//! Written out as burn tensor ops, batch norm + ReLU takes about 25 passes over the `[B·N, C]`
//! activations (forward, backward, gradient sums); these take 4 (statistics, apply; gradient
//! sums, input gradient) and the pool 2, which was most of a training step besides the GEMMs.
//! The arithmetic is burn's and PyTorch's: biased batch variance for normalising, channel sums
//! accumulated per block of rows and added in a fixed order (the same result on any thread
//! count).

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, NodeGuard, Ops, OpsKind};
use burn::backend::flex::{FlexTensor, Layout};
use burn::backend::{Autodiff, Flex};
use burn::prelude::*;
use burn::tensor::{Bytes, DType, Shape};
use rayon::prelude::*;

/// The autodiff flex backend the fused ops are written for.
pub(super) type Ad = Autodiff<Flex>;

/// Rows per parallel block (a few hundred KiB of activations).
pub(super) const BLOCK: usize = 256;

/// The f32 values of a flex tensor, contiguous from offset 0 (copied only when they are not).
pub(super) fn values(t: &FlexTensor) -> FlexTensor {
    if t.is_contiguous() && t.layout().start_offset() == 0 {
        t.clone()
    } else {
        t.to_contiguous()
    }
}

/// A contiguous f32 flex tensor of `shape` over `v` (no copy).
pub(super) fn flex(v: Vec<f32>, shape: &[usize]) -> FlexTensor {
    FlexTensor::new(
        Bytes::from_elems(v),
        Layout::contiguous(Shape::from(shape.to_vec())),
        DType::F32,
    )
}

/// `y` as the output of `op` over `parents` in the autodiff graph, keeping `state()` for the
/// backward (built only when some parent is tracked).
pub(super) fn record<O: Backward<Flex, N>, const N: usize>(
    op: O,
    parents: [NodeGuard; N],
    state: impl FnOnce() -> O::State,
    y: FlexTensor,
) -> Tensor<2> {
    let out = match op
        .prepare::<NoCheckpointing>(parents)
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => prep.finish(state(), y),
        OpsKind::UnTracked(prep) => prep.finish(y),
    };
    Tensor::from_primitive::<Ad>(out)
}

/// The gradient of an op's output, its values contiguous.
pub(super) fn output_grad<S, const N: usize>(ops: &Ops<S, N>, grads: &mut Gradients) -> FlexTensor {
    values(&grads.consume::<Flex>(&ops.node))
}

/// Per-channel sums of `f(row, channel block)` over rows `[M, C]`, blocks of rows summed in f32
/// and the blocks in f64 in order.
pub(super) fn channel_sums<const K: usize>(
    rows: usize,
    c: usize,
    block: impl Fn(std::ops::Range<usize>, &mut [Vec<f32>; K]) + Sync,
) -> [Vec<f64>; K] {
    let blocks: Vec<[Vec<f32>; K]> = (0..rows.div_ceil(BLOCK))
        .into_par_iter()
        .map(|i| {
            let mut acc = std::array::from_fn(|_| vec![0.0f32; c]);
            block(i * BLOCK..((i + 1) * BLOCK).min(rows), &mut acc);
            acc
        })
        .collect();
    let mut out = std::array::from_fn(|_| vec![0.0f64; c]);
    for b in &blocks {
        for (o, a) in out.iter_mut().zip(b) {
            for (o, a) in o.iter_mut().zip(a) {
                *o += *a as f64;
            }
        }
    }
    out
}

/// The column means of rows `x` `[M, C]` (summed as [`channel_sums`] does).
pub(super) fn column_means(x: &[f32], m: usize, c: usize) -> Vec<f32> {
    channel_sums::<1>(m, c, |r, [a]| {
        for row in x[r.start * c..r.end * c].chunks_exact(c) {
            for (a, v) in a.iter_mut().zip(row) {
                *a += v;
            }
        }
    })[0]
        .iter()
        .map(|s| (s / m as f64) as f32)
        .collect()
}

/// Batch norm's scale and shift gradients (dγ = Σ g·(x − mean)·rstd, dβ = Σ g per channel)
/// from the sums `sg` = Σ g and `sgx` = Σ g·(x − mean).
pub(super) fn scale_shift_grads(sg: &[f64], sgx: &[f64], rstd: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let dgamma = sgx.iter().zip(rstd).map(|(&v, &r)| v as f32 * r).collect();
    (dgamma, sg.iter().map(|&v| v as f32).collect())
}

/// What the batch-norm backward keeps.
#[derive(Clone, Debug)]
struct BnState {
    x: FlexTensor,
    y: FlexTensor,
    mean: Vec<f32>,
    rstd: Vec<f32>,
    gamma: Vec<f32>,
    relu: bool,
}

#[derive(Debug)]
struct BnOp;

impl Backward<Flex, 3> for BnOp {
    type State = BnState;

    fn backward(self, ops: Ops<BnState, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let dy = output_grad(&ops, grads);
        let s = ops.state;
        let (dy, x, y) = (
            dy.storage::<f32>(),
            s.x.storage::<f32>(),
            s.y.storage::<f32>(),
        );
        let c = s.mean.len();
        let m = x.len() / c;
        let mean = &s.mean[..];
        // Σ g and Σ g·(x − mean) per channel, g = dy masked by the ReLU.
        let [sg, sgx] = match s.relu {
            true => grad_sums::<true>(dy, x, y, mean, m),
            false => grad_sums::<false>(dy, x, y, mean, m),
        };
        let (dgamma, dbeta) = scale_shift_grads(&sg, &sgx, &s.rstd);
        let [px, pg, pb] = ops.parents;
        if let Some(node) = px {
            // dx = γ·rstd · (g − Σg/M − x̂ · Σ(g·x̂)/M), x̂ = (x − mean)·rstd.
            let inv_m = 1.0 / m as f32;
            let k: Vec<f32> = s.gamma.iter().zip(&s.rstd).map(|(g, r)| g * r).collect();
            let p: Vec<f32> = dbeta.iter().map(|v| v * inv_m).collect();
            let q: Vec<f32> = dgamma
                .iter()
                .zip(&s.rstd)
                .map(|(v, r)| v * r * inv_m)
                .collect();
            let coef = [&k[..], &p, &q, mean];
            let dx = match s.relu {
                true => grad_input::<true>(dy, x, y, coef),
                false => grad_input::<false>(dy, x, y, coef),
            };
            grads.register::<Flex>(node.id, flex(dx, &[m, c]));
        }
        if let Some(node) = pg {
            grads.register::<Flex>(node.id, flex(dgamma, &[c]));
        }
        if let Some(node) = pb {
            grads.register::<Flex>(node.id, flex(dbeta, &[c]));
        }
    }
}

/// The output gradient with the ReLU's mask applied (`y` is the op's output).
#[inline(always)]
fn masked<const RELU: bool>(dy: f32, y: f32) -> f32 {
    if !RELU || y > 0.0 {
        dy
    } else {
        0.0
    }
}

/// Per-channel Σ g and Σ g·(x − mean) over rows `[m, C]`.
fn grad_sums<const RELU: bool>(
    dy: &[f32],
    x: &[f32],
    y: &[f32],
    mean: &[f32],
    m: usize,
) -> [Vec<f64>; 2] {
    let c = mean.len();
    channel_sums::<2>(m, c, |r, [ag, agx]| {
        let span = r.start * c..r.end * c;
        for ((d, xr), yr) in dy[span.clone()]
            .chunks_exact(c)
            .zip(x[span.clone()].chunks_exact(c))
            .zip(y[span].chunks_exact(c))
        {
            for ((((ag, agx), &d), (&xv, &yv)), &mu) in ag
                .iter_mut()
                .zip(agx.iter_mut())
                .zip(d)
                .zip(xr.iter().zip(yr))
                .zip(mean)
            {
                let g = masked::<RELU>(d, yv);
                *ag += g;
                *agx += g * (xv - mu);
            }
        }
    })
}

/// dx = k · (g − p − (x − mean) · q) per element, `coef` = [k, p, q, mean] per channel.
fn grad_input<const RELU: bool>(dy: &[f32], x: &[f32], y: &[f32], coef: [&[f32]; 4]) -> Vec<f32> {
    let [k, p, q, mean] = coef;
    let c = k.len();
    let mut dx = vec![0.0f32; x.len()];
    dx.par_chunks_mut(BLOCK * c)
        .zip(dy.par_chunks(BLOCK * c))
        .zip(x.par_chunks(BLOCK * c).zip(y.par_chunks(BLOCK * c)))
        .for_each(|((out, d), (xb, yb))| {
            for (((orow, drow), xr), yr) in out
                .chunks_exact_mut(c)
                .zip(d.chunks_exact(c))
                .zip(xb.chunks_exact(c))
                .zip(yb.chunks_exact(c))
            {
                for j in 0..c {
                    let g = masked::<RELU>(drow[j], yr[j]);
                    orow[j] = k[j] * (g - p[j] - (xr[j] - mean[j]) * q[j]);
                }
            }
        });
    dx
}

/// `(x − mean) · a + beta`, then the ReLU when asked, over rows `[M, C]`.
fn apply<const RELU: bool>(x: &[f32], mean: &[f32], a: &[f32], beta: &[f32]) -> Vec<f32> {
    let c = mean.len();
    let mut y = vec![0.0f32; x.len()];
    y.par_chunks_mut(BLOCK * c)
        .zip(x.par_chunks(BLOCK * c))
        .for_each(|(out, inp)| {
            for (orow, irow) in out.chunks_exact_mut(c).zip(inp.chunks_exact(c)) {
                for j in 0..c {
                    let v = (irow[j] - mean[j]) * a[j] + beta[j];
                    orow[j] = if RELU { v.max(0.0) } else { v };
                }
            }
        });
    y
}

/// Batch norm of rows `[M, C]` with the batch statistics (biased variance), `relu` after it
/// when asked, on an autodiff flex tensor; also the batch mean and biased variance per
/// channel. `None` when `x` is not on the autodiff flex backend.
pub fn batch_norm_train(
    x: &Tensor<2>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    eps: f64,
    relu: bool,
) -> Option<(Tensor<2>, Vec<f32>, Vec<f32>)> {
    let xa = x.clone().try_into_primitive::<Ad>().ok()?;
    let ga = gamma.try_into_primitive::<Ad>().ok()?;
    let ba = beta.try_into_primitive::<Ad>().ok()?;
    let xv = values(xa.primitive());
    let xs = xv.storage::<f32>();
    let [m, c] = x.dims();
    let mean = column_means(xs, m, c);
    let var: Vec<f32> = channel_sums::<1>(m, c, |r, [a]| {
        for row in xs[r.start * c..r.end * c].chunks_exact(c) {
            for ((a, v), mu) in a.iter_mut().zip(row).zip(&mean) {
                *a += (v - mu) * (v - mu);
            }
        }
    })[0]
        .iter()
        .map(|s| (s / m as f64) as f32)
        .collect();
    let rstd: Vec<f32> = var.iter().map(|v| 1.0 / (v + eps as f32).sqrt()).collect();
    let gv = values(ga.primitive()).storage::<f32>().to_vec();
    let bv = values(ba.primitive()).storage::<f32>().to_vec();
    let a: Vec<f32> = gv.iter().zip(&rstd).map(|(g, r)| g * r).collect();
    let y = match relu {
        true => apply::<true>(xs, &mean, &a, &bv),
        false => apply::<false>(xs, &mean, &a, &bv),
    };
    let y = flex(y, &[m, c]);
    let state = || BnState {
        x: xv.clone(),
        y: y.clone(),
        mean: mean.clone(),
        rstd,
        gamma: gv,
        relu,
    };
    let out = record(BnOp, [xa.node(), ga.node(), ba.node()], state, y.clone());
    Some((out, mean, var))
}

/// What the max-pool backward keeps: the winning point per crop and channel.
#[derive(Clone, Debug)]
struct PoolState {
    argmax: Vec<u32>,
    n: usize,
    c: usize,
}

#[derive(Debug)]
struct PoolOp;

impl Backward<Flex, 1> for PoolOp {
    type State = PoolState;

    fn backward(self, ops: Ops<PoolState, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let dy = output_grad(&ops, grads);
        let s = ops.state;
        let dy = dy.storage::<f32>();
        let [parent] = ops.parents;
        let Some(node) = parent else { return };
        let c = s.c;
        let b = dy.len() / c;
        let mut dx = vec![0.0f32; b * s.n * c];
        for bi in 0..b {
            for j in 0..c {
                let k = bi * c + j;
                dx[(bi * s.n + s.argmax[k] as usize) * c + j] = dy[k];
            }
        }
        grads.register::<Flex>(node.id, flex(dx, &[b * s.n, c]));
    }
}

/// Max over each crop's `n` points of rows `[B·N, C]` → `[B, C]` (the first point wins a tie,
/// like burn's `max_dim`), on an autodiff flex tensor; `None` when it is not on that backend.
pub fn max_points(h: &Tensor<2>, n: usize) -> Option<Tensor<2>> {
    let ha = h.clone().try_into_primitive::<Ad>().ok()?;
    let hv = values(ha.primitive());
    let hs = hv.storage::<f32>();
    let [rows, c] = h.dims();
    let b = rows / n;
    let mut out = vec![0.0f32; b * c];
    let mut argmax = vec![0u32; b * c];
    out.par_chunks_mut(c)
        .zip(argmax.par_chunks_mut(c))
        .enumerate()
        .for_each(|(bi, (best, arg))| {
            let crop = &hs[bi * n * c..(bi + 1) * n * c];
            best.copy_from_slice(&crop[..c]);
            for (p, row) in crop.chunks_exact(c).enumerate().skip(1) {
                for j in 0..c {
                    if row[j] > best[j] {
                        best[j] = row[j];
                        arg[j] = p as u32;
                    }
                }
            }
        });
    let state = || PoolState { argmax, n, c };
    Some(record(PoolOp, [ha.node()], state, flex(out, &[b, c])))
}

#[cfg(test)]
pub(super) mod tests {
    use burn::tensor::activation::relu;
    use burn::tensor::Tensor;

    use super::*;
    use crate::rng::Rng;

    /// A tensor of `shape`, uniform in ±2.
    pub(in crate::learn) fn random<const D: usize>(
        rng: &mut Rng,
        shape: [usize; D],
        dev: &Device,
    ) -> Tensor<D> {
        let v: Vec<f32> = (0..shape.iter().product())
            .map(|_| rng.range(-2.0, 2.0))
            .collect();
        Tensor::from_data(TensorData::new(v, shape), dev)
    }

    fn close<const D: usize>(a: Tensor<D>, b: Tensor<D>, what: &str) {
        let (a, b) = (
            a.to_data().try_to_vec::<f32>().unwrap(),
            b.to_data().try_to_vec::<f32>().unwrap(),
        );
        assert_eq!(a.len(), b.len());
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert!(
                (x - y).abs() <= 1e-4 * (1.0 + y.abs()),
                "{what}[{i}]: {x} vs {y}"
            );
        }
    }

    /// The fused op gives burn's tensor-op batch norm (+ ReLU): values, batch statistics and
    /// the gradients of input, scale and shift, over a partial last block of rows.
    #[test]
    fn batch_norm_matches_tensor_ops() {
        let dev = crate::learn::cpu().autodiff();
        let mut rng = Rng::new(3);
        let (m, c) = (BLOCK * 2 + 37, 5);
        for with_relu in [true, false] {
            let x = random(&mut rng, [m, c], &dev)
                .add_scalar(0.7)
                .require_grad();
            let g = random(&mut rng, [c], &dev).require_grad();
            let b = random(&mut rng, [c], &dev).require_grad();
            let w = random(&mut rng, [m, c], &dev);
            let (y, mean, var) =
                batch_norm_train(&x, g.clone(), b.clone(), 1e-5, with_relu).unwrap();
            let mu = x.clone().mean_dim(0);
            let xc = x.clone().sub(mu.clone());
            let v = xc.clone().square().mean_dim(0);
            let r = xc
                .div(v.clone().add_scalar(1e-5).sqrt())
                .mul(g.clone().reshape([1, c]))
                .add(b.clone().reshape([1, c]));
            let r = if with_relu { relu(r) } else { r };
            close(y.clone(), r.clone(), "y");
            close(
                Tensor::<1>::from_data(mean.as_slice(), &dev),
                mu.reshape([c]),
                "mean",
            );
            close(
                Tensor::<1>::from_data(var.as_slice(), &dev),
                v.reshape([c]),
                "var",
            );
            let gy = y.mul(w.clone()).sum().backward();
            let gr = r.mul(w).sum().backward();
            close(x.grad(&gy).unwrap(), x.grad(&gr).unwrap(), "dx");
            close(g.grad(&gy).unwrap(), g.grad(&gr).unwrap(), "dgamma");
            close(b.grad(&gy).unwrap(), b.grad(&gr).unwrap(), "dbeta");
        }
    }

    /// The fused pool gives `max_dim` over the points: values and the input gradient.
    #[test]
    fn max_points_matches_max_dim() {
        let dev = crate::learn::cpu().autodiff();
        let mut rng = Rng::new(4);
        let (b, n, c) = (3, 7, 4);
        let h = random(&mut rng, [b * n, c], &dev).require_grad();
        let w = random(&mut rng, [b, c], &dev);
        let y = max_points(&h, n).unwrap();
        let r = h.clone().reshape([b, n, c]).max_dim(1).reshape([b, c]);
        close(y.clone(), r.clone(), "max");
        let gy = y.mul(w.clone()).sum().backward();
        let gr = r.mul(w).sum().backward();
        close(h.grad(&gy).unwrap(), h.grad(&gr).unwrap(), "dh");
    }

    /// Off the autodiff backend the ops decline (the callers then use burn's tensor ops).
    #[test]
    fn plain_device_declines() {
        let dev = crate::learn::cpu();
        let x = Tensor::<2>::zeros([4, 2], &dev);
        assert!(max_points(&x, 2).is_none());
        let g = Tensor::<1>::ones([2], &dev);
        assert!(batch_norm_train(&x, g.clone(), g, 1e-5, true).is_none());
    }
}
