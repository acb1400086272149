//! Recorded sessions, the paper's offline workflow: read a ROS 2 bag (MCAP storage) with depth
//! images (`sensor_msgs/msg/Image`, 16UC1 millimetres or 32FC1 metres), the camera's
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

use super::mcap::{read_mcap, McapFile};
use super::ros_msgs::{self, CameraInfo, Image, JointStateMsg, TransformStamped};
use crate::camera::{CaptureWriter, DepthFrame, Intrinsics};
use crate::error::{Error, Result};
use crate::math::Iso3;
use crate::robot::{RobotModel, DOF};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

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

/// A recorded session turned into depth frames with camera poses.
#[derive(Clone, Debug)]
pub struct Session {
    /// Intrinsics from the camera info.
    pub intrinsics: Intrinsics,
    /// Matched frames in time order.
    pub frames: Vec<DepthFrame>,
    /// What happened.
    pub report: ImportReport,
}

/// The bag's files: the `.mcap` file itself, or every `.mcap` in a rosbag2 directory (sorted).
pub fn bag_files(path: &Path) -> Result<Vec<PathBuf>> {
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| Error::io(path, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    if files.is_empty() {
        let db3 = std::fs::read_dir(path)
            .map_err(|e| Error::io(path, e))?
            .any(|e| e.is_ok_and(|e| e.path().extension().is_some_and(|x| x == "db3")));
        let hint = if db3 {
            " (it holds a SQLite .db3 bag: convert it with `ros2 bag convert` to the mcap storage)"
        } else {
            ""
        };
        return Err(Error::invalid(
            "bag",
            format!("{}: no .mcap file in this directory{hint}", path.display()),
        ));
    }
    Ok(files)
}

/// One decoded message with its time.
struct Stamped<T> {
    t_ns: i64,
    msg: T,
}

/// Stamp of a message: the header's, or the log time when the header's is zero.
fn stamp(header_ns: i64, log_time: u64) -> i64 {
    if header_ns != 0 {
        header_ns
    } else {
        log_time as i64
    }
}

fn secs(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

/// The topics of each schema in the bag.
fn topics_of(files: &[McapFile], schema: &str) -> Vec<String> {
    let mut t: Vec<String> = files
        .iter()
        .flat_map(|f| {
            f.channels
                .values()
                .filter(|c| f.schema_name(c) == schema)
                .map(|c| c.topic.clone())
        })
        .collect();
    t.sort();
    t.dedup();
    t
}

/// Picks a topic: the one asked for (must exist with the right type), else by `prefer`.
fn pick_topic(
    files: &[McapFile],
    schema: &str,
    asked: &Option<String>,
    prefer: impl Fn(&[String]) -> Option<String>,
    flag: &str,
) -> Result<Option<String>> {
    let all = topics_of(files, schema);
    if let Some(a) = asked {
        if all.contains(a) {
            return Ok(Some(a.clone()));
        }
        return Err(Error::invalid(
            flag,
            format!("the bag has no {schema} topic `{a}` (its {schema} topics: {all:?})"),
        ));
    }
    Ok(match all.len() {
        0 => None,
        1 => Some(all[0].clone()),
        _ => prefer(&all),
    })
}

/// Messages of `topic`, in file order, with their log times.
fn messages<'a>(
    files: &'a [McapFile],
    topic: &'a str,
) -> impl Iterator<Item = (u64, &'a [u8])> + 'a {
    files.iter().flat_map(move |f| {
        f.messages.iter().filter_map(move |m| {
            let c = f.channel(m.channel_id)?;
            (c.topic == topic).then_some((m.log_time, m.data.as_slice()))
        })
    })
}

/// Counts stamps that go back in time in file order, then sorts.
fn sort_stamped<T>(v: &mut [Stamped<T>], topic: &str, report: &mut ImportReport) {
    let mut latest = i64::MIN;
    let mut back = 0;
    for s in v.iter() {
        if s.t_ns < latest {
            back += 1;
        }
        latest = latest.max(s.t_ns);
    }
    if back > 0 {
        report.out_of_order.insert(topic.to_string(), back);
    }
    v.sort_by_key(|s| s.t_ns);
}

/// The states bracketing time `t` in a sorted series: (index before or at, index after or at).
fn bracket<T>(v: &[Stamped<T>], t: i64) -> (Option<usize>, Option<usize>) {
    let i = v.partition_point(|s| s.t_ns <= t);
    let before = i.checked_sub(1);
    let after = if before.is_some_and(|b| v[b].t_ns == t) {
        before
    } else {
        (i < v.len()).then_some(i)
    };
    (before, after)
}

/// How a frame was matched: the two samples and the weight of the second.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Matched {
    Nearest(usize),
    Between(usize, usize, f64),
}

/// Matches time `t` in a sorted series, or says how far the nearest sample is.
fn match_time<T>(
    v: &[Stamped<T>],
    t: i64,
    tol_ns: i64,
    mode: MatchMode,
) -> std::result::Result<Matched, Option<f64>> {
    let (b, a) = bracket(v, t);
    let gap = |i: Option<usize>| i.map(|i| (v[i].t_ns - t).abs());
    let (gb, ga) = (gap(b), gap(a));
    if let (Some(b), Some(a), Some(gb), Some(ga)) = (b, a, gb, ga) {
        if mode == MatchMode::Interpolate && gb <= tol_ns && ga <= tol_ns && a != b {
            let w = (t - v[b].t_ns) as f64 / (v[a].t_ns - v[b].t_ns) as f64;
            return Ok(Matched::Between(b, a, w));
        }
    }
    let nearest = match (b.zip(gb), a.zip(ga)) {
        (Some(x), Some(y)) => Some(if y.1 < x.1 { y } else { x }),
        (x, y) => x.or(y),
    };
    match nearest {
        Some((i, g)) if g <= tol_ns => Ok(Matched::Nearest(i)),
        Some((_, g)) => Err(Some(g as f64 * 1e-6)),
        None => Err(None),
    }
}

type Iso64 = Isometry3<f64>;

fn iso64(t: &TransformStamped) -> std::result::Result<Iso64, String> {
    let [x, y, z] = t.translation;
    let [qx, qy, qz, qw] = t.rotation;
    let q = Quaternion::new(qw, qx, qy, qz);
    let n = q.norm();
    if !(n.is_finite() && (n - 1.0).abs() < 1e-3 && [x, y, z].iter().all(|v| v.is_finite())) {
        return Err(format!(
            "transform {} → {} is not rigid (|q| = {n})",
            t.header.frame_id, t.child_frame_id
        ));
    }
    Ok(Iso64::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// The TF tree: per child frame, its parent and its static transform or time series.
#[derive(Default)]
struct TfBuffer {
    statics: HashMap<String, (String, Iso64)>,
    dynamic: HashMap<String, (String, Vec<Stamped<Iso64>>)>,
}

impl TfBuffer {
    fn add(
        &mut self,
        t: &TransformStamped,
        t_ns: i64,
        is_static: bool,
    ) -> std::result::Result<(), String> {
        let iso = iso64(t)?;
        let parent = t.header.frame_id.trim_start_matches('/').to_string();
        let child = t.child_frame_id.trim_start_matches('/').to_string();
        if is_static {
            self.statics.insert(child, (parent, iso));
        } else {
            let e = self
                .dynamic
                .entry(child)
                .or_insert_with(|| (parent, vec![]));
            e.1.push(Stamped { t_ns, msg: iso });
        }
        Ok(())
    }

    fn sort(&mut self, report: &mut ImportReport) {
        for (child, (_, v)) in self.dynamic.iter_mut() {
            sort_stamped(v, &format!("tf {child}"), report);
        }
    }

    /// `T_world_frame` at `t`, and whether any edge was interpolated.
    fn lookup(
        &self,
        world: &str,
        frame: &str,
        t: i64,
        tol_ns: i64,
        mode: MatchMode,
    ) -> std::result::Result<(Iso64, bool), String> {
        let mut pose = Iso64::identity();
        let mut cur = frame.to_string();
        let mut interpolated = false;
        for _ in 0..64 {
            if cur == world {
                return Ok((pose, interpolated));
            }
            let (parent, edge) = if let Some((p, iso)) = self.statics.get(&cur) {
                (p.clone(), *iso)
            } else if let Some((p, v)) = self.dynamic.get(&cur) {
                let edge = match match_time(v, t, tol_ns, mode) {
                    Ok(Matched::Nearest(i)) => v[i].msg,
                    Ok(Matched::Between(a, b, w)) => {
                        interpolated = true;
                        v[a].msg.lerp_slerp(&v[b].msg, w)
                    }
                    Err(gap) => {
                        return Err(match gap {
                            Some(g) => format!(
                                "no transform {p} → {cur} within the tolerance (nearest {g:.1} ms away)"
                            ),
                            None => format!("no transform {p} → {cur}"),
                        })
                    }
                };
                (p.clone(), edge)
            } else {
                return Err(format!(
                    "the TF tree has no parent of frame `{cur}` on the way from `{frame}` to `{world}`"
                ));
            };
            pose = edge * pose;
            cur = parent;
        }
        Err(format!(
            "TF chain from `{frame}` to `{world}` is longer than 64 frames (a loop?)"
        ))
    }
}

/// Reads the bag at `path` (a `.mcap` file or a rosbag2 directory) and matches its depth
/// images to the arm's state (module docs); `model` gives FK, joint names and the world frame.
pub fn read_session(path: &Path, model: &RobotModel, opts: &ImportOptions) -> Result<Session> {
    if !(opts.tolerance_s.is_finite() && opts.tolerance_s >= 0.0) {
        return Err(Error::invalid(
            "tolerance",
            format!("{} s must be ≥ 0", opts.tolerance_s),
        ));
    }
    let paths = bag_files(path)?;
    let files: Vec<McapFile> = paths.iter().map(read_mcap).collect::<Result<_>>()?;
    let bag_err = |msg: String| Error::parse(path, msg);
    let mut report = ImportReport {
        files: paths.iter().map(|p| p.display().to_string()).collect(),
        tolerance_ms: opts.tolerance_s * 1e3,
        truncated: files.iter().any(|f| f.truncated),
        ..ImportReport::default()
    };
    for f in &files {
        for (k, n) in &f.chunks {
            *report.chunks.entry(k.clone()).or_default() += n;
        }
        if !f.profile.is_empty() && f.profile != "ros2" {
            report
                .warnings
                .push(format!("MCAP profile is `{}`, not ros2", f.profile));
        }
        for c in f.channels.values() {
            if c.message_encoding != "cdr" && !f.schema_name(c).is_empty() {
                report.warnings.push(format!(
                    "topic {} uses message encoding `{}`; only cdr is read",
                    c.topic, c.message_encoding
                ));
            }
        }
    }
    if report.truncated {
        report.warnings.push(
            "the bag ends without an MCAP footer (interrupted recording?); read up to its last complete record".into(),
        );
    }

    // Topics.
    let depth_topic = pick_topic(
        &files,
        ros_msgs::IMAGE,
        &opts.depth_topic,
        |all| {
            let d: Vec<_> = all.iter().filter(|t| t.contains("depth")).collect();
            (d.len() == 1).then(|| d[0].clone())
        },
        "--depth-topic",
    )?
    .ok_or_else(|| {
        let all = topics_of(&files, ros_msgs::IMAGE);
        bag_err(if all.is_empty() {
            "no sensor_msgs/msg/Image topic in the bag".into()
        } else {
            format!("several image topics {all:?}: choose one with --depth-topic")
        })
    })?;
    let depth_ns = depth_topic.rsplit_once('/').map(|x| x.0).unwrap_or("");
    let info_topic = pick_topic(
        &files,
        ros_msgs::CAMERA_INFO,
        &opts.info_topic,
        |all| {
            let near: Vec<_> = all
                .iter()
                .filter(|t| t.rsplit_once('/').map(|x| x.0).unwrap_or("") == depth_ns)
                .collect();
            (near.len() == 1).then(|| near[0].clone())
        },
        "--info-topic",
    )?
    .ok_or_else(|| {
        bag_err(format!(
            "no sensor_msgs/msg/CameraInfo topic for {depth_topic} (CameraInfo topics: {:?}): choose one with --info-topic",
            topics_of(&files, ros_msgs::CAMERA_INFO)
        ))
    })?;
    let joints_topic = pick_topic(
        &files,
        ros_msgs::JOINT_STATE,
        &opts.joints_topic,
        |all| all.iter().find(|t| *t == "/joint_states").cloned(),
        "--joints-topic",
    )?;
    if joints_topic.is_none() && topics_of(&files, ros_msgs::JOINT_STATE).len() > 1 {
        return Err(Error::invalid(
            "--joints-topic",
            format!(
                "several JointState topics {:?}: choose one",
                topics_of(&files, ros_msgs::JOINT_STATE)
            ),
        ));
    }
    let tf_topics = topics_of(&files, ros_msgs::TF_MESSAGE);
    report.depth_topic = depth_topic.clone();
    report.info_topic = info_topic.clone();
    report.joints_topic = joints_topic.clone();
    report.tf_topics = tf_topics.clone();

    // Camera info → intrinsics.
    let mut info: Option<CameraInfo> = None;
    for (_, data) in messages(&files, &info_topic) {
        let ci = CameraInfo::decode(data)
            .map_err(|m| bag_err(format!("{info_topic}: bad CameraInfo: {m}")))?;
        match &info {
            None => info = Some(ci),
            Some(first)
                if first.k != ci.k || first.width != ci.width || first.height != ci.height =>
            {
                report.warnings.push(format!(
                    "{info_topic}: the calibration changes during the bag; the first one is used"
                ));
                break;
            }
            _ => {}
        }
    }
    let info = info.ok_or_else(|| bag_err(format!("{info_topic}: no messages")))?;
    let intrinsics = Intrinsics {
        width: info.width,
        height: info.height,
        fx: info.k[0] as f32,
        fy: info.k[4] as f32,
        cx: info.k[2] as f32,
        cy: info.k[5] as f32,
    };
    intrinsics
        .validate()
        .map_err(|m| bag_err(format!("{info_topic}: camera matrix K: {m}")))?;
    if info.binning_x > 1 || info.binning_y > 1 {
        return Err(bag_err(format!(
            "{info_topic}: binning {}×{} is not supported",
            info.binning_x, info.binning_y
        )));
    }
    if info.d.iter().any(|&d| d != 0.0) {
        report.warnings.push(format!(
            "{info_topic}: distortion ({}) is ignored; the depth images are taken as rectified",
            info.distortion_model
        ));
    }

    // Joint states, reordered to the model's arm joints.
    let names = model.arm_joint_names();
    let mut states: Vec<Stamped<[f32; DOF]>> = vec![];
    if let Some(topic) = &joints_topic {
        for (log, data) in messages(&files, topic) {
            let Ok(js) = JointStateMsg::decode(data) else {
                report.joint_states_skipped += 1;
                continue;
            };
            let idx: Option<Vec<usize>> = names
                .iter()
                .map(|n| js.name.iter().position(|m| m == n))
                .collect();
            let q = idx.and_then(|idx| {
                let q: Option<Vec<f32>> = idx
                    .iter()
                    .map(|&i| {
                        js.position
                            .get(i)
                            .map(|&p| p as f32)
                            .filter(|p| p.is_finite())
                    })
                    .collect();
                q.map(|q| std::array::from_fn(|i| q[i]))
            });
            match q {
                Some(q) => states.push(Stamped {
                    t_ns: stamp(js.header.stamp_ns, log),
                    msg: q,
                }),
                None => report.joint_states_skipped += 1,
            }
        }
        sort_stamped(&mut states, topic, &mut report);
        report.joint_states = states.len();
        if states.is_empty() {
            report.warnings.push(format!(
                "{topic}: no message names every arm joint {names:?}"
            ));
        }
    }

    // TF.
    let mut tf = TfBuffer::default();
    for topic in &tf_topics {
        let is_static = topic.ends_with("tf_static");
        for (log, data) in messages(&files, topic) {
            let ts = ros_msgs::decode_tf(data)
                .map_err(|m| bag_err(format!("{topic}: bad TFMessage: {m}")))?;
            for t in &ts {
                tf.add(t, stamp(t.header.stamp_ns, log), is_static)
                    .map_err(|m| bag_err(format!("{topic}: {m}")))?;
                report.transforms += 1;
            }
        }
    }
    tf.sort(&mut report);

    // Depth images.
    let mut images: Vec<Stamped<Image>> = vec![];
    let mut undecodable = 0;
    for (log, data) in messages(&files, &depth_topic) {
        match Image::decode(data) {
            Ok(im) => images.push(Stamped {
                t_ns: stamp(im.header.stamp_ns, log),
                msg: im,
            }),
            Err(_) => undecodable += 1,
        }
    }
    if undecodable > 0 {
        report.warnings.push(format!(
            "{depth_topic}: {undecodable} messages could not be decoded"
        ));
    }
    sort_stamped(&mut images, &depth_topic, &mut report);
    report.images = images.len() + undecodable;

    let source = match opts.pose_source {
        PoseSource::Auto if !states.is_empty() => PoseSource::Joints,
        PoseSource::Auto => PoseSource::Tf,
        s => s,
    };
    report.pose_source = if source == PoseSource::Joints {
        "joints"
    } else {
        "tf"
    }
    .into();
    report.matching = match opts.matching {
        MatchMode::Interpolate => "interpolate",
        MatchMode::Nearest => "nearest",
    }
    .into();
    if source == PoseSource::Joints && states.is_empty() {
        return Err(bag_err(format!(
            "no usable joint states (topic {:?}) to compute camera poses from",
            joints_topic
        )));
    }
    let t_hand_cam = opts.t_hand_cam.unwrap_or(model.t_hand_cam());
    let world = opts
        .world_frame
        .clone()
        .unwrap_or_else(|| model.root_link().to_string());
    let tol_ns = (opts.tolerance_s * 1e9).round() as i64;

    let mut frames = vec![];
    let mut offsets = vec![];
    let mut last_t = None;
    for (index, s) in images.iter().enumerate() {
        let t = s.t_ns;
        let drop = |reason: String| Dropped {
            index,
            stamp: secs(t),
            reason,
        };
        if last_t == Some(t) {
            report.rejected.push(drop(
                "duplicate: an earlier image has the same stamp".into(),
            ));
            continue;
        }
        last_t = Some(t);
        let im = &s.msg;
        if (im.width, im.height) != (intrinsics.width, intrinsics.height) {
            report.rejected.push(drop(format!(
                "image is {}×{}, the camera info says {}×{}",
                im.width, im.height, intrinsics.width, intrinsics.height
            )));
            continue;
        }
        let mut depth = match im.depth_m() {
            Ok(d) => d,
            Err(m) => {
                report.rejected.push(drop(m));
                continue;
            }
        };
        for z in &mut depth {
            if *z > 65.0 {
                *z = 0.0;
            }
        }
        if !states.is_empty() {
            let (b, a) = bracket(&states, t);
            let g = [b, a]
                .into_iter()
                .flatten()
                .map(|i| states[i].t_ns - t)
                .min_by_key(|d| d.abs());
            offsets.extend(g.map(|d| d as f64 * 1e-6));
        }
        let joints: Option<([f32; DOF], Matched)> = if states.is_empty() {
            None
        } else {
            match match_time(&states, t, tol_ns, opts.matching) {
                Ok(m) => Some((
                    match m {
                        Matched::Nearest(i) => states[i].msg,
                        Matched::Between(a, b, w) => std::array::from_fn(|k| {
                            let (qa, qb) = (states[a].msg[k] as f64, states[b].msg[k] as f64);
                            (qa + (qb - qa) * w) as f32
                        }),
                    },
                    m,
                )),
                Err(gap) if source == PoseSource::Joints => {
                    report.unmatched.push(drop(match gap {
                        Some(g) => format!(
                            "no joint state within {:.1} ms (nearest {g:.1} ms away)",
                            opts.tolerance_s * 1e3
                        ),
                        None => "no joint state".into(),
                    }));
                    continue;
                }
                Err(_) => None,
            }
        };
        let (t_world_cam, interpolated) = if source == PoseSource::Joints {
            let (q, m) = joints.expect("matched above");
            let pose = model.hand_pose(&q)? * t_hand_cam;
            (pose, matches!(m, Matched::Between(..)))
        } else {
            let frame = opts
                .camera_frame
                .clone()
                .unwrap_or_else(|| im.header.frame_id.trim_start_matches('/').to_string());
            match tf.lookup(&world, &frame, t, tol_ns, opts.matching) {
                Ok((pose, interp)) => (pose.cast::<f32>(), interp),
                Err(m) => {
                    report.unmatched.push(drop(m));
                    continue;
                }
            }
        };
        if interpolated {
            report.interpolated += 1;
        } else {
            report.nearest += 1;
        }
        frames.push(DepthFrame {
            intrinsics,
            depth,
            t_world_cam,
            timestamp: secs(t),
            joints: joints.map(|(q, _)| q.to_vec()).unwrap_or_default(),
        });
    }
    if !offsets.is_empty() {
        offsets.sort_by(f64::total_cmp);
        let med = offsets[offsets.len() / 2];
        report.median_offset_ms = Some(med);
        if med.abs() > opts.tolerance_s * 1e3 {
            report.warnings.push(format!(
                "the joint states are typically {med:.1} ms away from the images, more than the tolerance: do the camera and the arm share a clock?"
            ));
        }
    }
    report.frames = frames.len();
    Ok(Session {
        intrinsics,
        frames,
        report,
    })
}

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
    if out.join(crate::camera::capture_io::CAMERA_JSON).exists() && !overwrite {
        return Err(Error::invalid(
            "--out",
            format!(
                "{} already holds a capture (camera.json); pass --overwrite to replace it",
                out.display()
            ),
        ));
    }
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
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "captures".into());
    let tmp = out.with_file_name(format!(".{name}.partial{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let mut w = CaptureWriter::new(&tmp, &session.intrinsics)?;
    for f in &session.frames {
        w.push(f)?;
    }
    let json = serde_json::to_string_pretty(&session.report).expect("report serialises");
    crate::error::write_atomic(&tmp.join(REPORT_JSON), json.as_bytes())?;
    if out.exists() {
        std::fs::remove_dir_all(out).map_err(|e| Error::io(out, e))?;
    }
    std::fs::rename(&tmp, out).map_err(|e| Error::io(out, e))?;
    Ok(session.report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(ts: &[i64]) -> Vec<Stamped<()>> {
        ts.iter().map(|&t_ns| Stamped { t_ns, msg: () }).collect()
    }

    #[test]
    fn matching_interpolates_falls_back_to_nearest_and_reports_gaps() {
        let v = series(&[0, 100, 200, 1000]);
        let i = MatchMode::Interpolate;
        assert_eq!(match_time(&v, 150, 60, i), Ok(Matched::Between(1, 2, 0.5)));
        assert_eq!(match_time(&v, 100, 0, i), Ok(Matched::Nearest(1)));
        // Only one neighbour within the tolerance: the nearest.
        assert_eq!(match_time(&v, 230, 40, i), Ok(Matched::Nearest(2)));
        assert_eq!(
            match_time(&v, 150, 60, MatchMode::Nearest),
            Ok(Matched::Nearest(1))
        );
        assert_eq!(match_time(&v, 600, 100, i), Err(Some(400.0 * 1e-6)));
        assert_eq!(match_time(&v, -50, 40, i), Err(Some(50.0 * 1e-6)));
        assert_eq!(match_time(&series(&[]), 5, 40, i), Err(None));
    }
}
