<?xml version="1.0"?>
<!--
  ssgrasp_arm: a 7-DOF non-offset S-R-S arm (iiwa-like) with a parallel two-finger gripper and a
  wrist depth camera. Units: metres, radians, kilograms. Only box / cylinder / sphere primitives.

  Frames (all link frames are parallel to the world at q = 0, where the arm stands straight up):
    base_link       world origin, z up.
    joint1..joint7  revolute, axes z, y, z, -y, z, y, z; joints 1-3 meet at the shoulder
                    (0.34 m above the base), joint4 is the elbow (0.40 m above the shoulder),
                    joints 5-7 meet at the wrist (0.40 m above the elbow).
    link7           0.081 m above the wrist; its flange face is 0.045 m further along z
                    (wrist to flange 0.126 m, reach from the shoulder to the flange 0.926 m).
    hand            fixed to link7 at the flange face (T_link7_hand = translation 0.045 z).
                    z = out of the flange (approach), y = finger motion (closing axis),
                    x = y × z, the side on which the camera sits.
    finger_left / finger_right
                    prismatic along +y / -y of the hand (right mimics left); q = distance of each
                    inner finger face from the hand's y = 0 plane, 0 (closed) .. 0.035 (open), so the
                    opening between the inner faces is 2q, at most 0.07. Each finger is a
                    0.02 (x) × 0.01 (y) × 0.05 (z) box rooted on the palm front face (hand z = 0.02).
                    The palm is a 0.04 (x) × 0.09 (y) × 0.02 (z) box between hand z = 0 and 0.02.
    tcp             the grasp frame at full opening (GPD convention): origin at the centre of the
                    closing region, hand (0, 0, 0.045); x = approach = hand z, y = closing axis =
                    hand y, z = x × y = -hand x.
    camera_optical  wrist depth camera, OpenCV optical convention (x right, y down, z forward):
                    origin hand (0.07, 0, 0.0125) (front face of the housing, 7 cm off the
                    approach axis), z tilted 0.2 rad from hand z towards the approach axis (it
                    crosses the axis about 0.31 m in front of the tcp), x = hand y, image down
                    roughly towards the fingers. This fixed transform is the hand-eye calibration
                    T_hand_cam (ee = hand).
  Gripper dimensions must match ssgrasp::grasp::GripperGeometry::default(); the robot module checks.
