<?xml version="1.0"?>
<!-- Universal Robots UR5, primitives only (no meshes), written from its published parameters.
     Sources:
     - Kinematics: Universal Robots' published DH parameters of the UR5, d1 = 0.089159,
       a2 = -0.425, a3 = -0.39225, d4 = 0.10915, d5 = 0.09465, d6 = 0.0823 m, as laid out in ROS
       ur_description's ur5.urdf.xacro (shoulder_offset 0.13585, elbow_offset 0.1197:
       0.13585 - 0.1197 + 0.093 = 0.10915 = d4).
     - Masses (3.7, 8.393, 2.275, 1.219, 1.219, 0.1879 kg; base 4.0 kg), centres of mass and
       inertias: ur_description as shipped in the public example-robot-data package (6.0.0,
       robots/ur_description/urdf/ur5_robot.urdf), copied digit for digit. The wrist inertias are
       that package's (coarse cylinder) values, kept unchanged on purpose.
     Joint origins, axes, limits, inertials and link frames (world, base_link, base, shoulder_link,
     upper_arm_link, forearm_link, wrist_1_link, wrist_2_link, wrist_3_link, tool0, ee_link) are
     identical to tests/fixtures/reference/urdf/ur5.urdf, so the rigid-body dynamics of the two files
     are the same. Differences: no meshes, gazebo or transmission elements; massless frames carry no
     <inertial>; tool0 is listed before ee_link (both are 8 joints from the root, so tool0, the
     flange frame of the UR controller, is the default frame); and every joint has modest
     <dynamics> friction (damping = viscous N m s/rad, friction = Coulomb N m; the reference has 0),
     chosen as plausible round numbers, not identified values. -->
<robot name="ur5">
  <link name="world"/>
  <joint name="world_joint" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.0"/>
  </joint>
  <link name="base_link">
    <inertial>
      <mass value="4.0"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0"/>
      <inertia ixx="0.00443333156" ixy="0.0" ixz="0.0" iyy="0.00443333156" iyz="0.0" izz="0.0072"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0.0445"/>
      <geometry><cylinder radius="0.075" length="0.089"/></geometry>
    </collision>
  </link>
  <!-- ROS base_link to UR 'Base' coordinates -->
  <link name="base"/>
  <joint name="base_link-base_fixed_joint" type="fixed">
    <origin rpy="0 0 -3.14159265359" xyz="0 0 0"/>
    <parent link="base_link"/>
    <child link="base"/>
  </joint>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.089159"/>
    <axis xyz="0 0 1"/>
    <limit effort="150.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.15"/>
    <dynamics damping="0.5" friction="1.5"/>
  </joint>
  <link name="shoulder_link">
    <inertial>
      <mass value="3.7"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0"/>
      <inertia ixx="0.010267495893" ixy="0.0" ixz="0.0" iyy="0.010267495893" iyz="0.0" izz="0.00666"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.15"/></geometry>
    </collision>
  </link>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin rpy="0.0 1.57079632679 0.0" xyz="0.0 0.13585 0.0"/>
    <axis xyz="0 1 0"/>
    <limit effort="150.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.15"/>
    <dynamics damping="0.5" friction="1.5"/>
  </joint>
  <link name="upper_arm_link">
    <inertial>
      <mass value="8.393"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.28"/>
      <inertia ixx="0.22689067591" ixy="0.0" ixz="0.0" iyy="0.22689067591" iyz="0.0" izz="0.0151074"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0.2125"/>
      <geometry><cylinder radius="0.054" length="0.425"/></geometry>
    </collision>
  </link>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin rpy="0.0 0.0 0.0" xyz="0.0 -0.1197 0.425"/>
    <axis xyz="0 1 0"/>
    <limit effort="150.0" lower="-3.14159265359" upper="3.14159265359" velocity="3.15"/>
    <dynamics damping="0.4" friction="1.0"/>
  </joint>
  <link name="forearm_link">
    <inertial>
      <mass value="2.275"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.25"/>
      <inertia ixx="0.049443313556" ixy="0.0" ixz="0.0" iyy="0.049443313556" iyz="0.0" izz="0.004095"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0.196125"/>
      <geometry><cylinder radius="0.04" length="0.39225"/></geometry>
    </collision>
  </link>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin rpy="0.0 1.57079632679 0.0" xyz="0.0 0.0 0.39225"/>
    <axis xyz="0 1 0"/>
    <limit effort="28.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.2"/>
    <dynamics damping="0.1" friction="0.4"/>
  </joint>
  <link name="wrist_1_link">
    <inertial>
      <mass value="1.219"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0"/>
      <inertia ixx="0.111172755531" ixy="0.0" ixz="0.0" iyy="0.111172755531" iyz="0.0" izz="0.21942"/>
    </inertial>
    <collision>
      <origin rpy="1.57079632679 0 0" xyz="0 0.0465 0"/>
      <geometry><cylinder radius="0.04" length="0.093"/></geometry>
    </collision>
  </link>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.093 0.0"/>
    <axis xyz="0 0 1"/>
    <limit effort="28.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.2"/>
    <dynamics damping="0.1" friction="0.4"/>
  </joint>
  <link name="wrist_2_link">
    <inertial>
      <mass value="1.219"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0"/>
      <inertia ixx="0.111172755531" ixy="0.0" ixz="0.0" iyy="0.111172755531" iyz="0.0" izz="0.21942"/>
    </inertial>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 0.047325"/>
      <geometry><cylinder radius="0.04" length="0.09465"/></geometry>
    </collision>
  </link>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.09465"/>
    <axis xyz="0 1 0"/>
    <limit effort="28.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.2"/>
    <dynamics damping="0.1" friction="0.4"/>
  </joint>
  <link name="wrist_3_link">
    <inertial>
      <mass value="0.1879"/>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.0"/>
      <inertia ixx="0.0171364731454" ixy="0.0" ixz="0.0" iyy="0.0171364731454" iyz="0.0" izz="0.033822"/>
    </inertial>
    <collision>
      <origin rpy="1.57079632679 0 0" xyz="0 0.04115 0"/>
      <geometry><cylinder radius="0.0375" length="0.0823"/></geometry>
    </collision>
  </link>
  <!-- Frame coincident with the all-zeros TCP on the UR controller (the flange) -->
  <joint name="wrist_3_link-tool0_fixed_joint" type="fixed">
    <origin rpy="-1.57079632679 0 0" xyz="0 0.0823 0"/>
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
  </joint>
  <link name="tool0"/>
  <joint name="ee_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="ee_link"/>
    <origin rpy="0.0 0.0 1.57079632679" xyz="0.0 0.0823 0.0"/>
  </joint>
  <link name="ee_link"/>
</robot>
