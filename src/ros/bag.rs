//! Recorded sessions, the paper's offline workflow: read a ROS 2 bag (MCAP storage, Jazzy's
//! default, or SQLite `.db3`, Humble's; see [`super::rosbag2`]) with depth images (`sensor_msgs/msg/Image`, 16UC1 millimetres or 32FC1 metres), the camera's
//! `sensor_msgs/msg/CameraInfo` and the arm's `sensor_msgs/msg/JointState` and/or
//! `tf2_msgs/msg/TFMessage`, match every depth image to the arm's state by timestamp and turn the
//! session into a capture directory (depth PNG16 + `camera.json`) that `ssgrasp reconstruct`
//! reads.
//!
//! - **Times**: each message's `header.stamp` (acquisition time); a zero stamp falls back to the
//!   recorder's log time. Messages may be stored in any order: each stream is sorted by stamp.
//!   Images with the stamp of an earlier image are duplicates and dropped (counted).
//! - **Matching** ([`MatchMode::Interpolate`], the default): when joint states (or transforms)
//!   exist on both sides of the image within the tolerance, the joints are interpolated linearly
//!   in time (transforms: translation linearly, rotation by slerp); else the nearest state within
//!   the tolerance is used; else the frame is unmatched, discarded and reported.
//!   [`MatchMode::Nearest`] always takes the nearest state within the tolerance.
//! - **Camera pose**: `T_world_cam = FK(joints) · T_hand_cam` (eq. 1), the hand-eye from the
//!   robot model or an override; or, from TF, the chain of transforms from the world frame (the
//!   URDF's root link) to the image's `frame_id`, static transforms from `/tf_static`.
//!
//! The reading is in [`super::session`], with [`super::tf_buffer`] and [`super::time_match`];
//! both storages are read into the same records ([`super::mcap::McapFile`]) first, so they are
//! matched and reported alike.

pub use super::rosbag2::bag_files;
pub use super::session::{read_session, Session};

use crate::camera::CaptureWriter;
use crate::error::{Error, Result};
use crate::math::Iso3;
use crate::outputs::{check_out, discard_partial, move_into_place, partial_dir, OutLock, Owned};
use crate::robot::RobotModel;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// Name of the import report written beside `camera.json`.
pub const REPORT_JSON: &str = "import_report.json";

/// How a depth image is matched to the arm's state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MatchMode {
    /// Interpolate between the states around the image when both are within the tolerance,
    /// else the nearest within the tolerance.
    Interpolate,
    /// The nearest state within the tolerance.
    Nearest,
}

impl std::str::FromStr for MatchMode {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "interpolate" => Ok(MatchMode::Interpolate),
            "nearest" => Ok(MatchMode::Nearest),
            _ => Err(format!("`{s}`: expected interpolate or nearest")),
        }
    }
}

/// Where camera poses come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PoseSource {
    /// Joint states if the bag has them, else TF.
    Auto,
    /// Forward kinematics of the joint states × the hand-eye transform.
    Joints,
    /// The TF tree from the world frame to the image's frame.
    Tf,
}

impl std::str::FromStr for PoseSource {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "auto" => Ok(PoseSource::Auto),
            "joints" => Ok(PoseSource::Joints),
            "tf" => Ok(PoseSource::Tf),
            _ => Err(format!("`{s}`: expected auto, joints or tf")),
        }
    }
}

/// Options of the import.
#[derive(Clone, Debug)]
pub struct ImportOptions {
    /// Depth image topic (default: the only `Image` topic, or the one with `depth` in its name).
    pub depth_topic: Option<String>,
    /// Camera info topic (default: the `CameraInfo` topic beside the depth topic).
    pub info_topic: Option<String>,
    /// Joint state topic (default: the only `JointState` topic, or `/joint_states`).
    pub joints_topic: Option<String>,
    /// Largest time between an image and the state it is matched to, seconds.
    pub tolerance_s: f64,
    /// Interpolate or take the nearest state.
    pub matching: MatchMode,
    /// Joint states or TF.
    pub pose_source: PoseSource,
    /// Hand-eye override `T_hand_cam` (default: the robot model's).
    pub t_hand_cam: Option<Iso3>,
    /// TF world frame (default: the URDF's root link).
    pub world_frame: Option<String>,
    /// TF camera frame (default: the depth images' `frame_id`).
    pub camera_frame: Option<String>,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            depth_topic: None,
            info_topic: None,
            joints_topic: None,
            tolerance_s: 0.02,
            matching: MatchMode::Interpolate,
            pose_source: PoseSource::Auto,
            t_hand_cam: None,
            world_frame: None,
            camera_frame: None,
        }
    }
}

