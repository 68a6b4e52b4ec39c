<?xml version="1.0"?>
<!--
  Universal Robots UR3e, DH-exact. THE single source of truth for the robot:
  Pinocchio (qpservo.kinematics) builds its model from this file and the MuJoCo
  world (sim.scene) imports it with MjSpec; nothing else restates the kinematics.

  Sources
  [DH]  Universal Robots, "DH Parameters for calculations of kinematics and dynamics",
        https://www.universal-robots.com/articles/ur/application-installation/dh-parameters-for-calculations-of-kinematics-and-dynamics/
        UR3e:  d1 0.15185, a2 -0.24355, a3 -0.2132, d4 0.13105, d5 0.08535, d6 0.0921 [m],
               alpha = (pi/2, 0, 0, pi/2, -pi/2, 0);
               link masses 1.98, 3.4445, 1.437, 0.871, 0.805, 0.261 [kg];
               centres of mass (in DH frame i) [0,-0.02,0], [0.13,0,0.1157], [0.05,0,0.0238],
               [0,0,0.01], [0,0,0.01], [0,0,-0.02] [m]. The same page notes that the inertia
               matrices of the UR3e are negligible; we use solid-cylinder estimates of the link
               primitives below (ours, not UR's).
  [DS]  UR3e technical specifications (data sheet): joint ranges +-360 deg on all joints;
        joint speeds base/shoulder/elbow 180 deg/s, wrists 360 deg/s; total mass 11.2 kg.
  [ROS] Universal_Robots_ROS2_Description, config/ur3e/joint_limits.yaml: elbow limited to
        +-180 deg (self-collision), efforts 56, 56, 28, 12, 12, 12 [N m].

  Frames. Standard DH, frame i-1 -> i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i). Since Rz and
  Tz commute, each URDF joint i carries the constant part Tx(a_{i-1}) Rx(alpha_{i-1}) Tz(d_i)
  in its <origin> and rotates about its local +z by theta_i. The link frame i of this file is
  therefore DH frame i before its Tx(a_i) Rx(alpha_i); as a6 = alpha6 = 0, wrist_3_link (and the
  fixed tool0 flange frame) equal DH frame 6. Joint zero and direction are UR's, so joint values
  read off a teach pendant mean the same here. base_link is the DH base frame ("base" on the
  pendant: z up, the robot's cable side at -y).

  Geometry: simple cylinders (visual = collision), neutral greys. The pi/2 values below are
  written to 17 significant digits so both parsers see the same double.
-->
<robot name="ur3e">
  <!-- MuJoCo URDF-import options (ignored by other URDF parsers). -->
  <mujoco>
    <compiler fusestatic="false" discardvisual="false" balanceinertia="true" autolimits="true"/>
  </mujoco>

  <material name="ur_grey"><color rgba="0.62 0.64 0.66 1"/></material>
  <material name="ur_dark"><color rgba="0.30 0.31 0.33 1"/></material>

  <link name="base_link">
    <!-- base mass: [DS] total 11.2 kg minus the six link masses of [DH] ~ 2.4 kg -->
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="2.4"/>
      <inertia ixx="0.0045" ixy="0" ixz="0" iyy="0.0045" iyz="0" izz="0.0049"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><cylinder radius="0.064" length="0.09"/></geometry>
      <material name="ur_dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><cylinder radius="0.064" length="0.09"/></geometry>
    </collision>
  </link>

  <!-- joint 1: origin Tz(d1 = 0.15185) [DH] -->
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.15185" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-360 deg [DS]; 180 deg/s = 3.14159 rad/s [DS]; 56 N m [ROS] -->
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="56"/>
  </joint>

  <link name="shoulder_link">
    <!-- mass 1.98 kg [DH]; COM = Tx(a1)Rx(alpha1) [0,-0.02,0] = [0,0,-0.02] -->
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="1.98"/>
      <inertia ixx="0.003378" ixy="0" ixz="0" iyy="0.003378" iyz="0" izz="0.002005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.12"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.12"/></geometry>
    </collision>
  </link>

  <!-- joint 2: origin Tx(a1 = 0) Rx(alpha1 = pi/2) Tz(d2 = 0) [DH] -->
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-360 deg [DS]; 180 deg/s [DS]; 56 N m [ROS] -->
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="3.141592653589793" effort="56"/>
  </joint>

  <link name="upper_arm_link">
    <!-- mass 3.4445 kg [DH]; COM = Tx(a2) [0.13,0,0.1157] = [-0.11355,0,0.1157] -->
    <inertial>
      <origin xyz="-0.11355 0 0.1157" rpy="0 0 0"/>
      <mass value="3.4445"/>
      <inertia ixx="0.002756" ixy="0" ixz="0" iyy="0.018404" iyz="0" izz="0.018404"/>
    </inertial>
    <!-- shoulder housing along the joint axis, arm tube along -x, elbow housing -->
    <visual>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.12"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <visual>
      <origin xyz="-0.121775 0 0.12" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.038" length="0.24355"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <visual>
      <origin xyz="-0.24355 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.040" length="0.10"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="-0.121775 0 0.12" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.038" length="0.24355"/></geometry>
    </collision>
  </link>

  <!-- joint 3: origin Tx(a2 = -0.24355) Rx(alpha2 = 0) Tz(d3 = 0) [DH] -->
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.24355 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-180 deg [ROS] (the data sheet allows +-360); 180 deg/s [DS]; 28 N m [ROS] -->
    <limit lower="-3.141592653589793" upper="3.141592653589793" velocity="3.141592653589793" effort="28"/>
  </joint>

  <link name="forearm_link">
    <!-- mass 1.437 kg [DH]; COM = Tx(a3) [0.05,0,0.0238] = [-0.1632,0,0.0238] -->
    <inertial>
      <origin xyz="-0.1632 0 0.0238" rpy="0 0 0"/>
      <mass value="1.437"/>
      <inertia ixx="0.000736" ixy="0" ixz="0" iyy="0.005811" iyz="0" izz="0.005811"/>
    </inertial>
    <visual>
      <origin xyz="-0.1066 0 0.03" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.032" length="0.2132"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <visual>
      <origin xyz="-0.2132 0 0.08" rpy="0 0 0"/>
      <geometry><cylinder radius="0.032" length="0.10"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="-0.1066 0 0.03" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.032" length="0.2132"/></geometry>
    </collision>
  </link>

  <!-- joint 4: origin Tx(a3 = -0.2132) Rx(alpha3 = 0) Tz(d4 = 0.13105) [DH] -->
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.2132 0 0.13105" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-360 deg [DS]; 360 deg/s = 6.28319 rad/s [DS]; 12 N m [ROS] -->
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="6.283185307179586" effort="12"/>
  </joint>

  <link name="wrist_1_link">
    <!-- mass 0.871 kg [DH]; COM = Rx(pi/2) [0,0,0.01] = [0,-0.01,0] -->
    <inertial>
      <origin xyz="0 -0.01 0" rpy="0 0 0"/>
      <mass value="0.871"/>
      <inertia ixx="0.000811" ixy="0" ixz="0" iyy="0.000811" iyz="0" izz="0.000446"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.032" length="0.09"/></geometry>
      <material name="ur_dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.032" length="0.09"/></geometry>
    </collision>
  </link>

  <!-- joint 5: origin Tx(a4 = 0) Rx(alpha4 = pi/2) Tz(d5 = 0.08535), Rx(pi/2) [0,0,d5] = [0,-d5,0] [DH] -->
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.08535 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-360 deg [DS]; 360 deg/s [DS]; 12 N m [ROS] -->
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="6.283185307179586" effort="12"/>
  </joint>

  <link name="wrist_2_link">
    <!-- mass 0.805 kg [DH]; COM = Rx(-pi/2) [0,0,0.01] = [0,0.01,0] -->
    <inertial>
      <origin xyz="0 0.01 0" rpy="0 0 0"/>
      <mass value="0.805"/>
      <inertia ixx="0.000749" ixy="0" ixz="0" iyy="0.000749" iyz="0" izz="0.000412"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.032" length="0.09"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.032" length="0.09"/></geometry>
    </collision>
  </link>

  <!-- joint 6: origin Tx(a5 = 0) Rx(alpha5 = -pi/2) Tz(d6 = 0.0921), Rx(-pi/2) [0,0,d6] = [0,d6,0] [DH] -->
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.0921 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-360 deg [DS]; 360 deg/s [DS]; 12 N m [ROS] -->
    <limit lower="-6.283185307179586" upper="6.283185307179586" velocity="6.283185307179586" effort="12"/>
  </joint>

  <link name="wrist_3_link">
    <!-- mass 0.261 kg [DH]; COM = [0,0,-0.02] (a6 = alpha6 = 0) -->
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="0.261"/>
      <inertia ixx="0.0000864" ixy="0" ixz="0" iyy="0.0000864" iyz="0" izz="0.000134"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.032" length="0.03"/></geometry>
      <material name="ur_dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.032" length="0.03"/></geometry>
    </collision>
  </link>

  <!-- the tool flange: DH frame 6 (Tx(a6 = 0) Rx(alpha6 = 0)); z out of the flange -->
  <joint name="flange_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool0"/>

  <!-- The wrist camera (eye-in-hand mode, issue 14): a RealSense-like colour camera fixed on
       the flange, 55 mm off the flange axis (tool0 -y), its lens 30 mm out from the flange
       face, looking along the tool's z. wrist_camera_optical is the camera frame in OpenCV
       axes (x right, y down, z forward): this fixed transform IS the hand-eye calibration
       both Pinocchio and MuJoCo read. Massless frames; the stereo tasks do not use them. -->
  <joint name="wrist_camera_joint" type="fixed">
    <parent link="tool0"/>
    <child link="wrist_camera_optical"/>
    <origin xyz="0 -0.055 0.03" rpy="0 0 0"/>
  </joint>
  <link name="wrist_camera_optical"/>
</robot>
