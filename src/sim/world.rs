//! The rapier world of the cell: a table, free objects and the arm as a multibody with
//! position-controlled joint motors and force-limited fingers.

use crate::error::{Error, Result};
use crate::math::{from_pose, to_gvec, to_pose, Iso3, Vec3};
use rapier3d::parry::shape::SharedShape;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

/// Physics settings of the world (time step, solver, contact stiffness).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhysicsParams {
    /// Time step in seconds.
    pub dt: f32,
    /// Solver iterations (substeps) per step.
    pub solver_iterations: usize,
    /// Contact spring natural frequency in Hz (stiffer contacts penetrate less).
    pub contact_natural_frequency: f32,
    /// Gravity along −z in m/s².
    pub gravity: f32,
    /// Arm joint motor stiffness (acceleration-based, 1/s²).
    pub joint_stiffness: f32,
    /// Arm joint motor damping (acceleration-based, 1/s).
    pub joint_damping: f32,
    /// Finger motor stiffness (force-based, N/m); the grip force caps it.
    pub finger_stiffness: f32,
    /// Finger motor damping (force-based, N·s/m).
    pub finger_damping: f32,
    /// Gain of the fingers' velocity drive (force-based, N·s/m): force per unit of speed
    /// error, large enough that a blocked finger reaches its force cap.
    pub finger_velocity_gain: f32,
    /// Rolling resistance of objects in contact (1/s): their spin decays at this rate, since
    /// rapier has no rolling friction and round fruit would otherwise roll off the table.
    pub rolling_damping: f32,
    /// Typical object size (m); rapier scales its allowed penetration (0.5 %) and contact
    /// prediction distance (2 %) by it.
    pub length_unit: f32,
    /// Torsional friction of the finger pads (m): the largest torque about the contact normal
    /// is this times the normal force (soft-finger contact, see [`super::soft_finger`]); 0: none.
    pub finger_torsion: f32,
}

impl Default for PhysicsParams {
    fn default() -> Self {
        PhysicsParams {
            dt: 1.0 / 240.0,
            solver_iterations: 4,
            contact_natural_frequency: 200.0,
            gravity: 9.81,
            joint_stiffness: 4000.0,
            joint_damping: 130.0,
            finger_stiffness: 20000.0,
            // The fingers' effort (40 N) over this is their URDF speed (0.1 m/s): a finger that
            // loses its object while held does not spring faster.
            finger_damping: 400.0,
            finger_velocity_gain: 2000.0,
            rolling_damping: 20.0,
            length_unit: 0.1,
            finger_torsion: super::soft_finger::FINGER_TORSION,
        }
    }
}

/// How a joint of an articulated body moves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointKind {
    /// Rotation about the axis, radians.
    Revolute,
    /// Translation along the axis, metres.
    Prismatic,
}

/// One rigid link to build: mass properties and collision shapes in the link frame.
#[derive(Clone)]
pub struct LinkBuild {
    /// Link name (for errors and lookups).
    pub name: String,
    /// Mass parts: (mass kg, COM frame in the link frame, inertia about the COM in that frame).
    pub inertials: Vec<(f32, Iso3, nalgebra::Matrix3<f32>)>,
    /// Collision shapes with their poses in the link frame.
    pub shapes: Vec<(Iso3, SharedShape)>,
}

/// One joint to build between a parent link and the next link in the list.
#[derive(Clone, Copy, Debug)]
pub struct JointBuild {
    /// Index of the parent link in the link list (the root is 0).
    pub parent: usize,
    /// Joint frame in the parent link frame (the child frame at zero position).
    pub origin: Iso3,
    /// Joint axis in the joint frame.
    pub axis: Vec3,
    /// Revolute or prismatic.
    pub kind: JointKind,
    /// Lower and upper position limits.
    pub limits: [f32; 2],
    /// Motor effort limit (N·m or N).
    pub max_effort: f32,
}

