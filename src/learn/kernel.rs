//! The folded PointNet's inference on plain arrays: each per-point layer one GEMM
//! (`matrixmultiply`'s AVX2/FMA kernels) over a tile of points that stays in cache, the last
//! one fused with the max pool, so the `points × features` activation of a whole crop is never
//! stored; the head runs as GEMMs over a batch of crops.

use super::layers::Folded;

/// Points per tile: the widest activation of a tile (128 × 1024 floats for the paper's width)
/// fits in a core's L2 cache.
const TILE: usize = 128;

/// A dense layer as row-major arrays.
#[derive(Clone, Debug)]
struct Dense {
    d_in: usize,
    d_out: usize,
    /// `[d_in, d_out]`.
    w: Vec<f32>,
    /// `[d_out]`.
    b: Vec<f32>,
}

impl Dense {
    fn new(f: &Folded) -> Self {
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
        Dense { d_in, d_out, w, b }
    }

    /// `out = x W` for `rows` rows of `x` (`[rows, d_in]`), `out` `[rows, d_out]`.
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

    /// `out = x W + b`, then ReLU when `relu`.
    fn affine(&self, x: &[f32], rows: usize, out: &mut [f32], relu: bool) {
        self.matmul(x, rows, out);
        for row in out[..rows * self.d_out].chunks_exact_mut(self.d_out) {
            for (v, b) in row.iter_mut().zip(&self.b) {
                *v += b;
                if relu {
                    *v = v.max(0.0);
                }
            }
        }
    }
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
            point: point.iter().map(Dense::new).collect(),
            fc: fc.iter().map(Dense::new).collect(),
            out: Dense::new(out),
        }
    }

    /// Outputs per crop.
    pub fn d_out(&self) -> usize {
        self.out.d_out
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
            buf.b.resize(rows * last.d_out, 0.0);
            last.matmul(&buf.a, rows, &mut buf.b);
            for row in buf.b.chunks_exact(last.d_out) {
                for (m, v) in g.iter_mut().zip(row) {
                    *m = m.max(*v);
                }
            }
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
            for (v, b) in gi.iter_mut().zip(&last.b) {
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
