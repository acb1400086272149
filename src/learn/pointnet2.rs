//! PointNet++ (Qi et al. 2017), small single-scale grouping: one set-abstraction level
//! (farthest-point sampled centroids, ball-query groups, a shared MLP on the group's local
//! coordinates, max pool per group), then a global level over the centroids (their
//! coordinates and features through a shared MLP, max pool) and a fully connected head.
//!
//! Sampling and grouping depend on the input coordinates only, so they run on the CPU before
//! the network ([`group`]); the network sees the local coordinates and the centroids.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::layers::DenseBn;
use super::pointnet::Head;
use crate::rng::Rng;

/// Sizes of the small PointNet++.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointNet2Config {
    /// Centroids per crop (farthest point sampling).
    pub centroids: usize,
    /// Ball radius in scaled units (the closing region spans about ±1 along y).
    pub radius: f32,
    /// Points per group.
    pub group_size: usize,
    /// Shared MLP on the local coordinates of a group.
    pub local_mlp: Vec<usize>,
    /// Shared MLP on (centroid, group feature), max-pooled over the centroids.
    pub global_mlp: Vec<usize>,
    /// Fully connected widths before the output.
    pub head: Vec<usize>,
    /// Dropout before the output layer.
    pub dropout: f64,
}

impl PointNet2Config {
    /// The widths of PointNet++ SSG's first and last levels: 256 × 32 groups, 64-64-128,
    /// 256-512-1024, FC 512-256.
    pub fn paper() -> Self {
        PointNet2Config {
            centroids: 256,
            radius: 0.2,
            group_size: 32,
            local_mlp: vec![64, 64, 128],
            global_mlp: vec![256, 512, 1024],
            head: vec![512, 256],
            dropout: 0.3,
        }
    }

    /// Small enough to train on two cores: 64 × 32 groups, 32-32-64, 128-256, FC 128.
    pub fn cpu() -> Self {
        PointNet2Config {
            centroids: 64,
            radius: 0.25,
            group_size: 32,
            local_mlp: vec![32, 32, 64],
            global_mlp: vec![128, 256],
            head: vec![128],
            dropout: 0.3,
        }
    }

    /// For tests: 16 × 16 groups, 16-32, 32, FC 16.
    pub fn tiny() -> Self {
        PointNet2Config {
            centroids: 16,
            radius: 0.4,
            group_size: 16,
            local_mlp: vec![16, 32],
            global_mlp: vec![32],
            head: vec![16],
            dropout: 0.0,
        }
    }

    /// Rejects zero sizes or widths.
    pub fn check(&self) -> crate::Result<()> {
        let ok = self.centroids > 0
            && self.group_size > 0
            && self.radius > 0.0
            && !self.local_mlp.is_empty()
            && !self.global_mlp.is_empty()
            && !self
                .local_mlp
                .iter()
                .chain(&self.global_mlp)
                .chain(&self.head)
                .any(|&w| w == 0)
            && (0.0..1.0).contains(&self.dropout);
        if ok {
            Ok(())
        } else {
            Err(crate::Error::invalid(
                "PointNet++ config",
                format!("{self:?}"),
            ))
        }
    }
}

/// Groups of one batch: local coordinates `[B·S·K, 3]` (divided by the radius) and centroids
/// `[B·S, 3]`, both scaled.
pub fn group(
    cfg: &PointNet2Config,
    points: &[[f32; 3]],
    num_points: usize,
    scale: f32,
) -> (Vec<f32>, Vec<f32>) {
    let (s, k) = (cfg.centroids, cfg.group_size);
    let b = points.len() / num_points;
    let mut local = Vec::with_capacity(b * s * k * 3);
    let mut cent = Vec::with_capacity(b * s * 3);
    let r2 = cfg.radius * cfg.radius;
    for crop in points.chunks_exact(num_points) {
        let p: Vec<[f32; 3]> = crop
            .iter()
            .map(|q| [q[0] * scale, q[1] * scale, q[2] * scale])
            .collect();
        for c in farthest_points(&p, s) {
            let c = p[c];
            cent.extend_from_slice(&c);
            let mut found = 0;
            let mut first = c;
            for q in &p {
                let d = [q[0] - c[0], q[1] - c[1], q[2] - c[2]];
                if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r2 {
                    if found == 0 {
                        first = *q;
                    }
                    local.extend(d.iter().map(|v| v / cfg.radius));
                    found += 1;
                    if found == k {
                        break;
                    }
                }
            }
            // Pad by repeating the first member (the centroid itself is always a member).
            let d = [first[0] - c[0], first[1] - c[1], first[2] - c[2]];
            for _ in found..k {
                local.extend(d.iter().map(|v| v / cfg.radius));
            }
        }
    }
    (local, cent)
}

