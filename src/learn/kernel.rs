//! The folded PointNet's inference on plain arrays: each per-point layer one GEMM over a tile
//! of points that stays in cache (`gemm`'s micro-kernel on weights packed at load, bias and ReLU
//! in its epilogue), the last one fused with the max pool, so the `points × features`
//! activation of a whole crop is never stored; the head runs as GEMMs over a batch of crops.

use super::gemm::{Dense, MR};
use super::layers::Folded;

/// Points per tile, a multiple of the micro-kernel's rows: the widest activation of a tile
/// (120 × 1024 floats for the paper's width) fits in a core's L2 cache.
const TILE: usize = 20 * MR;

/// A folded layer as a [`Dense`] layer on arrays.
fn dense(f: &Folded) -> Dense {
    let [d_in, d_out] = f.w.dims();
    let w =
        f.w.clone()
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 weights");
    let b =
        f.b.clone()
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 bias");
    Dense::new(d_in, d_out, w, b)
}

/// A folded point MLP + max pool + head (PointNet's main network, or its T-Net) on arrays.
#[derive(Clone, Debug)]
pub struct PointMlpKernel {
    point: Vec<Dense>,
    fc: Vec<Dense>,
    out: Dense,
}

impl PointMlpKernel {
    /// From the folded layers: per-point, fully connected, output.
    pub fn new(point: &[Folded], fc: &[Folded], out: &Folded) -> Self {
        assert!(!point.is_empty(), "at least one point layer");
        PointMlpKernel {
            point: point.iter().map(dense).collect(),
            fc: fc.iter().map(dense).collect(),
            out: dense(out),
        }
    }

    /// The same network on the portable GEMMs (`matrixmultiply`), for comparison.
    pub fn portable(&self) -> Self {
        PointMlpKernel {
            point: self.point.iter().map(Dense::portable).collect(),
            fc: self.fc.iter().map(Dense::portable).collect(),
            out: self.out.portable(),
        }
    }

    /// Outputs per crop.
    pub fn d_out(&self) -> usize {
        self.out.d_out
    }

    /// Floating-point operations (two per multiply-add) of a forward over `crops` crops of
    /// `points` points.
    pub fn flops(&self, crops: usize, points: usize) -> f64 {
        let macs = |ls: &[Dense]| ls.iter().map(|l| (l.d_in * l.d_out) as f64).sum::<f64>();
        let head = macs(&self.fc) + macs(std::slice::from_ref(&self.out));
        2.0 * crops as f64 * (points as f64 * macs(&self.point) + head)
    }

    /// The max-pooled global feature of one crop (`[n, 3]` points) into `g`, without the last
    /// point layer's bias and ReLU (applied after the pool: exact, both are monotone).
    fn pooled(&self, pts: &[[f32; 3]], g: &mut [f32], buf: &mut Buffers) {
        g.fill(f32::NEG_INFINITY);
        let (last, first) = self.point.split_last().expect("at least one point layer");
        for tile in pts.chunks(TILE) {
            let rows = tile.len();
            buf.a.clear();
            buf.a.extend(tile.iter().flatten());
            for l in first {
                buf.b.resize(rows * l.d_out, 0.0);
                l.affine(&buf.a, rows, &mut buf.b, true);
                std::mem::swap(&mut buf.a, &mut buf.b);
            }
            last.max_into(&buf.a, rows, g, &mut buf.b);
        }
    }

    /// Outputs `[crops, d_out]` (row-major) of crops of already scaled points.
    pub fn forward(&self, crops: &[&[[f32; 3]]]) -> Vec<f32> {
        let last = self.point.last().expect("at least one point layer");
        let c = last.d_out;
        let mut buf = Buffers::default();
        let mut g = vec![0.0f32; crops.len() * c];
        for (pts, gi) in crops.iter().zip(g.chunks_exact_mut(c)) {
            self.pooled(pts, gi, &mut buf);
            for (v, b) in gi.iter_mut().zip(last.bias()) {
                *v = (*v + b).max(0.0);
            }
        }
        let rows = crops.len();
        for l in &self.fc {
            let mut h = vec![0.0f32; rows * l.d_out];
            l.affine(&g, rows, &mut h, true);
            g = h;
        }
        let mut out = vec![0.0f32; rows * self.out.d_out];
        self.out.affine(&g, rows, &mut out, false);
        out
    }
}

