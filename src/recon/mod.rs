//! Desktop-level reconstruction (the paper's section 3.1): view planning, TSDF fusion of the
//! depth frames, surface extraction, table/object segmentation and the acc_Match metric (eq. 4).

pub mod cloud;
pub mod matching;
pub mod pipeline;
pub mod ply;
pub mod segment;
pub mod truth;
pub mod truth_file;
pub mod tsdf;
pub mod views;

pub use cloud::{Aabb, PointCloud};
pub use matching::{acc_match, AccMatch, CloudIndex};
pub use pipeline::{reconstruct, ReconstructConfig, Reconstruction};
pub use segment::{segment, Plane, SegmentConfig, Segmentation};
pub use truth_file::{TruthFile, TRUTH_JSON};
pub use tsdf::{TsdfConfig, TsdfVolume};

#[cfg(test)]
mod fuzz_tests;
