//! PointNet (Qi et al.) for closing-region crops: an optional input transform (T-Net), a
//! shared per-point MLP, a global max pool and a fully connected head, batch norm throughout.
//!
//! Training runs the per-point layers as Linear on `[B·N, C]` (faster on the flex backend for
//! the backward pass); inference uses [`FoldedPointNet`], the same network with batch norm
//! folded into the weights and the last per-point bias and ReLU moved after the max pool
//! (exact: both are monotone per channel).

use burn::nn::{Dropout, DropoutConfig, Linear};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::kernel::{PointMlpKernel, PointNetKernel};
use super::layers::{linear, DenseBn, Folded};
use crate::rng::Rng;

/// Widths of a PointNet classifier.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointNetConfig {
    /// Shared per-point MLP widths (the last one is the global feature size).
    pub point_mlp: Vec<usize>,
    /// Fully connected head widths before the 2-class output.
    pub head: Vec<usize>,
    /// Learn a 3×3 input transform (T-Net) with the same widths.
    pub tnet: bool,
    /// Dropout probability before the output layer (training only).
    pub dropout: f64,
}

impl PointNetConfig {
    /// The paper's network: 64-128-1024, FC 512-256.
    pub fn paper() -> Self {
        PointNetConfig {
            point_mlp: vec![64, 128, 1024],
            head: vec![512, 256],
            tnet: false,
            dropout: 0.3,
        }
    }

    /// A smaller network that trains on two CPU cores: 32-64-256, FC 128-64.
    pub fn cpu() -> Self {
        PointNetConfig {
            point_mlp: vec![32, 64, 256],
            head: vec![128, 64],
            tnet: false,
            dropout: 0.3,
        }
    }

    /// A tiny network for tests: 16-32, FC 16.
    pub fn tiny() -> Self {
        PointNetConfig {
            point_mlp: vec![16, 32],
            head: vec![16],
            tnet: false,
            dropout: 0.0,
        }
    }

    /// Rejects empty or zero widths and a dropout outside [0, 1).
    pub fn check(&self) -> crate::Result<()> {
        if self.point_mlp.is_empty() || self.point_mlp.contains(&0) || self.head.contains(&0) {
            return Err(crate::Error::invalid(
                "PointNet widths",
                format!(
                    "point_mlp {:?} / head {:?}: need ≥ 1 non-zero width",
                    self.point_mlp, self.head
                ),
            ));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(crate::Error::invalid(
                "dropout",
                format!("{} is not in [0, 1)", self.dropout),
            ));
        }
        Ok(())
    }
}

/// Shared per-point MLP followed by a max pool over the points.
#[derive(Module, Debug)]
pub struct PointFeat {
    /// Per-point blocks; the last one's output is pooled.
    pub layers: Vec<DenseBn>,
}

impl PointFeat {
    fn new(rng: &mut Rng, d_in: usize, widths: &[usize], device: &Device) -> Self {
        let mut d = d_in;
        let layers = widths
            .iter()
            .map(|&w| {
                let l = DenseBn::new(rng, d, w, device);
                d = w;
                l
            })
            .collect();
        PointFeat { layers }
    }

    /// `[B, N, C_in]` → global feature `[B, C]`. The last layer's ReLU runs after the max pool
    /// (the same values and gradients: it is monotone), on B rows instead of B·N.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let [b, n, c] = x.dims();
        let mut h = x.reshape([b * n, c]);
        let (last, first) = self.layers.split_last().expect("at least one point layer");
        for l in first {
            h = l.forward(h);
        }
        burn::tensor::activation::relu(last.forward_max(h, n))
    }
}

/// Fully connected blocks, dropout and a linear output layer.
#[derive(Module, Debug)]
pub struct Head {
    /// Hidden blocks.
    pub layers: Vec<DenseBn>,
    /// Dropout before the output (a no-op outside training).
    pub dropout: Dropout,
    /// Output layer.
    pub out: Linear,
}

impl Head {
    /// Blocks `d_in → widths…`, dropout, output `→ d_out`.
    pub fn new(
        rng: &mut Rng,
        d_in: usize,
        widths: &[usize],
        d_out: usize,
        dropout: f64,
        device: &Device,
    ) -> Self {
        let mut d = d_in;
        let layers = widths
            .iter()
            .map(|&w| {
                let l = DenseBn::new(rng, d, w, device);
                d = w;
                l
            })
            .collect();
        Head {
            layers,
            dropout: DropoutConfig::new(dropout).init(),
            out: linear(rng, d, d_out, true, device),
        }
    }

    /// `[B, C]` → `[B, d_out]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let mut h = x;
        for l in &self.layers {
            h = l.forward(h);
        }
        self.out.forward(self.dropout.forward(h))
    }
}

/// The input transform network: predicts a 3×3 matrix applied to every point.
#[derive(Module, Debug)]
pub struct TNet {
    /// Point features.
    pub feat: PointFeat,
    /// Regression head to 9 numbers (initialised to the identity).
    pub head: Head,
}

