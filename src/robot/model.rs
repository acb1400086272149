//! The robot model's public data: links, joints, inertials and collision primitives, as the
//! simulator needs them to build the arm, plus the constant frames of the hand.

use super::chain::Chain;
use crate::math::{Iso3, Vec3};
use nalgebra::Matrix3;

pub use super::arm_q::{ArmQ, MAX_DOF, MIN_DOF};

/// Kind of a joint as the model keeps it (URDF continuous joints are revolute with a ±2π range;
/// floating and planar ones are rejected).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about `axis`, position in radians.
    Revolute,
    /// Translation along `axis`, position in metres.
    Prismatic,
    /// No motion.
    Fixed,
}

/// Position, velocity and effort limits of a joint (radians or metres, per second, N·m or N).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lowest position.
    pub lower: f32,
    /// Highest position.
    pub upper: f32,
    /// Largest speed.
    pub velocity: f32,
    /// Largest torque (revolute) or force (prismatic).
    pub effort: f32,
}

impl JointLimits {
    /// Middle of the position range.
    pub fn mid(&self) -> f32 {
        0.5 * (self.lower + self.upper)
    }
}

/// A joint that copies another: `q = multiplier · q_other + offset`.
#[derive(Clone, Debug, PartialEq)]
pub struct Mimic {
    /// Name of the joint followed.
    pub joint: String,
    /// Gain.
    pub multiplier: f32,
    /// Offset.
    pub offset: f32,
}

/// One URDF joint: the child frame is `origin · motion(axis, q)` in the parent link's frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Joint name.
    pub name: String,
    /// Revolute, prismatic or fixed.
    pub kind: JointKind,
    /// Parent link name.
    pub parent: String,
    /// Child link name.
    pub child: String,
    /// `T_parent_joint`: the joint frame (= child frame at q = 0) in the parent link's frame.
    pub origin: Iso3,
    /// Unit motion axis in the joint frame (zero for fixed joints).
    pub axis: Vec3,
    /// Limits (all zero for fixed joints).
    pub limits: JointLimits,
    /// Mimic relation, if any (the right finger follows the left one).
    pub mimic: Option<Mimic>,
}

impl Joint {
    /// `T_parent_child` for joint position `q`.
    pub fn transform(&self, q: f32) -> Iso3 {
        match self.kind {
            JointKind::Fixed => self.origin,
            JointKind::Revolute => {
                let r = nalgebra::UnitQuaternion::from_scaled_axis(self.axis * q);
                self.origin * Iso3::from_parts(nalgebra::Translation3::identity(), r)
            }
            JointKind::Prismatic => {
                self.origin * Iso3::translation(self.axis.x * q, self.axis.y * q, self.axis.z * q)
            }
        }
    }
}

/// Mass properties of a link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertial {
    /// Mass in kg.
    pub mass: f32,
    /// `T_link_com`: the centre of mass frame in the link frame.
    pub com: Iso3,
    /// Inertia tensor about the centre of mass, in the COM frame (kg·m²).
    pub inertia: Matrix3<f32>,
}

/// A collision or visual primitive, centred on its own frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// Box with half extents along the frame's x, y, z.
    Box {
        /// Half extents in metres.
        half_extents: Vec3,
    },
    /// Cylinder along the frame's z axis (the URDF convention).
    Cylinder {
        /// Radius in metres.
        radius: f32,
        /// Half of the length along z in metres.
        half_length: f32,
    },
    /// Sphere.
    Sphere {
        /// Radius in metres.
        radius: f32,
    },
    /// The convex hull of points (one piece of a mesh), in the frame's coordinates.
    Convex {
        /// The points (metres).
        points: std::sync::Arc<[[f32; 3]]>,
    },
}

