//! Loading a URDF into a [`RobotModel`], with errors that name the file and what is wrong.

use std::collections::HashMap;
use std::path::Path;

use super::chain::{to64, Chain};
use super::convert::{joint, link};
use super::model::*;
use crate::error::{Error, Result};
use crate::math::Iso3;

/// The default arm's URDF, embedded so the binary works anywhere.
pub const DEFAULT_URDF: &str = include_str!("../../robots/ssgrasp_arm.urdf");

/// Where the embedded default URDF came from (used in error messages).
pub const DEFAULT_URDF_SOURCE: &str = "robots/ssgrasp_arm.urdf (embedded)";

impl RobotModel {
    /// Loads and validates a URDF file, whose gripper must match `GripperGeometry::default()`.
    pub fn load(path: impl AsRef<Path>) -> Result<RobotModel> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let model = Self::from_urdf_str(&text, &path.display().to_string())?;
        // The planner, labeller and simulator use the one geometry: a file's gripper must be it.
        model.check_gripper(&crate::robot::GripperGeometry::default())?;
        Ok(model)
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

    /// Parses and validates URDF text; `source` names it in error messages.
    pub fn from_urdf_str(text: &str, source: &str) -> Result<RobotModel> {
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
        build(urdf, source).map_err(err)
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
fn build(urdf: urdf_rs::Robot, source: &str) -> std::result::Result<RobotModel, String> {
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
        .map(|l| link(l, &materials))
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
        return Err("the links do not form a tree (a cycle of joints?)".into());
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
    let hand = find_link(HAND_LINK)?;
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
                "joint `{}` on the arm chain from `{}` to `{HAND_LINK}` is prismatic, expected revolute or fixed",
                joints[j].name, links[0].name
            ));
        }
    }
    let arm: Vec<usize> = path
        .iter()
        .copied()
        .filter(|&j| joints[j].kind == JointKind::Revolute)
        .collect();
    if arm.len() != DOF {
        return Err(format!(
            "the arm chain from `{}` to `{HAND_LINK}` has {} revolute joints ({}), expected {DOF}",
            links[0].name,
            arm.len(),
            arm.iter()
                .map(|&j| format!("`{}`", joints[j].name))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }

    // Fold fixed joints: pre[i] = fixed joints before arm joint i, times its origin.
    let mut pre = [Iso3::identity(); DOF];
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
    let fixed_from_hand = |name: &str| -> std::result::Result<Iso3, String> {
        let mut l = find_link(name)?;
        let mut t = Iso3::identity();
        while l != hand {
            let j = parent_joint(l)
                .ok_or_else(|| format!("link `{name}` is not attached to `{HAND_LINK}`"))?;
            if j.kind != JointKind::Fixed {
                return Err(format!(
                    "joint `{}` between `{HAND_LINK}` and `{name}` is {:?}, expected fixed",
                    j.name, j.kind
                ));
            }
            t = j.origin * t;
            l = index[j.parent.as_str()];
        }
        Ok(t)
    };
    let t_hand_tcp = fixed_from_hand(TCP_LINK)?;
    let t_hand_cam = fixed_from_hand(CAMERA_LINK)?;

    // Fingers: prismatic children of the hand.
    let mut fingers = [0; 2];
    for (f, name) in fingers.iter_mut().zip(FINGER_JOINTS) {
        let ji = *joint_names
            .get(name)
            .ok_or_else(|| format!("missing joint `{name}`"))?;
        let j = &joints[ji];
        if j.kind != JointKind::Prismatic {
            return Err(format!(
                "joint `{name}` is {:?}, expected prismatic",
                j.kind
            ));
        }
        if j.parent != HAND_LINK {
            return Err(format!(
                "joint `{name}`: parent is `{}`, expected `{HAND_LINK}`",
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
        if j.mimic.is_some() && !FINGER_JOINTS.contains(&j.name.as_str()) {
            return Err(format!(
                "joint `{}`: <mimic> is supported on the finger joints only",
                j.name
            ));
        }
    }

    let chain = Chain {
        pre: pre.map(|p| to64(&p)),
        axis: std::array::from_fn(|i| joints[arm[i]].axis.cast::<f64>()),
        lower: std::array::from_fn(|i| joints[arm[i]].limits.lower as f64),
        upper: std::array::from_fn(|i| joints[arm[i]].limits.upper as f64),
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
        t_hand_tcp,
        t_hand_cam,
        chain,
        home: [0.0; DOF],
    };
    for f in model.finger_joints() {
        let count = model
            .link(&f.child)
            .map(|l| l.collisions.len())
            .unwrap_or(0);
        if count == 0 {
            return Err(format!(
                "finger link `{}` has no collision primitive",
                f.child
            ));
        }
    }
    model.home = super::home::solve_home(&model);
    Ok(model)
}