impl TNet {
    fn new(rng: &mut Rng, cfg: &PointNetConfig, device: &Device) -> Self {
        let feat = PointFeat::new(rng, 3, &cfg.point_mlp, device);
        let mut head = Head::new(
            rng,
            *cfg.point_mlp.last().unwrap(),
            &cfg.head,
            9,
            0.0,
            device,
        );
        let d = head.out.weight.dims()[0];
        head.out.weight = burn::module::Param::from_tensor(Tensor::zeros([d, 9], device));
        head.out.bias = Some(burn::module::Param::from_tensor(Tensor::from_data(
            TensorData::new(vec![1.0f32, 0., 0., 0., 1., 0., 0., 0., 1.], [9]),
            device,
        )));
        TNet { feat, head }
    }

    /// `[B, N, 3]` → the transformed points `[B, N, 3]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, _, _] = x.dims();
        let t = self
            .head
            .forward(self.feat.forward(x.clone()))
            .reshape([b, 3, 3]);
        x.matmul(t)
    }
}

/// PointNet classifier: `[B, N, 3]` points → `[B, 2]` logits.
#[derive(Module, Debug)]
pub struct PointNet {
    /// Optional input transform.
    pub tnet: Option<TNet>,
    /// Shared MLP + max pool.
    pub feat: PointFeat,
    /// Classification head.
    pub head: Head,
}

impl PointNet {
    /// A freshly initialised network (weights from `seed`).
    pub fn new(cfg: &PointNetConfig, seed: u64, device: &Device) -> Self {
        let mut rng = Rng::new(seed);
        let tnet = cfg.tnet.then(|| TNet::new(&mut rng, cfg, device));
        let feat = PointFeat::new(&mut rng, 3, &cfg.point_mlp, device);
        let head = Head::new(
            &mut rng,
            *cfg.point_mlp.last().unwrap(),
            &cfg.head,
            2,
            cfg.dropout,
            device,
        );
        PointNet { tnet, feat, head }
    }

    /// Logits `[B, 2]` of points `[B, N, 3]` (already scaled).
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let x = match &self.tnet {
            Some(t) => t.forward(x),
            None => x,
        };
        self.head.forward(self.feat.forward(x))
    }

    /// The inference form (batch norm folded in).
    pub fn folded(&self) -> FoldedPointNet {
        FoldedPointNet {
            tnet: self
                .tnet
                .as_ref()
                .map(|t| FoldedPointMlp::new(&t.feat, &t.head)),
            main: FoldedPointMlp::new(&self.feat, &self.head),
        }
    }
}

/// A point MLP + max pool + head with batch norm folded in.
#[derive(Clone, Debug)]
pub struct FoldedPointMlp {
    point: Vec<Folded>,
    fc: Vec<Folded>,
    out: Folded,
}

impl FoldedPointMlp {
    fn new(feat: &PointFeat, head: &Head) -> Self {
        FoldedPointMlp {
            point: feat.layers.iter().map(DenseBn::folded).collect(),
            fc: head.layers.iter().map(DenseBn::folded).collect(),
            out: Folded::from_linear(&head.out),
        }
    }

    /// `[B, N, 3]` → `[B, d_out]`. The per-point layers run channels-first on `[C, B·N]`
    /// (`Wᵀ h`), so the max pool reduces contiguous rows.
    fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let [b, n, c] = x.dims();
        let mut h = x.reshape([b * n, c]).transpose();
        let (last, first) = self.point.split_last().expect("at least one point layer");
        for l in first {
            h = burn::tensor::activation::relu(
                l.w.clone()
                    .transpose()
                    .matmul(h)
                    .add(l.b.clone().transpose()),
            );
        }
        let z = last.w.clone().transpose().matmul(h);
        let [c, _] = z.dims();
        let g = z.reshape([c, b, n]).max_dim(2).reshape([c, b]).transpose();
        let mut g = burn::tensor::activation::relu(g.add(last.b.clone()));
        for l in &self.fc {
            g = l.relu(g);
        }
        self.out.affine(g)
    }
}

impl FoldedPointMlp {
    /// The same network on plain arrays.
    fn kernel(&self) -> PointMlpKernel {
        PointMlpKernel::new(&self.point, &self.fc, &self.out)
    }
}

/// [`PointNet`] for inference, batch norm folded into the weights.
#[derive(Clone, Debug)]
pub struct FoldedPointNet {
    tnet: Option<FoldedPointMlp>,
    main: FoldedPointMlp,
}

impl FoldedPointNet {
    /// Logits `[B, 2]` of points `[B, N, 3]` (already scaled), on a plain (non-autodiff) device.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let x = match &self.tnet {
            Some(t) => {
                let [b, _, _] = x.dims();
                let m = t.forward(x.clone()).reshape([b, 3, 3]);
                x.matmul(m)
            }
            None => x,
        };
        self.main.forward(x)
    }

    /// The same network on plain arrays (the planner's fast path).
    pub fn kernel(&self) -> PointNetKernel {
        PointNetKernel {
            tnet: self.tnet.as_ref().map(FoldedPointMlp::kernel),
            main: self.main.kernel(),
        }
    }
}