impl Shape {
    /// Centre and half extents of the shape's bounding box in its own frame.
    pub fn local_box(&self) -> (Vec3, Vec3) {
        match self {
            Shape::Box { half_extents } => (Vec3::zeros(), *half_extents),
            Shape::Cylinder {
                radius,
                half_length,
            } => (Vec3::zeros(), Vec3::new(*radius, *radius, *half_length)),
            Shape::Sphere { radius } => (Vec3::zeros(), Vec3::repeat(*radius)),
            Shape::Convex { points } => {
                let (mut lo, mut hi) = (Vec3::repeat(f32::MAX), Vec3::repeat(f32::MIN));
                for p in points.iter() {
                    let v = Vec3::from(*p);
                    lo = lo.inf(&v);
                    hi = hi.sup(&v);
                }
                ((lo + hi) * 0.5, (hi - lo) * 0.5)
            }
        }
    }
}

/// A primitive placed in a link: `origin` is `T_link_shape`.
#[derive(Clone, Debug, PartialEq)]
pub struct Primitive {
    /// The URDF element's `name` attribute, if any (the hand's palm box is named `palm`).
    pub name: Option<String>,
    /// `T_link_shape`.
    pub origin: Iso3,
    /// The shape.
    pub shape: Shape,
    /// Colour (RGBA in 0..1) for visuals; grey when the URDF gives none, unused for collisions.
    pub rgba: [f32; 4],
}

/// A link with its mass properties and geometry.
#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    /// Link name.
    pub name: String,
    /// Index into [`RobotModel::joints`] of the joint whose child this link is (`None` for the root).
    pub parent_joint: Option<usize>,
    /// Mass properties; `None` for massless frame links (a tcp or camera frame).
    pub inertial: Option<Inertial>,
    /// Collision primitives (a mesh gives one convex piece each).
    pub collisions: Vec<Primitive>,
    /// Visual primitives (visual meshes are checked but not kept).
    pub visuals: Vec<Primitive>,
}

/// The arm + gripper + camera model loaded from a URDF: data for the simulator, forward and
/// inverse kinematics.
///
/// Frames: the root link is the world (robot base, z up). The hand frame is the flange frame
/// (z out of the flange = approach, y = finger motion). `t_link7_hand` places the hand on the
/// last arm link, `t_hand_tcp` is the grasp frame at full opening (x = approach = hand z,
/// y = closing = hand y, z = −hand x) and `t_hand_cam` is the hand-eye calibration (camera
/// optical frame: x right, y down, z forward).
#[derive(Clone, Debug)]
pub struct RobotModel {
    pub(super) name: String,
    pub(super) source: String,
    pub(super) links: Vec<Link>,
    pub(super) joints: Vec<Joint>,
    pub(super) arm: Vec<usize>,
    pub(super) fingers: [usize; 2],
    pub(super) hand: usize,
    pub(super) t_link7_hand: Iso3,
    pub(super) t_hand_tcp: Iso3,
    pub(super) t_hand_cam: Iso3,
    pub(super) chain: Chain,
    pub(super) home: ArmQ,
    pub(super) gripper: super::GripperGeometry,
}

