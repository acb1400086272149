//! Grasp-quality classifiers (PointNet, PointNet++, GPD) in burn: training, evaluation, inference.
//!
//! Input: closing-region crops in the grasp frame ([`Samples`], `num_points` points each).
//! [`Net`] is the network of any architecture (a burn module); [`ModelSpec`] describes it and
//! travels in the model file ([`file`]).

pub mod data;
pub mod file;
pub mod infer;
pub mod layers;
pub mod metrics;
pub mod model;
pub mod plot;
pub mod pointnet;
pub mod report;
pub mod samples;
pub mod synthetic;
pub mod train;

pub use infer::Classifier;
pub use metrics::{evaluate, Metrics};
pub use model::{featurize, Arch, ArchConfig, Input, ModelSpec, Net};
pub use pointnet::{PointNet, PointNetConfig};
pub use samples::{Samples, NUM_POINTS};
pub use train::{train, EpochStats, Progress, TrainFiles, TrainOptions, TrainReport};

/// The CPU device every network runs on (burn's pure-Rust `flex` backend).
pub fn cpu() -> burn::prelude::Device {
    burn::prelude::Device::flex()
}

#[cfg(test)]
mod tests;
