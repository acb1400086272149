//! GPD's grasp image classifier (ten Pas et al.): the closing region projected onto three
//! planes, each giving an occupancy/depth channel and three normal channels (12 channels,
//! 60×60 by default), and a LeNet-style CNN (conv 5×5 → pool → conv 5×5 → pool → FC → 2).

use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{Dropout, DropoutConfig, Linear};
use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

use super::layers::{linear, uniform};
use crate::rng::Rng;

/// Channels per projection plane: occupancy/depth, then the normal's x, y, z.
pub const CHANNELS_PER_VIEW: usize = 4;
/// All image channels.
pub const CHANNELS: usize = 3 * CHANNELS_PER_VIEW;

/// Image and network sizes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpdConfig {
    /// Image side in pixels.
    pub image: usize,
    /// Half extents of the imaged box in the grasp frame (metres): x approach, y closing, z.
    pub half_extent: [f32; 3],
    /// Output channels of the two convolutions.
    pub conv: [usize; 2],
    /// Hidden fully connected width.
    pub fc: usize,
    /// Dropout before the output layer.
    pub dropout: f64,
}

impl GpdConfig {
    /// GPD's LeNet: 60×60, conv 20 and 50, FC 500; the box is the gripper's closing region at
    /// full opening.
    pub fn paper() -> Self {
        let r = crate::grasp::crop::crop_region(&crate::robot::GripperGeometry::default());
        let h = r.half_extents();
        GpdConfig {
            image: 60,
            half_extent: [h.x, h.y, h.z],
            conv: [20, 50],
            fc: 500,
            dropout: 0.3,
        }
    }

    /// Narrower for two cores: conv 12 and 24, FC 128.
    pub fn cpu() -> Self {
        GpdConfig {
            conv: [12, 24],
            fc: 128,
            ..GpdConfig::paper()
        }
    }

    /// For tests: 28×28, conv 4 and 8, FC 16.
    pub fn tiny() -> Self {
        GpdConfig {
            image: 28,
            conv: [4, 8],
            fc: 16,
            dropout: 0.0,
            ..GpdConfig::paper()
        }
    }

    /// Pixels per side after the two conv + pool stages.
    pub fn final_side(&self) -> usize {
        ((self.image.saturating_sub(4)) / 2).saturating_sub(4) / 2
    }

    /// Rejects images too small for the two stages and zero widths.
    pub fn check(&self) -> crate::Result<()> {
        let ok = self.final_side() >= 1
            && self.conv.iter().all(|&c| c > 0)
            && self.fc > 0
            && self.half_extent.iter().all(|&h| h > 0.0)
            && (0.0..1.0).contains(&self.dropout);
        if ok {
            Ok(())
        } else {
            Err(crate::Error::invalid(
                "GPD config",
                format!("{self:?} (image ≥ 16 px)"),
            ))
        }
    }
}

/// Renders crops into `[B, 12, S, S]` images (row-major, flat). Per view along axis `a`
/// (x, then y, then z), the pixel grid spans the other two axes in order, and each pixel
/// keeps the point nearest the viewer on the negative side of `a`: channel 0 = 1 − 0.9 ×
/// normalised depth (0 = empty), channels 1–3 = that point's normal.
pub fn images(
    cfg: &GpdConfig,
    points: &[[f32; 3]],
    normals: &[[f32; 3]],
    num_points: usize,
) -> Vec<f32> {
    let s = cfg.image;
    let b = points.len() / num_points;
    let plane = s * s;
    let mut out = vec![0f32; b * CHANNELS * plane];
    let h = cfg.half_extent;
    let views = [(0usize, 1usize, 2usize), (1, 0, 2), (2, 0, 1)];
    for (i, (crop, nrm)) in points
        .chunks_exact(num_points)
        .zip(normals.chunks_exact(num_points))
        .enumerate()
    {
        let img = &mut out[i * CHANNELS * plane..(i + 1) * CHANNELS * plane];
        for (v, &(a, u, w)) in views.iter().enumerate() {
            let base = v * CHANNELS_PER_VIEW * plane;
            let mut depth = vec![f32::INFINITY; plane];
            for (p, n) in crop.iter().zip(nrm) {
                let f = |k: usize| (p[k] + h[k]) / (2.0 * h[k]);
                let (d, x, y) = (f(a), f(u), f(w));
                if !(0.0..=1.0).contains(&d) || !(0.0..1.0).contains(&x) || !(0.0..1.0).contains(&y)
                {
                    continue;
                }
                let px = (y * s as f32) as usize * s + (x * s as f32) as usize;
                if d < depth[px] {
                    depth[px] = d;
                    img[base + px] = 1.0 - 0.9 * d;
                    for c in 0..3 {
                        img[base + (1 + c) * plane + px] = n[c];
                    }
                }
            }
        }
    }
    out
}