/// Scratch activations of one tile.
#[derive(Default)]
struct Buffers {
    a: Vec<f32>,
    b: Vec<f32>,
}

/// A folded PointNet (optional T-Net, main network) on arrays.
#[derive(Clone, Debug)]
pub struct PointNetKernel {
    /// Predicts a 3×3 input transform per crop.
    pub tnet: Option<PointMlpKernel>,
    /// The classifier.
    pub main: PointMlpKernel,
}

impl PointNetKernel {
    /// The same network on the portable GEMMs (`matrixmultiply`), for comparison.
    pub fn portable(&self) -> Self {
        PointNetKernel {
            tnet: self.tnet.as_ref().map(PointMlpKernel::portable),
            main: self.main.portable(),
        }
    }

    /// Floating-point operations of a forward over `crops` crops of `points` points.
    pub fn flops(&self, crops: usize, points: usize) -> f64 {
        let moved = self.tnet.as_ref().map_or(0.0, |t| {
            t.flops(crops, points) + 18.0 * (crops * points) as f64
        });
        moved + self.main.flops(crops, points)
    }

    /// Logits `[bad, good]` of crops of already scaled points.
    pub fn logits(&self, crops: &[&[[f32; 3]]]) -> Vec<[f32; 2]> {
        let out = match &self.tnet {
            None => self.main.forward(crops),
            Some(t) => {
                let m = t.forward(crops);
                let moved: Vec<Vec<[f32; 3]>> = crops
                    .iter()
                    .zip(m.chunks_exact(9))
                    .map(|(pts, m)| {
                        pts.iter()
                            .map(|p| {
                                std::array::from_fn(|j| {
                                    p[0] * m[j] + p[1] * m[3 + j] + p[2] * m[6 + j]
                                })
                            })
                            .collect()
                    })
                    .collect();
                let refs: Vec<&[[f32; 3]]> = moved.iter().map(Vec::as_slice).collect();
                self.main.forward(&refs)
            }
        };
        out.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
    }
}

#[cfg(test)]
mod tests {
    use burn::prelude::*;

    use crate::learn::{cpu, featurize, synthetic, ModelSpec, Net, PointNetConfig};

    #[test]
    fn micro_kernel_and_portable_paths_match_the_folded_network() {
        let dev = cpu();
        for tnet in [false, true] {
            let mut cfg = PointNetConfig::cpu();
            cfg.tnet = tnet;
            // 250 points: two full tiles and a partial one of 10 rows (not a multiple of 6).
            let n = 250;
            let spec = ModelSpec {
                num_points: n,
                ..ModelSpec::pointnet(cfg)
            };
            let ad = dev.clone().autodiff();
            let net = Net::new(&spec, 5, &ad);
            let s = synthetic::grasp_crops(5, n, 2, 3);
            for _ in 0..3 {
                let _ = net.forward(featurize(&spec, &s.points, None, &ad).unwrap());
            }
            let Net::PointNet(p) = net.valid() else {
                unreachable!("a PointNet spec")
            };
            let folded = p.folded();
            let x: Vec<f32> = s
                .points
                .iter()
                .flatten()
                .map(|v| v * spec.input_scale)
                .collect();
            let x = Tensor::<3>::from_data(TensorData::new(x.clone(), [s.len(), n, 3]), &dev);
            let want = folded.forward(x).try_into_vec_as::<f32>().unwrap();
            let scaled: Vec<[f32; 3]> = s
                .points
                .iter()
                .map(|q| q.map(|v| v * spec.input_scale))
                .collect();
            let crops: Vec<&[[f32; 3]]> = scaled.chunks_exact(n).collect();
            let fast = folded.kernel();
            let slow = fast.portable();
            assert_eq!(
                fast.main.point[0].simd(),
                super::super::gemm::simd_available()
            );
            for (k, what) in [(&fast, "micro-kernel"), (&slow, "portable")] {
                let got: Vec<f32> = k.logits(&crops).into_iter().flatten().collect();
                assert_eq!(got.len(), want.len());
                for (x, y) in want.iter().zip(&got) {
                    assert!(
                        (x - y).abs() <= 1e-4 * (1.0 + x.abs()),
                        "tnet {tnet} {what}: {x} vs {y}"
                    );
                }
            }
            assert!(want.iter().any(|l| (l - want[0]).abs() > 1e-3), "{want:?}");
        }
    }
}
