<?xml version="1.0"?>
<!-- 3-link planar arm in a vertical plane (x horizontal, z up, gravity -z), in the style of
     planar_2link.urdf: joint axes 0 -1 0, so positive q lifts the arm from +x toward +z.
     Uniform slender rods, COM at mid-link, Iyy = Izz = m l^2 / 12 about the COM, Ixx = 0.0002 m
     (a thin rod, small but nonzero so every inertia stays positive definite).
       link1: l = 0.8 m, m = 2.0 kg    link2: l = 0.6 m, m = 1.2 kg    link3: l = 0.4 m, m = 0.6 kg
     Every inertia entry is proportional to the link mass, so a mass-only parameterisation is exact.
     Each joint has small viscous (damping, N m s/rad) and Coulomb (friction, N m) friction. -->
<robot name="planar_3link">
  <link name="base_link"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.1066666667" iyz="0" izz="0.1066666667"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.3 0 0" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00024" ixy="0" ixz="0" iyy="0.036" iyz="0" izz="0.036"/>
    </inertial>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0.2 0 0" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.00012" ixy="0" ixz="0" iyy="0.008" iyz="0" izz="0.008"/>
    </inertial>
  </link>
  <link name="tool"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="200" velocity="10"/>
    <dynamics damping="0.05" friction="0.1"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.8 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="200" velocity="10"/>
    <dynamics damping="0.03" friction="0.06"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.6 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-6.2832" upper="6.2832" effort="200" velocity="10"/>
    <dynamics damping="0.02" friction="0.03"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="link3"/>
    <child link="tool"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
  </joint>
</robot>
