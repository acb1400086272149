//! Scoring crops with a trained classifier: batched, and parallel over the CPU cores.

use std::path::Path;

use burn::module::Module;
use burn::prelude::*;

use super::model::{featurize, Input, ModelSpec, Net};
use super::pointnet::FoldedPointNet;
use super::samples::Samples;
use crate::{Error, Result};

/// The network in its fastest inference form.
#[derive(Clone, Debug)]
enum Engine {
    /// PointNet with batch norm folded in.
    Folded(FoldedPointNet),
    /// Any network in validation mode.
    Net(Net),
}

/// A trained classifier ready to score closing-region crops (P(good grasp) per crop).
#[derive(Clone, Debug)]
pub struct Classifier {
    spec: ModelSpec,
    engine: Engine,
    threads: usize,
    batch: usize,
}

impl Classifier {
    /// From a network (any mode; its validation snapshot is used).
    pub fn new(spec: &ModelSpec, net: &Net) -> Self {
        let net = net.valid();
        let engine = match &net {
            Net::PointNet(p) => Engine::Folded(p.folded()),
            #[allow(unreachable_patterns)]
            _ => Engine::Net(net),
        };
        Classifier {
            spec: spec.clone(),
            engine,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            batch: 16,
        }
    }

    /// Reads a model file (or a checkpoint's network).
    pub fn load(path: &Path) -> Result<Self> {
        let (spec, net, _) = super::file::load_model(path, &super::cpu())?;
        Ok(Classifier::new(&spec, &net))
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

    /// Crops per forward pass inside a worker (default 16).
    pub fn with_batch(mut self, batch: usize) -> Self {
        self.batch = batch.max(1);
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
        if points.len() % n != 0 {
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
        let batches: Vec<(usize, usize)> = (0..crops)
            .step_by(self.batch)
            .map(|s| (s, (s + self.batch).min(crops)))
            .collect();
        let threads = self.threads.min(batches.len());
        let run = |range: &[(usize, usize)]| -> Result<Vec<[f32; 2]>> {
            let dev = super::cpu();
            let mut out = Vec::new();
            for &(a, b) in range {
                let p = &points[a * n..b * n];
                let nr = normals.map(|nr| &nr[a * n..b * n]);
                out.extend(self.forward(p, nr, &dev)?);
            }
            Ok(out)
        };
        if threads <= 1 {
            return run(&batches);
        }
        let per = batches.len().div_ceil(threads);
        std::thread::scope(|s| {
            let handles: Vec<_> = batches
                .chunks(per)
                .map(|part| {
                    let run = &run;
                    s.spawn(move || run(part))
                })
                .collect();
            let mut out = Vec::with_capacity(crops);
            for h in handles {
                out.extend(h.join().expect("scoring thread panicked")?);
            }
            Ok(out)
        })
    }

    fn forward(
        &self,
        points: &[[f32; 3]],
        normals: Option<&[[f32; 3]]>,
        dev: &Device,
    ) -> Result<Vec<[f32; 2]>> {
        let input = featurize(&self.spec, points, normals, dev)?;
        let logits = match (&self.engine, input) {
            (Engine::Folded(f), Input::Points(x)) => f.forward(x),
            (Engine::Net(net), x) => net.forward(x),
            #[allow(unreachable_patterns)]
            _ => unreachable!("folded engines exist for point input only"),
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
