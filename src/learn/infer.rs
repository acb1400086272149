//! Scoring crops with a trained classifier: batched, and parallel over the CPU cores.

use std::path::Path;

use burn::module::Module;
use burn::prelude::*;

use super::kernel::PointNetKernel;
use super::model::{featurize, ModelSpec, Net};
use super::pointnet::FoldedPointNet;
use super::samples::Samples;
use crate::{Error, Result};

/// The network in its fastest inference form.
#[derive(Clone, Debug)]
enum Engine {
    /// PointNet with batch norm folded in, on burn and on plain arrays.
    Folded(Box<FoldedPointNet>, Box<PointNetKernel>),
    /// Any network in validation mode.
    Net(Box<Net>),
}

/// A trained classifier ready to score closing-region crops (P(good grasp) per crop).
#[derive(Clone, Debug)]
pub struct Classifier {
    spec: ModelSpec,
    engine: Engine,
    threads: usize,
    batch: usize,
    dedup: bool,
    kernel: bool,
}

impl Classifier {
    /// From a network (any mode; its validation snapshot is used).
    pub fn new(spec: &ModelSpec, net: &Net) -> Self {
        let net = net.valid();
        let engine = match &net {
            Net::PointNet(p) => {
                let f = p.folded();
                let k = f.kernel();
                Engine::Folded(Box::new(f), Box::new(k))
            }
            #[allow(unreachable_patterns)]
            _ => Engine::Net(Box::new(net)),
        };
        Classifier {
            spec: spec.clone(),
            engine,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            batch: 16,
            dedup: true,
            kernel: true,
        }
    }

    /// Reads a model file (or a checkpoint's network).
    pub fn load(path: &Path) -> Result<Self> {
        Ok(Self::load_with_info(path)?.0)
    }

    /// Loads a model file with its `info` (training options, validation, the gripper).
    pub fn load_with_info(path: &Path) -> Result<(Self, serde_json::Value)> {
        let (spec, net, info) = super::file::load_model(path, &super::cpu())?;
        Ok((Classifier::new(&spec, &net), info))
    }