/// Handles of the arm in the world.
#[derive(Clone, Debug)]
pub struct ArmHandles {
    /// Link bodies; index 0 is the fixed root.
    pub links: Vec<RigidBodyHandle>,
    /// Colliders of each link.
    pub link_colliders: Vec<Vec<ColliderHandle>>,
    /// One multibody joint per non-root link (same order as the joint list).
    pub joints: Vec<MultibodyJointHandle>,
    /// Joint kinds in the same order.
    pub kinds: Vec<JointKind>,
}

/// A free object on the table.
#[derive(Clone, Debug)]
pub struct WorldObject {
    /// Scene-unique id.
    pub id: u32,
    /// Library name.
    pub name: String,
    /// Its rigid body.
    pub body: RigidBodyHandle,
    /// Its collider.
    pub collider: ColliderHandle,
    /// What the camera sees in its place (a mesh object's surface mesh); `None`: the collider.
    pub render: Option<SharedShape>,
}

/// The physical cell: rapier's world plus the handles we need.
pub struct World {
    /// rapier's bodies, colliders, joints and pipelines.
    pub phys: PhysicsWorld,
    /// Physics settings in force.
    pub params: PhysicsParams,
    /// The table's collider.
    pub table: Option<ColliderHandle>,
    /// Height of the table top (world z).
    pub table_top: f32,
    /// Objects currently in the world.
    pub objects: Vec<WorldObject>,
    /// The arm, once built.
    pub arm: Option<ArmHandles>,
    /// Simulated time in seconds.
    pub time: f64,
    /// The finger pads' torsion joints.
    pub(super) pads: super::soft_finger::SoftPads,
}

/// Collision group of the robot's colliders.
const GROUP_ROBOT: Group = Group::GROUP_1;
/// Collision group of the table and objects.
pub(super) const GROUP_SCENE: Group = Group::GROUP_2;

impl World {
    /// An empty world with z-up gravity.
    pub fn new(params: PhysicsParams) -> Self {
        let mut phys = PhysicsWorld::new();
        phys.gravity = to_gvec(&Vec3::new(0.0, 0.0, -params.gravity));
        phys.integration_parameters.dt = params.dt;
        phys.integration_parameters.num_solver_iterations = params.solver_iterations.max(1);
        phys.integration_parameters
            .contact_softness
            .natural_frequency = params.contact_natural_frequency;
        phys.integration_parameters
            .static_contact_softness
            .natural_frequency = 2.0 * params.contact_natural_frequency;
        // Tabletop objects are centimetres: allowed penetration 0.5 mm, prediction 2 mm.
        phys.integration_parameters.length_unit = params.length_unit;
        World {
            phys,
            params,
            table: None,
            table_top: 0.0,
            objects: Vec::new(),
            arm: None,
            time: 0.0,
            pads: Default::default(),
        }
    }

    /// Whether `shape` at `pose` would overlap an object already in the world.
    pub fn overlaps_objects(&self, shape: &SharedShape, pose: &Iso3) -> bool {
        let at = to_pose(pose);
        self.objects.iter().any(|o| {
            let c = &self.phys.colliders[o.collider];
            rapier3d::parry::query::intersection_test(c.position(), c.shape(), &at, shape.as_ref())
                .map_or(true, |r| r.intersecting)
        })
    }

