//! Desktop-level reconstruction: view planning (TSDF fusion and segmentation follow).

pub mod views;
