//! Grasp-quality classifiers (PointNet, PointNet++, GPD) in burn: training, evaluation, inference.
//!
//! Input: closing-region crops in the grasp frame ([`Samples`], `num_points` points each).
//! [`Net`] is the network of any architecture (a burn module); [`ModelSpec`] describes it and
//! travels in the model file ([`file`]).

pub mod data;
pub mod file;
mod fused;
mod fused_pool;
pub mod gemm;
pub mod gpd;
pub mod infer;
pub mod job;
pub mod kernel;
pub mod layers;
pub mod metrics;
pub mod model;
pub mod normals;
pub mod plot;
pub mod pointnet;
pub mod pointnet2;
pub mod report;
pub mod samples;
pub mod synthetic;
pub mod train;

pub use gpd::{Gpd, GpdConfig};
pub use infer::Classifier;
pub use metrics::{evaluate, Metrics};
pub use model::{featurize, Arch, ArchConfig, Input, ModelSpec, Net};
pub use pointnet::{PointNet, PointNetConfig};
pub use pointnet2::{PointNet2, PointNet2Config};
pub use samples::{Samples, NUM_POINTS};
pub use train::{train, EpochStats, Progress, TrainFiles, TrainOptions, TrainReport};

/// The CPU device every network runs on (burn's pure-Rust `flex` backend).
pub fn cpu() -> burn::prelude::Device {
    burn::prelude::Device::flex()
}

#[cfg(test)]
mod tests;

/// Makes glibc's allocator keep freed memory instead of returning it to the kernel (no mmap
/// for large blocks, a 2 GiB trim threshold, one arena). The networks allocate and free
/// tensors of tens to hundreds of MiB every layer; without this each one is fresh pages from
/// the kernel, and a training step spends up to half its time in page faults (measured here:
/// CPU-preset step 690 → 370 ms, system time 3.1 → 0.3 s). Process-wide; the `train` and
/// `eval` commands and the benchmarks call it. A no-op on other platforms.
pub fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        extern "C" {
            fn mallopt(param: i32, value: i32) -> i32;
        }
        const M_TRIM_THRESHOLD: i32 = -1;
        const M_MMAP_MAX: i32 = -4;
        const M_ARENA_MAX: i32 = -8;
        // SAFETY: mallopt only changes allocator parameters; any value is accepted or refused.
        unsafe {
            mallopt(M_MMAP_MAX, 0);
            mallopt(M_TRIM_THRESHOLD, i32::MAX);
            mallopt(M_ARENA_MAX, 1);
        }
    }
}
