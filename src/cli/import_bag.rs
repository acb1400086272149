//! `ssgrasp import-bag`: turn a recorded ROS 2 session (an MCAP or SQLite .db3 bag) into a
//! capture directory.

use crate::robot_file::RobotConfig;
use crate::ros::bag::{import_bag, ImportOptions, MatchMode, PoseSource};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `ssgrasp import-bag`.
#[derive(Debug, Args)]
pub struct ImportBagArgs {
    /// The bag: a rosbag2 directory (metadata.yaml with .mcap or .db3 files, compressed or not),
    /// or one .mcap or .db3 file.
    pub bag: PathBuf,
    /// Output capture directory (depth PNG16 + camera.json + import_report.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Largest time between a depth image and the joint state (or transform) it is matched to.
    #[arg(long, default_value_t = 20.0)]
    pub tolerance_ms: f64,
    /// `interpolate` between the states around an image (else the nearest), or `nearest`.
    #[arg(long, default_value = "interpolate")]
    pub matching: MatchMode,
    /// Camera poses from `joints` (FK × hand-eye), `tf`, or `auto` (joints if the bag has them).
    #[arg(long, default_value = "auto")]
    pub pose_source: PoseSource,
    /// Depth image topic (sensor_msgs/msg/Image, 16UC1 or 32FC1).
    #[arg(long)]
    pub depth_topic: Option<String>,
    /// Joint state topic (sensor_msgs/msg/JointState).
    #[arg(long)]
    pub joints_topic: Option<String>,
    /// Camera info topic (sensor_msgs/msg/CameraInfo).
    #[arg(long)]
    pub info_topic: Option<String>,
    /// TF frame of the camera's optical frame (default: the images' frame_id).
    #[arg(long)]
    pub camera_frame: Option<String>,
    /// `sim` (the embedded URDF and hand-eye) or a robot file (TOML) with the URDF and a
    /// hand-eye override.
    #[arg(long, default_value = "sim")]
    pub robot: String,
    /// Replace an existing capture in --out.
    #[arg(long)]
    pub overwrite: bool,
}

/// Runs `ssgrasp import-bag`.
pub fn run(a: &ImportBagArgs) -> anyhow::Result<()> {
    let robot = RobotConfig::from_arg(&a.robot)?;
    let model = robot.model()?;
    let opts = ImportOptions {
        depth_topic: a.depth_topic.clone(),
        info_topic: a.info_topic.clone(),
        joints_topic: a.joints_topic.clone(),
        tolerance_s: a.tolerance_ms * 1e-3,
        matching: a.matching,
        pose_source: a.pose_source,
        t_hand_cam: robot.t_hand_cam()?,
        world_frame: None,
        camera_frame: a.camera_frame.clone(),
    };
    let r = import_bag(&a.bag, &a.out, &model, &opts, a.overwrite)?;
    let compressed = if r.compression.is_empty() {
        String::new()
    } else {
        format!(", {}", r.compression)
    };
    println!(
        "{} ({}{compressed}): {} depth images on {} → {} frames in {} (poses from {}, {} \
         interpolated, {} nearest); {} unmatched within {} ms and discarded, {} rejected",
        a.bag.display(),
        r.storage,
        r.images,
        r.depth_topic,
        r.frames,
        a.out.display(),
        r.pose_source,
        r.interpolated,
        r.nearest,
        r.unmatched.len(),
        r.tolerance_ms,
        r.rejected.len()
    );
    for d in r.unmatched.iter().chain(&r.rejected) {
        println!("  image {} at {:.3} s: {}", d.index, d.stamp, d.reason);
    }
    for w in &r.warnings {
        println!("  warning: {w}");
    }
    Ok(())
}
