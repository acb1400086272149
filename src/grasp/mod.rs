//! Grasps: gripper geometry, candidate sampling, contacts, force closure and crops.

pub mod gripper;

pub use gripper::GripperGeometry;