/// A depth image that was not written, and why.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Dropped {
    /// Position among the depth images in time order.
    pub index: usize,
    /// Its stamp, seconds.
    pub stamp: f64,
    /// Why it was dropped.
    pub reason: String,
}

/// What the import found and did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ImportReport {
    /// The bag's files.
    pub files: Vec<String>,
    /// Their storage: `mcap` or `sqlite3` (rosbag2's .db3).
    pub storage: String,
    /// rosbag2's compression of whole files or of each message (`zstd file`, `zstd message`;
    /// empty: none; MCAP's own chunk compression is in `chunks`).
    pub compression: String,
    /// Depth topic used.
    pub depth_topic: String,
    /// Camera info topic used.
    pub info_topic: String,
    /// Joint state topic used, if any.
    pub joints_topic: Option<String>,
    /// TF topics read.
    pub tf_topics: Vec<String>,
    /// `joints` or `tf`.
    pub pose_source: String,
    /// `interpolate` or `nearest`.
    pub matching: String,
    /// Matching tolerance, milliseconds.
    pub tolerance_ms: f64,
    /// Depth images in the bag.
    pub images: usize,
    /// Frames written.
    pub frames: usize,
    /// Frames whose state was interpolated.
    pub interpolated: usize,
    /// Frames matched to the nearest state.
    pub nearest: usize,
    /// Images with no state within the tolerance (discarded).
    pub unmatched: Vec<Dropped>,
    /// Images that could not be used for other reasons (duplicates, bad data).
    pub rejected: Vec<Dropped>,
    /// Joint state messages usable (with every arm joint).
    pub joint_states: usize,
    /// Joint state messages skipped (without every arm joint, or undecodable).
    pub joint_states_skipped: usize,
    /// Transforms read from TF topics.
    pub transforms: usize,
    /// Messages stored out of time order, per topic.
    pub out_of_order: BTreeMap<String, usize>,
    /// Median of (nearest state stamp − image stamp) over all images, milliseconds: a large
    /// value means the camera's and the arm's clocks differ.
    pub median_offset_ms: Option<f64>,
    /// Chunks read per compression (`""` = none).
    pub chunks: BTreeMap<String, usize>,
    /// The bag ended without an MCAP footer (interrupted recording).
    pub truncated: bool,
    /// Anything else worth knowing.
    pub warnings: Vec<String>,
}

/// What `import-bag` writes into its output folder.
pub const IMPORT: Owned = Owned {
    marker: crate::camera::capture_io::CAMERA_JSON,
    what: "a capture",
    entries: &["camera.json", "depth_*.png", REPORT_JSON],
};

/// Imports the bag at `bag` into the capture directory `out` (written beside it, then renamed
/// into place; an existing capture is replaced only with `overwrite`), with `import_report.json`
/// beside `camera.json`. Fails if no frame could be matched.
pub fn import_bag(
    bag: &Path,
    out: &Path,
    model: &RobotModel,
    opts: &ImportOptions,
    overwrite: bool,
) -> Result<ImportReport> {
    check_out(out, &IMPORT, overwrite, &[bag])?;
    let _lock = OutLock::acquire(out, "import-bag")?;
    let session = read_session(bag, model, opts)?;
    let r = &session.report;
    if session.frames.is_empty() {
        let why = r
            .unmatched
            .first()
            .or(r.rejected.first())
            .map(|d| d.reason.clone())
            .unwrap_or_else(|| "the depth topic has no images".into());
        return Err(Error::parse(
            bag,
            format!(
                "no depth image could be matched ({} images, {} unmatched, {} rejected; first: {why})",
                r.images,
                r.unmatched.len(),
                r.rejected.len()
            ),
        ));
    }
    let tmp = partial_dir(out, "")?;
    let written = (|| {
        let mut w = CaptureWriter::new(&tmp, &session.intrinsics)?;
        for f in &session.frames {
            w.push(f)?;
        }
        let json = serde_json::to_string_pretty(&session.report)
            .map_err(|e| Error::invalid("import report", e.to_string()))?;
        crate::error::write_atomic(&tmp.join(REPORT_JSON), json.as_bytes())
    })();
    if let Err(e) = written {
        discard_partial(&tmp);
        return Err(e);
    }
    move_into_place(&tmp, out, &IMPORT)?;
    Ok(session.report)
}
