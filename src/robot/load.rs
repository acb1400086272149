//! Loading a URDF into a [`RobotModel`], with errors that name the file and what is wrong.

use std::collections::HashMap;
use std::path::Path;

use super::chain::{to64, Chain};
use super::convert::{joint, link};
use super::mesh_link::{folder_of, MeshResolver};
use super::model::*;
use super::spec::{CameraMount, ModelSpec, STATED_TOLERANCE};
use crate::error::{Error, Result};
use crate::math::Iso3;

/// The default arm's URDF, embedded so the binary works anywhere.
pub const DEFAULT_URDF: &str = include_str!("../../robots/ssgrasp_arm.urdf");

/// Where the embedded default URDF came from (used in error messages).
pub const DEFAULT_URDF_SOURCE: &str = "robots/ssgrasp_arm.urdf (embedded)";

/// Largest URDF file read (bytes).
const MAX_URDF_BYTES: u64 = 16 << 20;

impl RobotModel {
    /// Loads and validates a URDF file built like the default arm (its link and joint names),
    /// whose gripper must match `GripperGeometry::default()`.
    pub fn load(path: impl AsRef<Path>) -> Result<RobotModel> {
        let model = Self::load_with(path, &ModelSpec::default(), None)?;
        // Without a [model] table the planner's defaults stand for this arm: its gripper must be
        // the default one.
        model.check_gripper(&crate::robot::GripperGeometry::default())?;
        Ok(model)
    }

    /// Loads and validates a URDF file with the names, mesh search paths and stated gripper of
    /// `spec`, its camera at `mount` when given (else the spec's camera link).
    pub fn load_with(
        path: impl AsRef<Path>,
        spec: &ModelSpec,
        mount: Option<&CameraMount>,
    ) -> Result<RobotModel> {
        let path = path.as_ref();
        let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
        if meta.len() > MAX_URDF_BYTES {
            return Err(Error::parse(
                path,
                format!(
                    "{} bytes: larger than the {MAX_URDF_BYTES}-byte limit for a URDF",
                    meta.len()
                ),
            ));
        }
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let meshes = MeshResolver {
            urdf_dir: folder_of(path),
            package_paths: spec.package_paths.clone(),
            ..MeshResolver::default()
        };
        Self::parse(&text, &path.display().to_string(), spec, &meshes, mount)
    }

    /// The default arm (`robots/ssgrasp_arm.urdf`, embedded in the binary); parsed once per
    /// process, then cloned.
    pub fn default_arm() -> RobotModel {
        static MODEL: std::sync::OnceLock<RobotModel> = std::sync::OnceLock::new();
        MODEL
            .get_or_init(|| {
                Self::from_urdf_str(DEFAULT_URDF, DEFAULT_URDF_SOURCE)
                    .expect("the embedded URDF is valid (tested)")
            })
            .clone()
    }

    /// Parses and validates URDF text with the default arm's names; `source` names it in error
    /// messages, meshes are looked up from the working directory.
    pub fn from_urdf_str(text: &str, source: &str) -> Result<RobotModel> {
        Self::parse(
            text,
            source,
            &ModelSpec::default(),
            &MeshResolver::default(),
            None,
        )
    }

    /// Parses and validates URDF text: `source` names it in errors, `meshes` finds its meshes.
    pub fn parse(
        text: &str,
        source: &str,
        spec: &ModelSpec,
        meshes: &MeshResolver,
        mount: Option<&CameraMount>,
    ) -> Result<RobotModel> {
        let err = |msg: String| Error::parse(source, msg);
        match root_element(text) {
            Some("robot") => {}
            Some(other) => {
                return Err(err(format!(
                    "the root element is <{other}>, not <robot>: not a URDF"
                )))
            }
            None => return Err(err("no XML element: not a URDF".into())),
        }
        let urdf =
            urdf_rs::read_from_string(text).map_err(|e| err(format!("URDF parse error: {e}")))?;
        build(urdf, source, spec, meshes, mount).map_err(err)
    }
}

/// The name of the first element of XML `text` (after the declaration, comments, doctype).
fn root_element(text: &str) -> Option<&str> {
    let mut t = text.trim_start_matches('\u{feff}');
    loop {
        t = t.trim_start();
        let end = if t.starts_with("<?") {
            t.find("?>")? + 2
        } else if t.starts_with("<!--") {
            t.find("-->")? + 3
        } else if t.starts_with("<!") {
            t.find('>')? + 1
        } else {
            break;
        };
        t = &t[end..];
    }
    let name = t.strip_prefix('<')?;
    let len = name
        .find(|c: char| c.is_whitespace() || c == '>' || c == '/')
        .unwrap_or(name.len());
    (len > 0).then(|| &name[..len])
}

