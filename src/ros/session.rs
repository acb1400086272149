//! Reading a recorded session: the bag's files and topics, the camera info, joint states, TF
//! and depth images, and every depth image matched to the arm's state (the rules are in the
//! docs of [`super::bag`]).

use super::bag::{Dropped, ImportOptions, ImportReport, MatchMode, PoseSource};
#[cfg(test)]
use super::mcap::read_mcap;
use super::mcap::McapFile;
use super::msgs::{self as ros_msgs, CameraInfo, Image, JointStateMsg};
use super::rosbag2::read_bag;
use super::tf_buffer::{is_static_topic, TfBuffer};
use super::time_match::{
    match_joints, nearest_offset_ms, secs, sort_stamped, stamp, Matched, Stamped,
};
use crate::camera::{DepthFrame, Intrinsics};
use crate::error::{Error, Result};
use crate::math::Iso3;
use crate::robot::{ArmQ, RobotModel};
use std::path::{Path, PathBuf};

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

/// An error in the bag at `path`.
fn bag_err(path: &Path, msg: String) -> Error {
    Error::parse(path, msg)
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

/// Sorts a series by stamp, counting in the report the messages of `topic` stored out of time
/// order.
fn sort_by_stamp<T>(v: &mut [Stamped<T>], topic: &str, report: &mut ImportReport) {
    let back = sort_stamped(v);
    if back > 0 {
        report.out_of_order.insert(topic.to_string(), back);
    }
}

/// The topics an import reads.
struct Topics {
    depth: String,
    info: String,
    joints: Option<String>,
    tf: Vec<String>,
}

/// Reads the bag at `path` (a `.mcap` or `.db3` file or a rosbag2 directory, see
/// [`super::rosbag2`]) and matches its depth images to the arm's state (the rules are in the
/// docs of [`super::bag`]); `model` gives FK, joint names and the world frame.
pub fn read_session(path: &Path, model: &RobotModel, opts: &ImportOptions) -> Result<Session> {
    if !(opts.tolerance_s.is_finite() && opts.tolerance_s >= 0.0) {
        return Err(Error::invalid(
            "tolerance",
            format!("{} s must be ≥ 0", opts.tolerance_s),
        ));
    }
    let bag = read_bag(path)?;
    let mut s = session_of(path, &bag.paths, &bag.files, model, opts)?;
    s.report.storage = bag.storage;
    s.report.compression = bag.compression;
    Ok(s)
}

/// [`read_session`] over the bag's files `files` (read from `paths`).
fn session_of(
    path: &Path,
    paths: &[PathBuf],
    files: &[McapFile],
    model: &RobotModel,
    opts: &ImportOptions,
) -> Result<Session> {
    let mut report = files_report(paths, files, opts);
    let topics = pick_topics(path, files, opts)?;
    report.depth_topic = topics.depth.clone();
    report.info_topic = topics.info.clone();
    report.joints_topic = topics.joints.clone();
    report.tf_topics = topics.tf.clone();

    let intrinsics = read_intrinsics(path, files, &topics.info, &mut report)?;
    let (states, unusable) = read_joint_states(files, topics.joints.as_deref(), model, &mut report);
    let tf = read_tf(path, files, &topics.tf, &mut report)?;
    let images = read_images(files, &topics.depth, &mut report);
    let have_states = !states.is_empty();
    let source = choose_pose_source(path, opts, have_states, unusable.as_deref(), &mut report)?;

    let matcher = Matcher::new(model, opts, intrinsics, &states, &tf, source);
    let frames = matcher.match_images(&images, &mut report)?;
    report.frames = frames.len();
    if frames.is_empty() && report.joint_states_skipped > 0 && unusable.is_some() {
        // The joint states were there but unusable: say so, not only what the TF fallback lacked.
        return Err(bag_err(
            path,
            format!(
                "{}; the camera poses fell back to TF, which posed no image either (first: {})",
                unusable.as_deref().unwrap_or_default(),
                report
                    .unmatched
                    .first()
                    .map_or("no image", |d| d.reason.as_str())
            ),
        ));
    }
    Ok(Session {
        intrinsics,
        frames,
        report,
    })
}

/// A report of the bag's files: their names, chunks and truncation, and warnings about their
/// profile and message encodings.
fn files_report(paths: &[PathBuf], files: &[McapFile], opts: &ImportOptions) -> ImportReport {
    let mut report = ImportReport {
        files: paths.iter().map(|p| p.display().to_string()).collect(),
        tolerance_ms: opts.tolerance_s * 1e3,
        truncated: files.iter().any(|f| f.truncated),
        ..ImportReport::default()
    };
    for f in files {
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
    report
}

/// The depth, camera info, joint state and TF topics: those asked for, else found by type and
/// name.
fn pick_topics(path: &Path, files: &[McapFile], opts: &ImportOptions) -> Result<Topics> {
    let depth = pick_topic(
        files,
        ros_msgs::IMAGE,
        &opts.depth_topic,
        |all| {
            let d: Vec<_> = all.iter().filter(|t| t.contains("depth")).collect();
            (d.len() == 1).then(|| d[0].clone())
        },
        "--depth-topic",
    )?
    .ok_or_else(|| {
        let all = topics_of(files, ros_msgs::IMAGE);
        bag_err(
            path,
            if all.is_empty() {
                "no sensor_msgs/msg/Image topic in the bag".into()
            } else {
                format!("several image topics {all:?}: choose one with --depth-topic")
            },
        )
    })?;
    let depth_ns = depth.rsplit_once('/').map(|x| x.0).unwrap_or("");
    let info = pick_topic(
        files,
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
        bag_err(path, format!(
            "no sensor_msgs/msg/CameraInfo topic for {depth} (CameraInfo topics: {:?}): choose one with --info-topic",
            topics_of(files, ros_msgs::CAMERA_INFO)
        ))
    })?;
    let joints = pick_topic(
        files,
        ros_msgs::JOINT_STATE,
        &opts.joints_topic,
        |all| all.iter().find(|t| *t == "/joint_states").cloned(),
        "--joints-topic",
    )?;
    if joints.is_none() && topics_of(files, ros_msgs::JOINT_STATE).len() > 1 {
        return Err(Error::invalid(
            "--joints-topic",
            format!(
                "several JointState topics {:?}: choose one",
                topics_of(files, ros_msgs::JOINT_STATE)
            ),
        ));
    }
    Ok(Topics {
        depth,
        info,
        joints,
        tf: topics_of(files, ros_msgs::TF_MESSAGE),
    })
}

/// The intrinsics of the camera info on `info_topic` (its first calibration).
fn read_intrinsics(
    path: &Path,
    files: &[McapFile],
    info_topic: &str,
    report: &mut ImportReport,
) -> Result<Intrinsics> {
    let mut info: Option<CameraInfo> = None;
    for (_, data) in messages(files, info_topic) {
        let ci = CameraInfo::decode(data)
            .map_err(|m| bag_err(path, format!("{info_topic}: bad CameraInfo: {m}")))?;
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
    let info = info.ok_or_else(|| bag_err(path, format!("{info_topic}: no messages")))?;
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
        .map_err(|m| bag_err(path, format!("{info_topic}: camera matrix K: {m}")))?;
    if info.binning_x > 1 || info.binning_y > 1 {
        return Err(bag_err(
            path,
            format!(
                "{info_topic}: binning {}×{} is not supported",
                info.binning_x, info.binning_y
            ),
        ));
    }
    if info.d.iter().any(|&d| d != 0.0) {
        report.warnings.push(format!(
            "{info_topic}: distortion ({}) is ignored; the depth images are taken as rectified",
            info.distortion_model
        ));
    }
    Ok(intrinsics)
}

/// The arm's joint positions in a joint state, in the model's order, or why it has none (an
/// arm joint it does not name, or one without a finite position).
fn arm_positions(js: &JointStateMsg, names: &[String]) -> std::result::Result<ArmQ, String> {
    let mut q = ArmQ::zeros(names.len());
    for (k, n) in names.iter().enumerate() {
        let i = js
            .name
            .iter()
            .position(|m| m == n)
            .ok_or_else(|| format!("it names {:?}, not the arm joint `{n}`", js.name))?;
        let p = *js.position.get(i).ok_or_else(|| {
            format!(
                "{} positions for {} names: none for `{n}`",
                js.position.len(),
                js.name.len()
            )
        })?;
        if !p.is_finite() {
            return Err(format!("the position of `{n}` is {p}"));
        }
        q[k] = p as f32;
    }
    Ok(q)
}

/// The joint states on `topic` (none without a topic), sorted by stamp, with the arm's joints in
/// the model's order; with none, what was wrong with them.
fn read_joint_states(
    files: &[McapFile],
    topic: Option<&str>,
    model: &RobotModel,
    report: &mut ImportReport,
) -> (Vec<Stamped<ArmQ>>, Option<String>) {
    let Some(topic) = topic else {
        return (vec![], None);
    };
    let names = model.arm_joint_names();
    let mut states: Vec<Stamped<ArmQ>> = vec![];
    let mut first_skip = None;
    for (log, data) in messages(files, topic) {
        let q = JointStateMsg::decode(data)
            .map_err(|e| format!("undecodable: {e}"))
            .and_then(|js| Ok((arm_positions(&js, &names)?, js.header.stamp_ns())));
        match q {
            Ok((q, t)) => states.push(Stamped {
                t_ns: stamp(t, log),
                msg: q,
            }),
            Err(why) => {
                report.joint_states_skipped += 1;
                first_skip.get_or_insert(why);
            }
        }
    }
    sort_by_stamp(&mut states, topic, report);
    report.joint_states = states.len();
    let unusable = states.is_empty().then(|| match first_skip {
        Some(why) => format!(
            "{topic}: none of its {} joint states is usable (first: {why})",
            report.joint_states_skipped
        ),
        None => format!("{topic}: no message names every arm joint {names:?}"),
    });
    report.warnings.extend(unusable.clone());
    (states, unusable)
}

/// The TF buffer of the transforms on `tf_topics`.
fn read_tf(
    path: &Path,
    files: &[McapFile],
    tf_topics: &[String],
    report: &mut ImportReport,
) -> Result<TfBuffer> {
    let mut tf = TfBuffer::default();
    for topic in tf_topics {
        let is_static = is_static_topic(topic);
        for (log, data) in messages(files, topic) {
            report.transforms += tf
                .add_message(data, log, is_static)
                .map_err(|m| bag_err(path, format!("{topic}: {m}")))?;
        }
    }
    for (child, back) in tf.sort() {
        report.out_of_order.insert(format!("tf {child}"), back);
    }
    Ok(tf)
}

/// The depth images on `depth_topic`, sorted by stamp (undecodable ones counted and warned of).
fn read_images(
    files: &[McapFile],
    depth_topic: &str,
    report: &mut ImportReport,
) -> Vec<Stamped<Image>> {
    let mut images: Vec<Stamped<Image>> = vec![];
    let mut undecodable = 0;
    for (log, data) in messages(files, depth_topic) {
        match Image::decode(data) {
            Ok(im) => images.push(Stamped {
                t_ns: stamp(im.header.stamp_ns(), log),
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
    sort_by_stamp(&mut images, depth_topic, report);
    report.images = images.len() + undecodable;
    images
}

/// Where the camera poses come from (auto: joint states if there are any), written in the
/// report with the matching mode; fails for joint states when there are none.
fn choose_pose_source(
    path: &Path,
    opts: &ImportOptions,
    have_states: bool,
    unusable: Option<&str>,
    report: &mut ImportReport,
) -> Result<PoseSource> {
    let source = match opts.pose_source {
        PoseSource::Auto if have_states => PoseSource::Joints,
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
    if source == PoseSource::Joints && !have_states {
        return Err(bag_err(
            path,
            format!(
                "no usable joint states to compute camera poses from ({})",
                unusable.unwrap_or("no joint state topic")
            ),
        ));
    }
    Ok(source)
}

/// The depth in metres of an image the size of the camera info's (beyond 65 m: no return), or
/// why it cannot be used.
fn usable_depth(im: &Image, intrinsics: &Intrinsics) -> std::result::Result<Vec<f32>, String> {
    if (im.width, im.height) != (intrinsics.width, intrinsics.height) {
        return Err(format!(
            "image is {}×{}, the camera info says {}×{}",
            im.width, im.height, intrinsics.width, intrinsics.height
        ));
    }
    let mut depth = im.depth_m()?;
    for z in &mut depth {
        if *z > 65.0 {
            *z = 0.0;
        }
    }
    Ok(depth)
}

/// Records the median offset of the joint states from the images, warning when it is larger
/// than the tolerance.
fn note_median_offset(mut offsets_ms: Vec<f64>, tolerance_s: f64, report: &mut ImportReport) {
    if offsets_ms.is_empty() {
        return;
    }
    offsets_ms.sort_by(f64::total_cmp);
    let med = offsets_ms[offsets_ms.len() / 2];
    report.median_offset_ms = Some(med);
    if med.abs() > tolerance_s * 1e3 {
        report.warnings.push(format!(
            "the joint states are typically {med:.1} ms away from the images, more than the tolerance: do the camera and the arm share a clock?"
        ));
    }
}

/// What the depth images are matched against, and how.
struct Matcher<'a> {
    model: &'a RobotModel,
    opts: &'a ImportOptions,
    intrinsics: Intrinsics,
    states: &'a [Stamped<ArmQ>],
    tf: &'a TfBuffer,
    source: PoseSource,
    t_hand_cam: Iso3,
    world: String,
    tol_ns: i64,
}

/// The camera pose found for an image.
struct Posed {
    t_world_cam: Iso3,
    joints: Option<ArmQ>,
    interpolated: bool,
}

impl<'a> Matcher<'a> {
    /// A matcher for `opts`, the hand-eye and world frame defaulting to the model's.
    fn new(
        model: &'a RobotModel,
        opts: &'a ImportOptions,
        intrinsics: Intrinsics,
        states: &'a [Stamped<ArmQ>],
        tf: &'a TfBuffer,
        source: PoseSource,
    ) -> Self {
        Matcher {
            model,
            opts,
            intrinsics,
            states,
            tf,
            source,
            t_hand_cam: opts.t_hand_cam.unwrap_or(model.t_hand_cam()),
            world: opts
                .world_frame
                .clone()
                .unwrap_or_else(|| model.root_link().to_string()),
            tol_ns: (opts.tolerance_s * 1e9).round() as i64,
        }
    }

    /// The frames of the images (sorted by stamp) that could be matched; the others go into the
    /// report, rejected or unmatched.
    fn match_images(
        &self,
        images: &[Stamped<Image>],
        report: &mut ImportReport,
    ) -> Result<Vec<DepthFrame>> {
        let mut frames = vec![];
        let mut offsets_ms = vec![];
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
            let depth = match usable_depth(&s.msg, &self.intrinsics) {
                Ok(d) => d,
                Err(m) => {
                    report.rejected.push(drop(m));
                    continue;
                }
            };
            offsets_ms.extend(nearest_offset_ms(self.states, t));
            let posed = match self.pose(&s.msg, t)? {
                Ok(p) => p,
                Err(m) => {
                    report.unmatched.push(drop(m));
                    continue;
                }
            };
            if posed.interpolated {
                report.interpolated += 1;
            } else {
                report.nearest += 1;
            }
            frames.push(DepthFrame {
                intrinsics: self.intrinsics,
                depth,
                t_world_cam: posed.t_world_cam,
                timestamp: secs(t),
                joints: posed.joints.map(|q| q.to_vec()).unwrap_or_default(),
            });
        }
        note_median_offset(offsets_ms, self.opts.tolerance_s, report);
        Ok(frames)
    }

    /// The camera pose of image `im` at `t`, or why it is unmatched.
    fn pose(&self, im: &Image, t: i64) -> Result<std::result::Result<Posed, String>> {
        let joints = if self.states.is_empty() {
            None
        } else {
            match match_joints(self.states, t, self.tol_ns, self.opts.matching) {
                Ok(m) => Some(m),
                Err(gap) if self.source == PoseSource::Joints => {
                    return Ok(Err(match gap {
                        Some(g) => format!(
                            "no joint state within {:.1} ms (nearest {g:.1} ms away)",
                            self.opts.tolerance_s * 1e3
                        ),
                        None => "no joint state".into(),
                    }));
                }
                Err(_) => None,
            }
        };
        if self.source == PoseSource::Joints {
            let (q, m) = joints.expect("matched above");
            return Ok(Ok(Posed {
                t_world_cam: self.model.hand_pose(&q)? * self.t_hand_cam,
                joints: Some(q),
                interpolated: matches!(m, Matched::Between(..)),
            }));
        }
        let frame = self
            .opts
            .camera_frame
            .clone()
            .unwrap_or_else(|| im.header.frame_id.trim_start_matches('/').to_string());
        Ok(self
            .tf
            .lookup(&self.world, &frame, t, self.tol_ns, self.opts.matching)
            .map(|(pose, interpolated)| Posed {
                t_world_cam: pose.cast::<f32>(),
                joints: joints.map(|(q, _)| q),
                interpolated,
            }))
    }
}

#[cfg(test)]
#[path = "session_tests.rs"]
mod tests;
