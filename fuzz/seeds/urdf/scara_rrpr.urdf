<?xml version="1.0"?>
<!-- SCARA-like RRPR arm (4 DOF), z up, gravity -z. Primitives only, no meshes.
     A fixed pedestal (0.4 m column) carries
       joint1  revolute  z          inner arm  link1  (0.35 m, 4.5 kg)
       joint2  revolute  z          outer arm  link2  (0.30 m, 3.2 kg, quill drive at its end)
       joint3  prismatic 0 0 -1     quill      link3  (moves DOWN for q > 0, stroke 0 .. 0.3 m, 0.9 kg)
       joint4  revolute  z          flange     link4  (0.4 kg), then the fixed `tool` frame
     Masses and inertias are plausible for a ~5 kg-payload SCARA, not a vendor's data. They are made
     to exercise the engine: link1 has a full (non-diagonal) inertia tensor, link2 a diagonal tensor
     in an inertial frame rotated by rpy, link4 both (non-diagonal tensor and rpy). Every tensor is
     positive definite and satisfies the triangle inequality.
     <dynamics>: damping = viscous (N m s/rad, or N s/m for joint3), friction = Coulomb (N m, or N). -->
<robot name="scara_rrpr">
  <link name="base_link"/>
  <link name="pedestal">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="15.0"/>
      <inertia ixx="0.2375" ixy="0" ixz="0" iyy="0.2375" iyz="0" izz="0.075"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.4"/></geometry>
    </collision>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0.15 0.005 0.04" rpy="0 0 0"/>
      <mass value="4.5"/>
      <inertia ixx="0.008806200075" ixy="-0.005983159222" ixz="-0.005037401434"
               iyy="0.06795837616" iyz="-0.0006554466795" izz="0.07113542376"/>
    </inertial>
    <collision>
      <origin xyz="0.175 0 0.04" rpy="0 0 0"/>
      <geometry><box size="0.45 0.12 0.08"/></geometry>
    </collision>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.17 0.005 0.02" rpy="0.1 -0.05 0.3"/>
      <mass value="3.2"/>
      <inertia ixx="0.005893333333" ixy="0" ixz="0" iyy="0.04117333333" iyz="0" izz="0.04173333333"/>
    </inertial>
    <collision>
      <origin xyz="0.15 0 0.02" rpy="0 0 0"/>
      <geometry><box size="0.40 0.11 0.10"/></geometry>
    </collision>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="0.9"/>
      <inertia ixx="0.01523812500" ixy="0" ixz="0" iyy="0.01523812500" iyz="0" izz="0.00015"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.015" length="0.45"/></geometry>
    </collision>
  </link>
  <link name="link4">
    <inertial>
      <origin xyz="0.003 -0.002 -0.02" rpy="0 0 0.4"/>
      <mass value="0.4"/>
      <inertia ixx="0.000213" ixy="0.00001" ixz="-0.000008" iyy="0.000213" iyz="0.000005" izz="0.00032"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.04"/></geometry>
    </collision>
  </link>
  <link name="tool"/>
  <joint name="pedestal_joint" type="fixed">
    <parent link="base_link"/>
    <child link="pedestal"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="joint1" type="revolute">
    <parent link="pedestal"/>
    <child link="link1"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="120" velocity="3.0"/>
    <dynamics damping="0.5" friction="1.2"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.35 0 0.06" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="60" velocity="4.0"/>
    <dynamics damping="0.3" friction="0.8"/>
  </joint>
  <joint name="joint3" type="prismatic">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.30 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="0.3" effort="300" velocity="1.0"/>
    <dynamics damping="5.0" friction="8.0"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0 0 -0.275" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="10" velocity="6.0"/>
    <dynamics damping="0.02" friction="0.1"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="link4"/>
    <child link="tool"/>
    <origin xyz="0 0 -0.06" rpy="0 0 0"/>
  </joint>
</robot>