/// Builds and validates the model from parsed URDF.
fn build(
    urdf: urdf_rs::Robot,
    source: &str,
    spec: &ModelSpec,
    meshes: &MeshResolver,
    mount: Option<&CameraMount>,
) -> std::result::Result<RobotModel, String> {
    let materials: HashMap<String, [f32; 4]> = urdf
        .materials
        .iter()
        .filter_map(|m| {
            m.color
                .as_ref()
                .map(|c| (m.name.clone(), c.rgba.map(|x| x as f32)))
        })
        .collect();
    let joints = urdf
        .joints
        .iter()
        .map(joint)
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let mut raw_links = urdf
        .links
        .iter()
        .map(|l| link(l, &materials, meshes))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    if raw_links.is_empty() {
        return Err("the URDF has no links".into());
    }

    // Names are unique; every joint connects two known links; every link has at most one parent.
    let mut link_idx: HashMap<String, usize> = HashMap::new();
    for (i, l) in raw_links.iter().enumerate() {
        if link_idx.insert(l.name.clone(), i).is_some() {
            return Err(format!("link `{}` is defined twice", l.name));
        }
    }
    let mut joint_names: HashMap<&str, usize> = HashMap::new();
    let mut parent_of: Vec<Option<usize>> = vec![None; raw_links.len()];
    for (ji, j) in joints.iter().enumerate() {
        if joint_names.insert(j.name.as_str(), ji).is_some() {
            return Err(format!("joint `{}` is defined twice", j.name));
        }
        for (role, l) in [("parent", &j.parent), ("child", &j.child)] {
            if !link_idx.contains_key(l.as_str()) {
                return Err(format!(
                    "joint `{}`: {role} link `{l}` does not exist",
                    j.name
                ));
            }
        }
        let c = link_idx[j.child.as_str()];
        if let Some(other) = parent_of[c] {
            return Err(format!(
                "link `{}` is the child of both `{}` and `{}`",
                j.child, joints[other].name, j.name
            ));
        }
        parent_of[c] = Some(ji);
    }
    let roots: Vec<String> = raw_links
        .iter()
        .zip(&parent_of)
        .filter(|(_, p)| p.is_none())
        .map(|(l, _)| l.name.clone())
        .collect();
    if roots.len() != 1 {
        return Err(format!(
            "expected one root link, found {}: {} (a joint is missing or a link is disconnected)",
            roots.len(),
            roots
                .iter()
                .map(|r| format!("`{r}`"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }

    if let Some(base) = &spec.base_link {
        if !link_idx.contains_key(base.as_str()) {
            return Err(format!(
                "model.base_link `{base}` is not a link of the URDF"
            ));
        }
        if *base != roots[0] {
            return Err(format!(
                "model.base_link `{base}` is not the URDF's root link `{}` (links above the base are not supported)",
                roots[0]
            ));
        }
    }

    // Links in breadth-first order from the root (parents first); catches cycles.
    let root = link_idx[&roots[0]];
    let mut order = vec![root];
    let mut k = 0;
    while k < order.len() {
        let name = raw_links[order[k]].name.clone();
        for j in joints.iter().filter(|j| j.parent == name) {
            order.push(link_idx[j.child.as_str()]);
        }
        k += 1;
    }
    if order.len() != raw_links.len() {
        let cut: Vec<String> = (0..raw_links.len())
            .filter(|i| !order.contains(i))
            .take(5)
            .map(|i| format!("`{}`", raw_links[i].name))
            .collect();
        return Err(format!(
            "the links do not form a tree: {} cannot be reached from the root `{}` (a loop of joints?)",
            cut.join(", "),
            raw_links[root].name
        ));
    }
    for (i, p) in parent_of.iter().enumerate() {
        raw_links[i].parent_joint = *p;
    }
    let links: Vec<Link> = order.iter().map(|&i| raw_links[i].clone()).collect();
    let index: HashMap<&str, usize> = links
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.as_str(), i))
        .collect();

    let find_link = |name: &str| {
        index
            .get(name)
            .copied()
            .ok_or_else(|| format!("missing link `{name}`"))
    };
    let hand_link = spec.hand_link.as_str();
    let hand = find_link(hand_link)
        .map_err(|_| format!("model.hand_link: the URDF has no link `{hand_link}`"))?;
    let parent_joint = |l: usize| links[l].parent_joint.map(|j| &joints[j]);

    // The arm chain: from the hand up to the root.
    let mut path = Vec::new();
    let mut l = hand;
    while let Some(j) = links[l].parent_joint {
        path.push(j);
        l = index[joints[j].parent.as_str()];
    }
    path.reverse();
    for &j in &path {
        if joints[j].kind == JointKind::Prismatic {
            return Err(format!(
                "joint `{}` on the arm chain from `{}` to `{hand_link}` is prismatic, expected revolute or fixed",
                joints[j].name, links[0].name
            ));
        }
    }
    let arm: Vec<usize> = path
        .iter()
        .copied()
        .filter(|&j| joints[j].kind == JointKind::Revolute)
        .collect();
    if !(MIN_DOF..=MAX_DOF).contains(&arm.len()) {
        return Err(format!(
            "the arm chain from `{}` to `{hand_link}` has {} revolute joints ({}), expected {MIN_DOF} or {MAX_DOF}",
            links[0].name,
            arm.len(),
            arm.iter()
                .map(|&j| format!("`{}`", joints[j].name))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }

    // Fold fixed joints: pre[i] = fixed joints before arm joint i, times its origin.
    let mut pre = [Iso3::identity(); MAX_DOF];
    let mut acc = Iso3::identity();
    let mut k = 0;
    for &j in &path {
        let jt = &joints[j];
        if jt.kind == JointKind::Fixed {
            acc *= jt.origin;
        } else {
            pre[k] = acc * jt.origin;
            acc = Iso3::identity();
            k += 1;
        }
    }
    let t_link7_hand = acc;

    // tcp and camera: fixed to the hand through fixed joints only.
    // `T_from_to` along fixed joints from link `from` down to its descendant `to`.
    let fixed_down = |from: usize, to: usize| -> Option<std::result::Result<Iso3, String>> {
        // `None` unless `from` is `to` or one of its ancestors.
        let mut a = to;
        while a != from {
            a = index[parent_joint(a)?.parent.as_str()];
        }
        let (mut l, mut t) = (to, Iso3::identity());
        while l != from {
            let j = parent_joint(l)?;
            if j.kind != JointKind::Fixed {
                return Some(Err(format!(
                    "joint `{}` between `{}` and `{}` is {:?}, expected fixed",
                    j.name, links[from].name, links[to].name, j.kind
                )));
            }
            t = j.origin * t;
            l = index[j.parent.as_str()];
        }
        Some(Ok(t))
    };
    // `T_hand_link` of a link fixed to the hand: below it (a tcp, a camera) or above it (the
    // flange the hand is bolted to).
    let fixed_from_hand = |name: &str| -> std::result::Result<Iso3, String> {
        let l = find_link(name)?;
        fixed_down(hand, l)
            .or_else(|| fixed_down(l, hand).map(|t| t.map(|t| t.inverse())))
            .unwrap_or_else(|| Err(format!("link `{name}` is not attached to `{hand_link}`")))
    };
    let t_hand_cam = match mount {
        Some(m) => {
            let on = m.link.as_deref().unwrap_or(hand_link);
            fixed_from_hand(on).map_err(|e| format!("hand_eye.link: {e}"))? * m.t_link_cam
        }
        None => {
            let name = spec.camera_link.as_deref().unwrap_or("camera_optical");
            if spec.camera_link.is_none() && !index.contains_key(name) {
                return Err(format!(
                    "no camera: the URDF has no `{name}` link; give the robot file a [hand_eye] \
                     calibration (or model.camera_link)"
                ));
            }
            fixed_from_hand(name).map_err(|e| format!("model.camera_link: {e}"))?
        }
    };
    let named_tcp = match (&spec.tcp_link, &spec.tcp_offset) {
        (Some(_), Some(_)) => {
            return Err("give model.tcp_link or model.tcp_offset, not both".into());
        }
        (Some(l), None) => Some((
            format!("model.tcp_link `{l}`"),
            fixed_from_hand(l).map_err(|e| format!("model.tcp_link: {e}"))?,
        )),
        (None, Some(o)) => {
            if o.iter().any(|v| !v.is_finite()) {
                return Err(format!("model.tcp_offset {o:?} must be finite"));
            }
            // Only a position: the grasp frame's axes come from the hand and fingers.
            Some((
                format!("model.tcp_offset {o:?}"),
                Iso3::translation(o[0], o[1], o[2]),
            ))
        }
        (None, None) if index.contains_key("tcp") => {
            Some(("link `tcp`".to_string(), fixed_from_hand("tcp")?))
        }
        (None, None) => None,
    };

    // Fingers: prismatic children of the hand.
    let mut fingers = [0; 2];
    for (f, name) in fingers.iter_mut().zip(&spec.finger_joints) {
        let name = name.as_str();
        let ji = *joint_names
            .get(name)
            .ok_or_else(|| format!("model.finger_joints: the URDF has no joint `{name}`"))?;
        let j = &joints[ji];
        if j.kind != JointKind::Prismatic {
            return Err(format!(
                "finger joint `{name}` is {:?}, expected prismatic",
                j.kind
            ));
        }
        if j.parent != hand_link {
            return Err(format!(
                "finger joint `{name}`: parent is `{}`, expected the hand link `{hand_link}`",
                j.parent
            ));
        }
        if let Some(m) = &j.mimic {
            if !joint_names.contains_key(m.joint.as_str()) {
                return Err(format!(
                    "joint `{name}`: mimics unknown joint `{}`",
                    m.joint
                ));
            }
        }
        *f = ji;
    }
    for j in &joints {
        if j.mimic.is_some() && !spec.finger_joints.contains(&j.name) {
            return Err(format!(
                "joint `{}`: <mimic> is supported on the finger joints only",
                j.name
            ));
        }
    }

    let n = arm.len();
    let per_joint = |f: &dyn Fn(&Joint) -> f64| -> [f64; MAX_DOF] {
        std::array::from_fn(|i| if i < n { f(&joints[arm[i]]) } else { 0.0 })
    };
    let chain = Chain {
        n,
        pre: pre.map(|p| to64(&p)),
        axis: std::array::from_fn(|i| {
            if i < n {
                joints[arm[i]].axis.cast::<f64>()
            } else {
                nalgebra::Vector3::z()
            }
        }),
        lower: per_joint(&|j| j.limits.lower as f64),
        upper: per_joint(&|j| j.limits.upper as f64),
        t_link7_hand: to64(&t_link7_hand),
    };
    let mut model = RobotModel {
        name: urdf.name.clone(),
        source: source.to_string(),
        links,
        joints,
        arm,
        fingers,
        hand,
        t_link7_hand,
        t_hand_tcp: Iso3::identity(),
        t_hand_cam,
        chain,
        home: ArmQ::zeros(n),
        gripper: crate::robot::GripperGeometry::default(),
    };
    for f in model.finger_joints() {
        let count = model
            .link(&f.child)
            .map(|l| l.collisions.len())
            .unwrap_or(0);
        if count == 0 {
            return Err(format!(
                "finger link `{}` has no collision geometry",
                f.child
            ));
        }
    }
    let (t_hand_grasp, gripper) = model.measure_gripper()?;
    let mut t_hand_grasp = t_hand_grasp;
    if let Some((what, mut t)) = named_tcp {
        if spec.tcp_offset.is_some() {
            t.rotation = t_hand_grasp.rotation;
        }
        let off = (t.translation.vector - t_hand_grasp.translation.vector).norm();
        let turn = t.rotation.angle_to(&t_hand_grasp.rotation);
        let p = t_hand_grasp.translation.vector;
        if off > STATED_TOLERANCE || turn > 1e-3 {
            return Err(format!(
                "{what}: the grasp frame must sit at the centre of the closing region, at [{:.4}, {:.4}, {:.4}] m in the hand frame with x along the hand's z and y along the left finger's opening direction, but it is {off:.4} m and {turn:.4} rad away (set model.tcp_offset = [{:.4}, {:.4}, {:.4}] or leave the tcp out)",
                p.x, p.y, p.z, p.x, p.y, p.z
            ));
        }
        // The URDF's own frame, exactly (the measurement agrees within rounding).
        t_hand_grasp = t;
    }

    let max_open = crate::robot::gripper::MAX_PLAUSIBLE_OPENING;
    if gripper.max_opening > max_open {
        return Err(format!(
            "the gripper opens {:.3} m between the fingers, more than the {max_open} m a parallel gripper of this harness may open (check the finger joints' limits)",
            gripper.max_opening
        ));
    }
    if let Some(stated) = &spec.gripper {
        stated.check(&gripper)?;
    }
    model.t_hand_tcp = t_hand_grasp;
    model.gripper = gripper;
    let default = crate::robot::GripperGeometry::default();
    if *spec == ModelSpec::default() && model.check_gripper(&default).is_ok() {
        // The default arm's gripper is the default geometry, exactly.
        model.gripper = default;
    }
    let seed = match &spec.home_seed {
        Some(s) if s.len() != n => {
            return Err(format!(
                "model.home_seed: {} values for the arm's {n} joints",
                s.len()
            ));
        }
        Some(s) => ArmQ::from_slice(s).expect("at most MAX_DOF values"),
        None if *spec == ModelSpec::default() => ArmQ::from(super::home::NOMINAL_HOME),
        None => model.mid_range(),
    };
    model.home = super::home::solve_home(&model, &seed).ok_or_else(|| {
        format!(
            "the home pose (tcp at {:?} m, pointing down) is out of this arm's reach from the IK seed {seed:?}; give model.home_seed",
            super::home::HOME_TCP_POSITION
        )
    })?;
    Ok(model)
}