    /// Adds a free object with a shape, pose, mass and friction; returns its body handle.
    pub fn add_object(
        &mut self,
        id: u32,
        name: &str,
        shape: SharedShape,
        pose: &Iso3,
        mass: f32,
        friction: f32,
    ) -> Result<RigidBodyHandle> {
        if !(mass.is_finite() && mass > 0.0) {
            return Err(Error::invalid(
                format!("object {name}"),
                format!("mass {mass} must be positive"),
            ));
        }
        if !pose.translation.vector.iter().all(|v| v.is_finite())
            || !pose.rotation.coords.iter().all(|v| v.is_finite())
        {
            return Err(Error::invalid(format!("object {name}"), "pose has a NaN"));
        }
        let body = self.phys.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(to_pose(pose))
                .ccd_enabled(true)
                .angular_damping(0.5)
                .linear_damping(0.1),
        );
        let col = ColliderBuilder::new(shape)
            .mass(mass)
            .friction(friction)
            .collision_groups(InteractionGroups::new(
                GROUP_SCENE,
                Group::ALL,
                InteractionTestMode::And,
            ))
            .user_data(id as u128)
            .build();
        let collider = self.phys.insert_collider(col, Some(body));
        self.objects.push(WorldObject {
            id,
            name: name.to_string(),
            body,
            collider,
            render: None,
        });
        Ok(body)
    }

    /// Has the camera see `shape` (object frame) instead of object `id`'s collider.
    pub fn set_render_shape(&mut self, id: u32, shape: SharedShape) -> bool {
        let Some(o) = self.objects.iter_mut().find(|o| o.id == id) else {
            return false;
        };
        o.render = Some(shape);
        true
    }

    /// Removes an object (e.g. after a successful grasp); false if the id is unknown.
    pub fn remove_object(&mut self, id: u32) -> bool {
        let Some(i) = self.objects.iter().position(|o| o.id == id) else {
            return false;
        };
        let o = self.objects.remove(i);
        self.phys.remove_body_with_colliders(o.body, true);
        // What rested on it must be free to fall.
        for o in &self.objects {
            self.phys.bodies[o.body].wake_up(true);
        }
        true
    }

    /// Pose of an object by id.
    pub fn object_pose(&self, id: u32) -> Option<Iso3> {
        let o = self.objects.iter().find(|o| o.id == id)?;
        Some(from_pose(self.phys.bodies[o.body].position()))
    }

    /// Linear and angular speed of an object (m/s, rad/s).
    pub fn object_speed(&self, id: u32) -> Option<(f32, f32)> {
        let o = self.objects.iter().find(|o| o.id == id)?;
        let b = &self.phys.bodies[o.body];
        Some((b.linvel().length(), b.angvel().length()))
    }

    /// Builds an articulated body: `links[0]` fixed at `base`, each joint `i` attaching
    /// `links[i + 1]` to `links[joints[i].parent]`, motors on every joint.
    pub fn add_articulation(
        &mut self,
        base: &Iso3,
        links: &[LinkBuild],
        joints: &[JointBuild],
    ) -> Result<ArmHandles> {
        if links.len() != joints.len() + 1 {
            return Err(Error::invalid(
                "articulation",
                format!(
                    "{} links need {} joints, got {}",
                    links.len(),
                    links.len() - 1,
                    joints.len()
                ),
            ));
        }
        // Link world poses at zero joint positions.
        let mut poses = vec![*base];
        for (i, j) in joints.iter().enumerate() {
            if j.parent > i {
                return Err(Error::invalid(
                    "articulation",
                    format!("joint {i} has parent {} that comes after it", j.parent),
                ));
            }
            poses.push(poses[j.parent] * j.origin);
        }
        let mut handles = ArmHandles {
            links: vec![],
            link_colliders: vec![],
            joints: vec![],
            kinds: vec![],
        };
        for (i, l) in links.iter().enumerate() {
            let builder = if i == 0 {
                RigidBodyBuilder::fixed()
            } else {
                RigidBodyBuilder::dynamic()
                    .gravity_scale(0.0)
                    .can_sleep(false)
            };
            let mut mprops = MassProperties::default();
            for (m, frame, inertia) in &l.inertials {
                mprops += MassProperties::with_inertia_matrix(
                    rapier3d::math::Vector::ZERO,
                    m.max(1e-4),
                    mat3(inertia),
                )
                .transform_by(&to_pose(frame));
            }
            if mprops.mass() <= 0.0 {
                mprops = MassProperties::new(
                    rapier3d::math::Vector::ZERO,
                    1e-3,
                    rapier3d::math::Vector::splat(1e-6),
                );
            }
            let body = self.phys.insert_body(
                builder
                    .pose(to_pose(&poses[i]))
                    .additional_mass_properties(mprops),
            );
            let mut cols = vec![];
            for (pose, shape) in &l.shapes {
                let col = ColliderBuilder::new(shape.clone())
                    .position(to_pose(pose))
                    .density(0.0)
                    // Min with 1.0 makes the contact friction equal to the object's μ.
                    .friction(1.0)
                    .friction_combine_rule(CoefficientCombineRule::Min)
                    .collision_groups(InteractionGroups::new(
                        GROUP_ROBOT,
                        GROUP_SCENE,
                        InteractionTestMode::And,
                    ))
                    .active_events(ActiveEvents::empty())
                    .build();
                cols.push(self.phys.insert_collider(col, Some(body)));
            }
            handles.links.push(body);
            handles.link_colliders.push(cols);
        }
        for (i, j) in joints.iter().enumerate() {
            let frame = complete_frame(&j.axis);
            let f1 = j.origin * frame;
            let (free, axis) = match j.kind {
                JointKind::Revolute => (JointAxesMask::LOCKED_REVOLUTE_AXES, JointAxis::AngX),
                JointKind::Prismatic => (JointAxesMask::LOCKED_PRISMATIC_AXES, JointAxis::LinX),
            };
            let mut data = GenericJointBuilder::new(free)
                .local_frame1(to_pose(&f1))
                .local_frame2(to_pose(&frame))
                .contacts_enabled(false)
                .build();
            data.set_limits(axis, j.limits);
            match j.kind {
                JointKind::Revolute => {
                    data.set_motor_model(axis, MotorModel::AccelerationBased);
                    data.set_motor_position(
                        axis,
                        0.0,
                        self.params.joint_stiffness,
                        self.params.joint_damping,
                    );
                }
                JointKind::Prismatic => {
                    data.set_motor_model(axis, MotorModel::ForceBased);
                    data.set_motor_position(
                        axis,
                        0.0,
                        self.params.finger_stiffness,
                        self.params.finger_damping,
                    );
                }
            }
            data.set_motor_max_force(axis, j.max_effort);
            let h = self
                .phys
                .insert_multibody_joint(handles.links[j.parent], handles.links[i + 1], data)
                .ok_or_else(|| {
                    Error::invalid("articulation", format!("joint {i} would close a loop"))
                })?;
            handles.joints.push(h);
            handles.kinds.push(j.kind);
        }
        self.arm = Some(handles.clone());
        Ok(handles)
    }

    fn arm(&self) -> Result<&ArmHandles> {
        self.arm
            .as_ref()
            .ok_or_else(|| Error::Hardware("the world has no arm".into()))
    }

    /// Current positions of the articulation's joints (radians or metres).
    pub fn joint_positions(&self) -> Result<Vec<f32>> {
        let arm = self.arm()?;
        let mut out = Vec::with_capacity(arm.joints.len());
        for (h, kind) in arm.joints.iter().zip(&arm.kinds) {
            let (mb, link_id) = self
                .phys
                .multibody_joints
                .get(*h)
                .ok_or_else(|| Error::Hardware("multibody joint vanished".into()))?;
            let coords = mb.link(link_id).expect("link of a joint").joint().coords();
            out.push(match kind {
                JointKind::Revolute => coords[3],
                JointKind::Prismatic => coords[0],
            });
        }
        Ok(out)
    }

    /// The joint of arm joint `i` (whose motor is set) and its kind.
    fn joint_mut(&mut self, i: usize) -> Result<(&mut GenericJoint, JointKind)> {
        let (h, kind) = {
            let arm = self.arm()?;
            let h = *arm
                .joints
                .get(i)
                .ok_or_else(|| Error::invalid("joint index", format!("{i} out of range")))?;
            (h, arm.kinds[i])
        };
        let (mb, link_id) = self
            .phys
            .multibody_joints
            .get_mut(h)
            .ok_or_else(|| Error::Hardware("multibody joint vanished".into()))?;
        let link = mb.link_mut(link_id).expect("link of a joint");
        Ok((&mut link.joint.data, kind))
    }

    /// Sets the motor target of joint `i` (radians or metres) and its force cap.
    pub fn set_joint_target(
        &mut self,
        i: usize,
        target: f32,
        max_effort: Option<f32>,
    ) -> Result<()> {
        let p = self.params;
        let (joint, kind) = self.joint_mut(i)?;
        let (stiff, damp, axis) = match kind {
            JointKind::Revolute => (p.joint_stiffness, p.joint_damping, JointAxis::AngX),
            JointKind::Prismatic => (p.finger_stiffness, p.finger_damping, JointAxis::LinX),
        };
        joint.set_motor_position(axis, target, stiff, damp);
        if let Some(f) = max_effort {
            joint.set_motor_max_force(axis, f);
        }
        Ok(())
    }

    /// Drives prismatic joint `i` at velocity `vel` (m/s) with its motor force capped at
    /// `max_force`: a velocity-controlled, force-limited gripper finger.
    pub fn drive_joint_velocity(&mut self, i: usize, vel: f32, max_force: f32) -> Result<()> {
        let gain = self.params.finger_velocity_gain;
        let (joint, kind) = self.joint_mut(i)?;
        if kind != JointKind::Prismatic {
            return Err(Error::invalid(
                "joint index",
                format!("{i} is not a prismatic joint"),
            ));
        }
        joint
            .set_motor_velocity(JointAxis::LinX, vel, gain)
            .set_motor_max_force(JointAxis::LinX, max_force);
        Ok(())
    }

    /// Teleports the articulation to joint positions (for resets; no dynamics in between).
    pub fn set_joint_positions(&mut self, q: &[f32]) -> Result<()> {
        let arm = self.arm()?.clone();
        if q.len() != arm.joints.len() {
            return Err(Error::invalid(
                "joint positions",
                format!("{} values for {} joints", q.len(), arm.joints.len()),
            ));
        }
        let now = self.joint_positions()?;
        let ndofs = self
            .phys
            .multibody_joints
            .get(arm.joints[0])
            .ok_or_else(|| Error::Hardware("multibody joint vanished".into()))?
            .0
            .ndofs();
        let mut disp = vec![0.0; ndofs];
        // Generalised coordinates are ordered by link assembly id, one per joint here.
        for (i, h) in arm.joints.iter().enumerate() {
            let (mb, link_id) = self.phys.multibody_joints.get(*h).expect("joint");
            let aid = mb.link(link_id).expect("link").assembly_id();
            disp[aid] = q[i] - now[i];
        }
        let (mb, _) = self
            .phys
            .multibody_joints
            .get_mut(arm.joints[0])
            .expect("joint");
        mb.apply_displacements(&disp);
        mb.generalized_velocity_mut().fill(0.0);
        mb.forward_kinematics(&self.phys.bodies, false);
        mb.update_rigid_bodies(&mut self.phys.bodies, false);
        for (i, &qi) in q.iter().enumerate() {
            self.set_joint_target(i, qi, None)?;
        }
        Ok(())
    }

    /// World pose of articulation link `i` as simulated (truth; the robot API uses FK instead).
    pub fn link_pose(&self, i: usize) -> Result<Iso3> {
        let arm = self.arm()?;
        let h = arm
            .links
            .get(i)
            .ok_or_else(|| Error::invalid("link index", format!("{i} out of range")))?;
        Ok(from_pose(self.phys.bodies[*h].position()))
    }

    /// Advances the simulation by one time step.
    pub fn step(&mut self) {
        self.update_pads();
        self.phys.step();
        if self.params.rolling_damping > 0.0 {
            let k = 1.0 / (1.0 + self.params.rolling_damping * self.params.dt);
            for o in &self.objects {
                let touching = self
                    .phys
                    .narrow_phase
                    .contact_pairs_with(o.collider)
                    .any(|p| p.has_any_active_contact());
                if touching {
                    let b = &mut self.phys.bodies[o.body];
                    let w = b.angvel();
                    if w.length_squared() > 1e-8 {
                        b.set_angvel(w * k, false);
                    }
                }
            }
        }
        self.time += self.params.dt as f64;
    }

    /// Steps until every object is at rest (speeds below 5 mm/s and 0.05 rad/s for 0.1 s) or
    /// `max_seconds` passed, then stops what still moves; returns the seconds simulated.
    pub fn settle(&mut self, max_seconds: f64) -> f64 {
        self.settle_below(max_seconds, 0.005, 0.05, 0.1)
    }

    /// Steps until no object is faster than `lin` m/s and `ang` rad/s for `hold` s or
    /// `max_seconds` passed, then stops what still moves; returns the seconds simulated.
    pub fn settle_below(&mut self, max_seconds: f64, lin: f32, ang: f32, hold: f64) -> f64 {
        let start = self.time;
        let mut calm = 0.0;
        while self.time - start < max_seconds {
            self.step();
            let moving = self.objects.iter().any(|o| {
                let b = &self.phys.bodies[o.body];
                b.linvel().length() > lin || b.angvel().length() > ang
            });
            calm = if moving {
                0.0
            } else {
                calm + self.params.dt as f64
            };
            if calm >= hold {
                break;
            }
        }
        if calm < hold {
            // What still moves after `max_seconds` is a solver limit cycle (a bottle rocking at
            // a few mm/s, never a fall): put it to rest, so the views that follow see one
            // still scene instead of an object that drifts by a voxel between them.
            for o in &self.objects {
                let b = &mut self.phys.bodies[o.body];
                b.set_linvel(Default::default(), false);
                b.set_angvel(Default::default(), false);
                b.sleep();
            }
        }
        self.time - start
    }

    /// World-posed shapes of the table, objects and (optionally) the given robot links, with
    /// ids (0 = table, object id + 1 for objects, 1000 + link index for robot links), for the
    /// depth camera.
    pub fn render_shapes(&self, robot_links: &[usize]) -> Vec<(Iso3, SharedShape, u32)> {
        let mut out = vec![];
        if let Some(t) = self.table {
            let c = &self.phys.colliders[t];
            out.push((from_pose(c.position()), c.shared_shape().clone(), 0));
        }
        for o in &self.objects {
            let c = &self.phys.colliders[o.collider];
            let shape = o.render.as_ref().unwrap_or(c.shared_shape()).clone();
            out.push((from_pose(c.position()), shape, o.id + 1));
        }
        if let Some(arm) = &self.arm {
            for &i in robot_links {
                for h in arm.link_colliders.get(i).into_iter().flatten() {
                    let c = &self.phys.colliders[*h];
                    out.push((
                        from_pose(c.position()),
                        c.shared_shape().clone(),
                        1000 + i as u32,
                    ));
                }
            }
        }
        out
    }
}

/// A rotation whose x axis is `axis` (joint frames use x as the free axis).
fn complete_frame(axis: &Vec3) -> Iso3 {
    let x = axis.normalize();
    let y = crate::math::any_orthogonal(&x);
    Iso3::from_parts(
        nalgebra::Translation3::identity(),
        crate::math::frame_from_xy(&x, &y),
    )
}

fn mat3(m: &nalgebra::Matrix3<f32>) -> rapier3d::math::Matrix {
    rapier3d::math::Matrix::from_cols_array(&[
        m[(0, 0)],
        m[(1, 0)],
        m[(2, 0)],
        m[(0, 1)],
        m[(1, 1)],
        m[(2, 1)],
        m[(0, 2)],
        m[(1, 2)],
        m[(2, 2)],
    ])
}