impl RobotModel {
    /// The URDF's robot name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Where the model came from (a path, or a note for the embedded default).
    pub fn source(&self) -> &str {
        &self.source
    }
    /// All links, parents before children (the root first).
    pub fn links(&self) -> &[Link] {
        &self.links
    }
    /// All joints, fixed ones included, in URDF order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }
    /// A link by name.
    pub fn link(&self, name: &str) -> Option<&Link> {
        self.links.iter().find(|l| l.name == name)
    }
    /// A joint by name.
    pub fn joint(&self, name: &str) -> Option<&Joint> {
        self.joints.iter().find(|j| j.name == name)
    }
    /// The name of the root link (the robot base, at the world origin).
    pub fn root_link(&self) -> &str {
        &self.links[0].name
    }
    /// The revolute arm joints (6 or 7) in chain order, from the base to the hand.
    pub fn arm_joints(&self) -> impl ExactSizeIterator<Item = &Joint> + '_ {
        self.arm.iter().map(|&i| &self.joints[i])
    }
    /// The arm joints' names in chain order.
    pub fn arm_joint_names(&self) -> Vec<String> {
        self.arm_joints().map(|j| j.name.clone()).collect()
    }
    /// Number of arm joints (6 or 7).
    pub fn dof(&self) -> usize {
        self.arm.len()
    }
    /// The hand (flange) link's name.
    pub fn hand_link(&self) -> &str {
        &self.links[self.hand].name
    }
    /// The hand link's index in [`RobotModel::links`].
    pub fn hand_index(&self) -> usize {
        self.hand
    }
    /// The gripper measured from the URDF's finger links, in the grasp frame.
    pub fn gripper(&self) -> super::GripperGeometry {
        self.gripper
    }
    /// The finger joints `[left, right]` (prismatic, children of the hand).
    pub fn finger_joints(&self) -> [&Joint; 2] {
        [&self.joints[self.fingers[0]], &self.joints[self.fingers[1]]]
    }
    /// The link carrying the hand (the child of the last arm joint, `link7`).
    pub fn last_arm_link(&self) -> &str {
        &self.joints[self.arm[self.arm.len() - 1]].child
    }
    /// `T_link7_hand`: the hand (flange) frame in the last arm link's frame (fixed joints folded).
    pub fn t_link7_hand(&self) -> Iso3 {
        self.t_link7_hand
    }
    /// `T_hand_tcp`: the grasp frame at full opening in the hand frame.
    pub fn t_hand_tcp(&self) -> Iso3 {
        self.t_hand_tcp
    }
    /// `T_hand_cam`: the camera optical frame in the hand frame (the hand-eye calibration).
    pub fn t_hand_cam(&self) -> Iso3 {
        self.t_hand_cam
    }
    /// The same model with the hand-eye calibration `T_hand_cam` replaced (e.g. from a robot
    /// file's `[hand_eye]`; the URDF's camera mount is then unused).
    pub fn with_hand_eye(mut self, t_hand_cam: Iso3) -> Self {
        self.t_hand_cam = t_hand_cam;
        self
    }
    /// Lower position limits of the arm joints.
    pub fn lower(&self) -> ArmQ {
        ArmQ::from_fn(self.dof(), |i| self.joints[self.arm[i]].limits.lower)
    }
    /// Upper position limits of the arm joints.
    pub fn upper(&self) -> ArmQ {
        ArmQ::from_fn(self.dof(), |i| self.joints[self.arm[i]].limits.upper)
    }
    /// Middle of each arm joint's range.
    pub fn mid_range(&self) -> ArmQ {
        ArmQ::from_fn(self.dof(), |i| self.joints[self.arm[i]].limits.mid())
    }
    /// Whether `q` (one value per arm joint) lies within the position limits (`tol` radians of
    /// slack).
    pub fn within_limits(&self, q: &[f32], tol: f32) -> bool {
        q.len() == self.dof()
            && self.arm_joints().zip(q).all(|(j, &v)| {
                v.is_finite() && v >= j.limits.lower - tol && v <= j.limits.upper + tol
            })
    }
    /// `q` clamped into the position limits.
    pub fn clamp(&self, q: &ArmQ) -> ArmQ {
        let (lo, hi) = (self.lower(), self.upper());
        ArmQ::from_fn(self.dof(), |i| q[i].clamp(lo[i], hi[i]))
    }
    /// Largest opening between the inner finger faces in metres (fingers at their upper limits).
    pub fn max_opening(&self) -> f32 {
        let [ql, qr] = self.open_finger_positions();
        super::gripper_check::opening_at(self, ql, qr)
    }
    /// The ready pose: the gripper pointing straight down over the workspace, tcp at
    /// [`super::HOME_TCP_POSITION`], closing axis along world ±y (whichever keeps the joints
    /// farther from their limits), elbow up.
    pub fn home(&self) -> ArmQ {
        self.home
    }
}