    /// The network's description.
    pub fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    /// Worker threads (default: the available cores).
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.threads = threads.max(1);
        self
    }

    /// Most crops per forward pass inside a worker (default 16; fewer when there are too few
    /// crops for four passes per thread).
    pub fn with_batch(mut self, batch: usize) -> Self {
        self.batch = batch.max(1);
        self
    }

    /// Whether PointNet scores only the distinct points of a crop (default: yes; exact, since
    /// a repeated point adds nothing to a max pool once batch norm uses running statistics).
    pub fn with_dedup(mut self, dedup: bool) -> Self {
        self.dedup = dedup;
        self
    }

    /// Whether PointNet runs on the array kernel (default) or on burn's tensors (the same
    /// network; for comparison).
    pub fn with_kernel(mut self, kernel: bool) -> Self {
        self.kernel = kernel;
        self
    }

    /// Logits `[bad, good]` per crop; `points` holds the crops back to back
    /// (`spec().num_points` each, grasp frame, metres).
    pub fn logits(
        &self,
        points: &[[f32; 3]],
        normals: Option<&[[f32; 3]]>,
    ) -> Result<Vec<[f32; 2]>> {
        let n = self.spec.num_points;
        if !points.len().is_multiple_of(n) {
            return Err(Error::invalid(
                "crops",
                format!(
                    "{} points is not a whole number of {n}-point crops (the model expects {n} points per crop)",
                    points.len()
                ),
            ));
        }
        if let Some(nr) = normals {
            if nr.len() != points.len() {
                return Err(Error::invalid(
                    "crops",
                    format!("{} normals for {} points", nr.len(), points.len()),
                ));
            }
        }
        let crops = points.len() / n;
        if crops == 0 {
            return Ok(Vec::new());
        }
        // Work items: (crop ids, their points). PointNet scores the distinct points of each
        // crop (repeats from up-sampling change no per-point feature and no max), crops of
        // similar distinct counts batched together and padded by repeating a point.
        // At least a few jobs per thread, so that a thread the OS sets aside (another process
        // busy on the cores) holds up little at the end.
        let batch = self.batch.min(crops.div_ceil(4 * self.threads)).max(1);
        // Each crop's distinct points, found once and on the threads.
        let uniq: Vec<Vec<[f32; 3]>> = match (&self.engine, self.dedup) {
            (Engine::Folded(..), true) => {
                let ids: Vec<usize> = (0..crops).collect();
                crate::par::map(&ids, self.threads, 4, |&i| {
                    distinct(&points[i * n..(i + 1) * n])
                })
            }
            _ => Vec::new(),
        };
        let jobs: Vec<Vec<usize>> = match (&self.engine, self.dedup) {
            (Engine::Folded(..), true) => {
                let mut order: Vec<(usize, usize)> =
                    uniq.iter().enumerate().map(|(i, u)| (u.len(), i)).collect();
                order.sort_unstable_by(|a, b| b.cmp(a));
                order
                    .chunks(batch)
                    .map(|c| c.iter().map(|&(_, i)| i).collect())
                    .collect()
            }
            _ => (0..crops)
                .collect::<Vec<_>>()
                .chunks(batch)
                .map(<[usize]>::to_vec)
                .collect(),
        };
        let dev = super::cpu();
        let parts = crate::par::map(&jobs, self.threads, 1, |ids| {
            self.forward(points, normals, &uniq, ids, &dev)
        });
        let mut out = vec![[0.0f32; 2]; crops];
        for (ids, logits) in jobs.iter().zip(parts) {
            for (&i, l) in ids.iter().zip(logits?) {
                out[i] = l;
            }
        }
        Ok(out)
    }

    /// Logits of the crops `ids`; `uniq` holds each crop's distinct points where the folded
    /// engine scores only those (empty otherwise).
    fn forward(
        &self,
        points: &[[f32; 3]],
        normals: Option<&[[f32; 3]]>,
        uniq: &[Vec<[f32; 3]>],
        ids: &[usize],
        dev: &Device,
    ) -> Result<Vec<[f32; 2]>> {
        let n = self.spec.num_points;
        let crop = |i: usize| -> &[[f32; 3]] {
            match uniq.get(i) {
                Some(u) => u,
                None => &points[i * n..(i + 1) * n],
            }
        };
        let logits = match &self.engine {
            Engine::Folded(_, k) if self.kernel => {
                let s = self.spec.input_scale;
                let crops: Vec<Vec<[f32; 3]>> = ids
                    .iter()
                    .map(|&i| crop(i).iter().map(|p| p.map(|v| v * s)).collect())
                    .collect();
                let refs: Vec<&[[f32; 3]]> = crops.iter().map(Vec::as_slice).collect();
                return Ok(k.logits(&refs));
            }
            Engine::Folded(f, _) => {
                let crops: Vec<&[[f32; 3]]> = ids.iter().map(|&i| crop(i)).collect();
                let m = crops.iter().map(|c| c.len()).max().unwrap_or(1);
                let s = self.spec.input_scale;
                let mut flat = Vec::with_capacity(ids.len() * m * 3);
                for c in &crops {
                    for k in 0..m {
                        let p = c.get(k).unwrap_or(&c[0]);
                        flat.extend_from_slice(&[p[0] * s, p[1] * s, p[2] * s]);
                    }
                }
                let x = Tensor::<3>::from_data(TensorData::new(flat, [ids.len(), m, 3]), dev);
                f.forward(x)
            }
            Engine::Net(net) => {
                let mut p = Vec::with_capacity(ids.len() * n);
                let mut nr = normals.map(|_| Vec::with_capacity(ids.len() * n));
                for &i in ids {
                    p.extend_from_slice(&points[i * n..(i + 1) * n]);
                    if let (Some(dst), Some(src)) = (nr.as_mut(), normals) {
                        dst.extend_from_slice(&src[i * n..(i + 1) * n]);
                    }
                }
                let input = featurize(&self.spec, &p, nr.as_deref(), dev)?;
                net.forward(input)
            }
        };
        let v = logits
            .try_into_vec_as::<f32>()
            .map_err(|e| Error::invalid("logits", format!("{e:?}")))?;
        Ok(v.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
    }

    /// P(good grasp) per crop (softmax of the logits).
    pub fn score(&self, points: &[[f32; 3]], normals: Option<&[[f32; 3]]>) -> Result<Vec<f32>> {
        Ok(self
            .logits(points, normals)?
            .into_iter()
            .map(|[a, b]| prob_good(a, b))
            .collect())
    }

    /// P(good grasp) per crop of the planner's crops (`grasp::crop::Crop`, each with
    /// `spec().num_points` points); normals are passed on when every crop has them.
    pub fn score_crops(&self, crops: &[crate::grasp::crop::Crop]) -> Result<Vec<f32>> {
        let n = self.spec.num_points;
        if let Some((i, c)) = crops.iter().enumerate().find(|(_, c)| c.points.len() != n) {
            return Err(Error::invalid(
                "crops",
                format!(
                    "crop {i} has {} points, the model expects {n}",
                    c.points.len()
                ),
            ));
        }
        let points: Vec<[f32; 3]> = crops
            .iter()
            .flat_map(|c| c.points.iter().copied())
            .collect();
        let normals: Option<Vec<[f32; 3]>> = crops
            .iter()
            .map(|c| c.normals.as_ref().filter(|v| v.len() == n))
            .collect::<Option<Vec<_>>>()
            .map(|v| v.into_iter().flatten().copied().collect());
        self.score(&points, normals.as_deref())
    }

    /// P(good grasp) for every crop of `s`.
    pub fn score_samples(&self, s: &Samples) -> Result<Vec<f32>> {
        if s.num_points != self.spec.num_points {
            return Err(Error::invalid(
                "crops",
                format!(
                    "crops have {} points, the model expects {}",
                    s.num_points, self.spec.num_points
                ),
            ));
        }
        self.score(&s.points, s.normals.as_deref())
    }
}

/// Softmax probability of class 1 from two logits.
pub fn prob_good(bad: f32, good: f32) -> f32 {
    1.0 / (1.0 + (bad - good).exp())
}

/// The distinct points of a crop (bitwise equality), in first-seen order.
pub fn distinct(points: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let key = |p: &[f32; 3]| (p[0].to_bits(), p[1].to_bits(), p[2].to_bits());
    let mut idx: Vec<usize> = (0..points.len()).collect();
    idx.sort_unstable_by_key(|&i| (key(&points[i]), i));
    idx.dedup_by_key(|i| key(&points[*i]));
    idx.sort_unstable();
    idx.into_iter().map(|i| points[i]).collect()
}
