//! Building blocks shared by the networks: seeded initialisation, Linear → BatchNorm → ReLU
//! blocks, and their batch-norm-folded inference form.

use burn::module::Param;
use burn::nn::{BatchNorm, BatchNormConfig, Linear};
use burn::prelude::*;
use burn::tensor::activation::relu;

use crate::rng::Rng;

/// A `[d_in, d_out]` Linear layer, Kaiming-uniform (bound √(1/d_in)) from `rng`, so the same
/// seed gives the same initial network whatever else runs in the process.
pub fn linear(rng: &mut Rng, d_in: usize, d_out: usize, bias: bool, device: &Device) -> Linear {
    let k = (1.0 / d_in as f32).sqrt();
    let w: Vec<f32> = (0..d_in * d_out).map(|_| rng.range(-k, k)).collect();
    let weight = Param::from_tensor(Tensor::<2>::from_data(
        TensorData::new(w, [d_in, d_out]),
        device,
    ));
    let bias = bias.then(|| {
        let b: Vec<f32> = (0..d_out).map(|_| rng.range(-k, k)).collect();
        Param::from_tensor(Tensor::<1>::from_data(TensorData::new(b, [d_out]), device))
    });
    Linear { weight, bias }
}

/// Uniform values in ±√(1/fan_in) of the given shape, for convolution weights.
pub fn uniform<const D: usize>(
    rng: &mut Rng,
    shape: [usize; D],
    fan_in: usize,
    device: &Device,
) -> Tensor<D> {
    let k = (1.0 / fan_in as f32).sqrt();
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.range(-k, k)).collect();
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// Linear (no bias) → BatchNorm → ReLU over rows `[M, d_in]` → `[M, d_out]`.
#[derive(Module, Debug)]
pub struct DenseBn {
    /// The affine map.
    pub linear: Linear,
    /// Batch norm over the `d_out` channels (axis 1).
    pub norm: BatchNorm,
}

impl DenseBn {
    /// A block `d_in → d_out`.
    pub fn new(rng: &mut Rng, d_in: usize, d_out: usize, device: &Device) -> Self {
        DenseBn {
            linear: linear(rng, d_in, d_out, false, device),
            norm: BatchNormConfig::new(d_out).init(device),
        }
    }

    /// `relu(bn(x W))`; batch statistics on an autodiff device in training mode.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let x = self.linear.forward(x);
        match train_norm(&self.norm, &x, true) {
            Some(y) => y,
            None => relu(batch_norm(&self.norm, x)),
        }
    }

    /// `bn(x W)` without the ReLU (for a caller that applies it after a max pool).
    pub fn forward_linear(&self, x: Tensor<2>) -> Tensor<2> {
        let x = self.linear.forward(x);
        match train_norm(&self.norm, &x, false) {
            Some(y) => y,
            None => batch_norm(&self.norm, x),
        }
    }

    /// `bn(x W)` max-pooled over each crop's `n` consecutive rows, `[B·N, d_in]` → `[B, d_out]`,
    /// without the ReLU (monotone, so the caller applies it after the pool). In training on
    /// the autodiff flex backend it is one fused op that never forms the `[B·N, d_out]` rows.
    pub fn forward_max(&self, x: Tensor<2>, n: usize) -> Tensor<2> {
        if let Some(y) = self.train_max(&x, n) {
            return y;
        }
        let h = self.forward_linear(x);
        let [rows, c] = h.dims();
        match super::fused::max_points(&h, n) {
            Some(g) => g,
            None => h
                .reshape([rows / n, n, c])
                .max_dim(1)
                .reshape([rows / n, c]),
        }
    }

    /// [`DenseBn::forward_max`] as the fused op, updating the running statistics; `None`
    /// outside training, off the autodiff flex backend or with a bias (which the op omits).
    fn train_max(&self, x: &Tensor<2>, n: usize) -> Option<Tensor<2>> {
        let bn = &self.norm;
        if !(x.device().is_autodiff() && bn.training.is_enabled()) || self.linear.bias.is_some() {
            return None;
        }
        let (y, mean, var) = super::fused_pool::dense_bn_max(
            x,
            self.linear.weight.val(),
            bn.gamma.val(),
            bn.beta.val(),
            bn.epsilon,
            n,
        )?;
        let ([m, _], [_, c]) = (x.dims(), y.dims());
        let dev = x.device();
        let mean = Tensor::<1>::from_data(TensorData::new(mean, [c]), &dev);
        let var = Tensor::<1>::from_data(TensorData::new(var, [c]), &dev);
        update_running(bn, mean, var, m, &dev);
        Some(y)
    }

    /// The inference form with the running statistics folded into the weights.
    pub fn folded(&self) -> Folded {
        let n = &self.norm;
        let var = n.running_var.value().inner();
        let mean = n.running_mean.value().inner();
        let gamma = n.gamma.val().inner();
        let beta = n.beta.val().inner();
        let scale = gamma.div(var.add_scalar(n.epsilon).sqrt());
        let w = self.linear.weight.val().inner();
        let [_, d_out] = w.dims();
        let mut b = beta.sub(mean.mul(scale.clone()));
        if let Some(bias) = &self.linear.bias {
            b = b.add(bias.val().inner().mul(scale.clone()));
        }
        Folded {
            w: w.mul(scale.reshape([1, d_out])),
            b: b.reshape([1, d_out]),
        }
    }
}