-->
<robot name="ssgrasp_arm">
  <material name="grey"><color rgba="0.55 0.55 0.58 1"/></material>
  <material name="orange"><color rgba="0.95 0.45 0.1 1"/></material>
  <material name="white"><color rgba="0.92 0.92 0.92 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.17 1"/></material>

  <!-- Fixed base at the world origin. -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0.0195" ixy="0" ixz="0" iyy="0.0195" iyz="0" izz="0.02025"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.15"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.15"/></geometry>
    </collision>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="176" velocity="1.48353"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>

  <!-- Shoulder column: joint1 (z) at 0.15 m above the base. -->
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.0097" ixy="0" ixz="0" iyy="0.0097" iyz="0" izz="0.0098"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.12"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.12"/></geometry>
    </collision>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.19" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.094395" upper="2.094395" effort="176" velocity="1.48353"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>

  <!-- Shoulder: joint2 (y) at the shoulder centre, 0.34 m above the base; joints 1-3 meet here. -->
  <link name="link2">
    <inertial>
      <origin xyz="0 0 0.0682781" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.02676728" ixy="0" ixz="0" iyy="0.02676728" iyz="0" izz="0.007516311"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.07"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.07"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.135" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.13"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.135" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.13"/></geometry>
    </collision>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="110" velocity="1.745329"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>

  <!-- Upper arm: joint3 (z), 0.20 m above the shoulder. -->
  <link name="link3">
    <inertial>
      <origin xyz="0 0 0.0675" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.00725625" ixy="0" ixz="0" iyy="0.00725625" iyz="0" izz="0.0054"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0675" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.135"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0675" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.135"/></geometry>
    </collision>
  </link>

  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.094395" upper="2.094395" effort="110" velocity="1.308997"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>

  <!-- Elbow: joint4 (-y), 0.40 m above the shoulder. -->
  <link name="link4">
    <inertial>
      <origin xyz="0 0 0.06986027" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.01721106" ixy="0" ixz="0" iyy="0.01721106" iyz="0" izz="0.004310317"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.065"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.065"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.1325" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.135"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1325" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.135"/></geometry>
    </collision>
  </link>

  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.96706" upper="2.96706" effort="110" velocity="2.268928"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>

  <!-- Forearm: joint5 (z), 0.20 m above the elbow. -->
  <link name="link5">
    <inertial>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <mass value="1.7"/>
      <inertia ixx="0.004062292" ixy="0" ixz="0" iyy="0.004062292" iyz="0" izz="0.00257125"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.14"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.14"/></geometry>
    </collision>
  </link>

  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.094395" upper="2.094395" effort="40" velocity="2.356194"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>

  <!-- Wrist: joint6 (y) at the wrist centre, 0.40 m above the elbow; joints 5-7 meet here. -->
  <link name="link6">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.6"/>
      <inertia ixx="0.002304" ixy="0" ixz="0" iyy="0.002304" iyz="0" izz="0.002304"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
  </link>

  <joint name="joint7" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0 0 0.081" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.054326" upper="3.054326" effort="40" velocity="2.356194"/>
    <dynamics damping="0.5" friction="0"/>
  </joint>

  <!-- Flange link: joint7 (z) 0.081 m above the wrist; the flange face is 0.045 m further (0.126 m from the wrist). -->
  <link name="link7">
    <inertial>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0004291667" ixy="0" ixz="0" iyy="0.0004291667" iyz="0" izz="0.00050625"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.065"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.065"/></geometry>
    </collision>
  </link>

  <!-- Hand: the palm, with the camera bracket and housing on its +x side. -->
  <link name="hand">
    <inertial>
      <origin xyz="0.01416667 0 0.008" rpy="0 0 0"/>
      <mass value="0.45"/>
      <inertia ixx="0.0003136167" ixy="0" ixz="4.7125e-05" iyy="0.0004075958" iyz="0" izz="0.0006758125"/>
    </inertial>
    <visual name="palm">
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><box size="0.04 0.09 0.02"/></geometry>
      <material name="grey"/>
    </visual>
    <collision name="palm">
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><box size="0.04 0.09 0.02"/></geometry>
    </collision>
    <visual name="camera_bracket">
      <origin xyz="0.03875 0 0.005" rpy="0 0 0"/>
      <geometry><box size="0.0375 0.02 0.01"/></geometry>
      <material name="grey"/>
    </visual>
    <collision name="camera_bracket">
      <origin xyz="0.03875 0 0.005" rpy="0 0 0"/>
      <geometry><box size="0.0375 0.02 0.01"/></geometry>
    </collision>
    <visual name="camera_housing">
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <geometry><box size="0.025 0.09 0.025"/></geometry>
      <material name="grey"/>
    </visual>
    <collision name="camera_housing">
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <geometry><box size="0.025 0.09 0.025"/></geometry>
    </collision>
  </link>
  <!-- Left finger (+y of the hand): inner face at y = q in the hand frame. -->
  <link name="finger_left">
    <inertial>
      <origin xyz="0 0.005 0.025" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="6.5e-06" ixy="0" ixz="0" iyy="7.25e-06" iyz="0" izz="1.25e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0.005 0.025" rpy="0 0 0"/>
      <geometry><box size="0.02 0.01 0.05"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0.005 0.025" rpy="0 0 0"/>
      <geometry><box size="0.02 0.01 0.05"/></geometry>
    </collision>
  </link>
  <!-- Right finger (-y of the hand): inner face at y = -q in the hand frame. -->
  <link name="finger_right">
    <inertial>
      <origin xyz="0 -0.005 0.025" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="6.5e-06" ixy="0" ixz="0" iyy="7.25e-06" iyz="0" izz="1.25e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.005 0.025" rpy="0 0 0"/>
      <geometry><box size="0.02 0.01 0.05"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 -0.005 0.025" rpy="0 0 0"/>
      <geometry><box size="0.02 0.01 0.05"/></geometry>
    </collision>
  </link>

  <joint name="hand_joint" type="fixed">
    <parent link="link7"/>
    <child link="hand"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
  </joint>

  <joint name="finger_left_joint" type="prismatic">
    <parent link="hand"/>
    <child link="finger_left"/>
    <origin xyz="0 0 0.02" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.035" effort="40" velocity="0.1"/>
    <dynamics damping="1" friction="0"/>
  </joint>

  <joint name="finger_right_joint" type="prismatic">
    <parent link="hand"/>
    <child link="finger_right"/>
    <origin xyz="0 0 0.02" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.035" effort="40" velocity="0.1"/>
    <dynamics damping="1" friction="0"/>
    <mimic joint="finger_left_joint" multiplier="1" offset="0"/>
  </joint>

  <!-- The grasp frame at full opening: x = hand z (approach), y = hand y, z = -hand x. -->
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed">
    <parent link="hand"/>
    <child link="tcp"/>
    <origin xyz="0 0 0.045" rpy="0 -1.5707963 0"/>
  </joint>

  <!-- Wrist depth camera, optical frame (x right, y down, z forward): T_hand_cam. -->
  <link name="camera_optical"/>
  <joint name="camera_optical_joint" type="fixed">
    <parent link="hand"/>
    <child link="camera_optical"/>
    <origin xyz="0.07 0 0.0125" rpy="-0.2 0 1.5707963"/>
  </joint>
</robot>