/// Indices of `m` farthest-point samples (starting from point 0; repeats if `m` > points).
pub fn farthest_points(p: &[[f32; 3]], m: usize) -> Vec<usize> {
    let mut out = Vec::with_capacity(m);
    let mut dist = vec![f32::INFINITY; p.len()];
    let mut cur = 0usize;
    for _ in 0..m {
        out.push(cur);
        let c = p[cur];
        let mut best = (f32::NEG_INFINITY, 0usize);
        for (j, q) in p.iter().enumerate() {
            let d = (q[0] - c[0]).powi(2) + (q[1] - c[1]).powi(2) + (q[2] - c[2]).powi(2);
            if d < dist[j] {
                dist[j] = d;
            }
            if dist[j] > best.0 {
                best = (dist[j], j);
            }
        }
        cur = best.1;
    }
    out
}

/// The small PointNet++ classifier.
#[derive(Module, Debug)]
pub struct PointNet2 {
    /// Per-group shared MLP.
    pub local: Vec<DenseBn>,
    /// Shared MLP over (centroid, group feature).
    pub global: Vec<DenseBn>,
    /// Classification head.
    pub head: Head,
    /// Centroids per crop.
    pub centroids: usize,
    /// Points per group.
    pub group_size: usize,
}

fn stack(rng: &mut Rng, d_in: usize, widths: &[usize], device: &Device) -> Vec<DenseBn> {
    let mut d = d_in;
    widths
        .iter()
        .map(|&w| {
            let l = DenseBn::new(rng, d, w, device);
            d = w;
            l
        })
        .collect()
}

impl PointNet2 {
    /// A freshly initialised network (weights from `seed`).
    pub fn new(cfg: &PointNet2Config, seed: u64, device: &Device) -> Self {
        let mut rng = Rng::new(seed);
        let local = stack(&mut rng, 3, &cfg.local_mlp, device);
        let c1 = *cfg.local_mlp.last().unwrap();
        let global = stack(&mut rng, c1 + 3, &cfg.global_mlp, device);
        let c2 = *cfg.global_mlp.last().unwrap();
        let head = Head::new(&mut rng, c2, &cfg.head, 2, cfg.dropout, device);
        PointNet2 {
            local,
            global,
            head,
            centroids: cfg.centroids,
            group_size: cfg.group_size,
        }
    }

    /// Logits `[B, 2]` from local coordinates `[B·S·K, 3]` and centroids `[B·S, 3]`.
    pub fn forward(&self, local: Tensor<2>, centroids: Tensor<2>) -> Tensor<2> {
        let (s, k) = (self.centroids, self.group_size);
        let [bsk, _] = local.dims();
        let bs = bsk / k;
        let b = bs / s;
        let mut h = local;
        for l in &self.local {
            h = l.forward(h);
        }
        let [_, c1] = h.dims();
        let g = h.reshape([bs, k, c1]).max_dim(1).reshape([bs, c1]);
        let mut h = Tensor::cat(vec![centroids, g], 1);
        for l in &self.global {
            h = l.forward(h);
        }
        let [_, c2] = h.dims();
        let g = h.reshape([b, s, c2]).max_dim(1).reshape([b, c2]);
        self.head.forward(g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_have_the_configured_shape_and_radius() {
        let cfg = PointNet2Config::tiny();
        let s = crate::learn::synthetic::grasp_crops(2, 64, 1, 3);
        let (local, cent) = group(&cfg, &s.points, 64, 1.0 / 0.035);
        assert_eq!(local.len(), 2 * 16 * 16 * 3);
        assert_eq!(cent.len(), 2 * 16 * 3);
        assert!(local.iter().all(|v| v.abs() <= 1.0 + 1e-5));
        let f = farthest_points(&[[0.0; 3], [1.0, 0.0, 0.0], [0.1, 0.0, 0.0]], 2);
        assert_eq!(f, vec![0, 1]);
    }
}