/// Training-mode batch norm (+ ReLU) of rows `[M, C]` as one fused op on the autodiff flex
/// backend, updating the running statistics like [`batch_norm`]; `None` outside training or
/// off that backend (then [`batch_norm`] runs).
fn train_norm(bn: &BatchNorm, x: &Tensor<2>, relu: bool) -> Option<Tensor<2>> {
    if !(x.device().is_autodiff() && bn.training.is_enabled()) {
        return None;
    }
    let (y, mean, var) =
        super::fused::batch_norm_train(x, bn.gamma.val(), bn.beta.val(), bn.epsilon, relu)?;
    let [m, c] = x.dims();
    let dev = x.device();
    let mean = Tensor::<1>::from_data(TensorData::new(mean, [c]), &dev);
    let var = Tensor::<1>::from_data(TensorData::new(var, [c]), &dev);
    update_running(bn, mean, var, m, &dev);
    Some(y)
}

/// Running statistics ← (1 − momentum) · running + momentum · batch (unbiased variance), like
/// burn and PyTorch.
fn update_running(bn: &BatchNorm, mean: Tensor<1>, var: Tensor<1>, m: usize, dev: &Device) {
    let mo = bn.momentum;
    let unbiased = m as f64 / (m.max(2) - 1) as f64;
    let rm = bn.running_mean.value_sync().to_device(dev);
    let rv = bn.running_var.value_sync().to_device(dev);
    let rm = rm.mul_scalar(1.0 - mo).add(mean.detach().mul_scalar(mo));
    let rv = rv
        .mul_scalar(1.0 - mo)
        .add(var.detach().mul_scalar(mo * unbiased));
    bn.running_mean.update(rm.detach());
    bn.running_var.update(rv.detach());
}

/// Batch norm of rows `[M, C]`. In training (autodiff device, training flag on) it normalises
/// with the batch statistics, written out as plain tensor ops (several times faster on flex
/// than burn's fused `batch_norm_train`, forward and backward) and updates the running
/// statistics like burn and PyTorch (unbiased variance); otherwise it uses the running ones.
pub fn batch_norm(bn: &BatchNorm, x: Tensor<2>) -> Tensor<2> {
    if !(x.device().is_autodiff() && bn.training.is_enabled()) {
        return bn.forward(x);
    }
    let [m, c] = x.dims();
    let dev = x.device();
    let mean = x.clone().mean_dim(0);
    let xc = x.sub(mean.clone());
    let var = xc.clone().square().mean_dim(0);
    let scale = var
        .clone()
        .add_scalar(bn.epsilon)
        .sqrt()
        .recip()
        .mul(bn.gamma.val().reshape([1, c]));
    let y = xc.mul(scale).add(bn.beta.val().reshape([1, c]));
    update_running(bn, mean.reshape([c]), var.reshape([c]), m, &dev);
    y
}

/// A dense layer `y = x W + b` with batch norm folded in (inference only).
#[derive(Clone, Debug)]
pub struct Folded {
    /// `[d_in, d_out]`.
    pub w: Tensor<2>,
    /// `[1, d_out]`.
    pub b: Tensor<2>,
}

impl Folded {
    /// From a plain Linear layer.
    pub fn from_linear(l: &Linear) -> Self {
        let w = l.weight.val().inner();
        let [_, d_out] = w.dims();
        let b = match &l.bias {
            Some(b) => b.val().inner().reshape([1, d_out]),
            None => Tensor::zeros([1, d_out], &w.device()),
        };
        Folded { w, b }
    }

    /// `relu(x W + b)`.
    pub fn relu(&self, x: Tensor<2>) -> Tensor<2> {
        relu(self.affine(x))
    }

    /// `x W + b`.
    pub fn affine(&self, x: Tensor<2>) -> Tensor<2> {
        x.matmul(self.w.clone()).add(self.b.clone())
    }
}
