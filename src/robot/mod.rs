//! Robot model: URDF loading, forward kinematics and inverse kinematics of the 7-DOF arm.