/// The CNN.
#[derive(Module, Debug)]
pub struct Gpd {
    /// First convolution (12 → conv[0], 5×5).
    pub conv1: Conv2d,
    /// Second convolution (conv[0] → conv[1], 5×5).
    pub conv2: Conv2d,
    /// 2×2 max pool.
    pub pool: MaxPool2d,
    /// Hidden fully connected layer.
    pub fc: Linear,
    /// Dropout before the output.
    pub dropout: Dropout,
    /// Output layer.
    pub out: Linear,
}

fn conv(rng: &mut Rng, c_in: usize, c_out: usize, device: &Device) -> Conv2d {
    let mut c = Conv2dConfig::new([c_in, c_out], [5, 5]).init(device);
    let fan_in = c_in * 25;
    c.weight = Param::from_tensor(uniform(rng, [c_out, c_in, 5, 5], fan_in, device));
    c.bias = Some(Param::from_tensor(uniform(rng, [c_out], fan_in, device)));
    c
}

impl Gpd {
    /// A freshly initialised network (weights from `seed`).
    pub fn new(cfg: &GpdConfig, seed: u64, device: &Device) -> Self {
        let mut rng = Rng::new(seed);
        let side = cfg.final_side();
        Gpd {
            conv1: conv(&mut rng, CHANNELS, cfg.conv[0], device),
            conv2: conv(&mut rng, cfg.conv[0], cfg.conv[1], device),
            pool: MaxPool2dConfig::new([2, 2]).init(),
            fc: linear(&mut rng, cfg.conv[1] * side * side, cfg.fc, true, device),
            dropout: DropoutConfig::new(cfg.dropout).init(),
            out: linear(&mut rng, cfg.fc, 2, true, device),
        }
    }

    /// Logits `[B, 2]` of images `[B, 12, S, S]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let h = self.pool.forward(relu(self.conv1.forward(x)));
        let h = self.pool.forward(relu(self.conv2.forward(h)));
        let [b, c, hh, ww] = h.dims();
        let h = relu(self.fc.forward(h.reshape([b, c * hh * ww])));
        self.out.forward(self.dropout.forward(h))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_mark_occupied_pixels_with_normals() {
        let cfg = GpdConfig::tiny();
        // One point at the centre of the region, normal +y.
        let pts = vec![[0.0f32, 0.0, 0.0]; 4];
        let nrm = vec![[0.0f32, 1.0, 0.0]; 4];
        let img = images(&cfg, &pts, &nrm, 4);
        let plane = 28 * 28;
        assert_eq!(img.len(), CHANNELS * plane);
        for v in 0..3 {
            let occ = &img[v * 4 * plane..(v * 4 + 1) * plane];
            assert_eq!(occ.iter().filter(|&&x| x > 0.0).count(), 1);
            let px = occ.iter().position(|&x| x > 0.0).unwrap();
            assert!((occ[px] - 0.55).abs() < 1e-6);
            assert_eq!(img[(v * 4 + 2) * plane + px], 1.0);
        }
        assert_eq!(cfg.final_side(), 4);
    }
}
