<?xml version="1.0"?>
<!-- A six-joint arm whose collision shapes are boxes, cylinders and spheres only: shapes with
     known closest points, normals and areas, for the geometry and contact tests. Link lengths
     and masses are of a small industrial arm; the inertias are those of the collision solids.
     Written for sensorless (MIT OR Apache-2.0). -->
<robot name="primitive_arm">
  <link name="base">
    <collision>
      <origin xyz="0 0 0.05"/>
      <geometry><cylinder radius="0.1" length="0.1"/></geometry>
    </collision>
  </link>

  <link name="shoulder">
    <inertial>
      <origin xyz="0 0 0.1"/>
      <mass value="4"/>
      <inertia ixx="0.0233" iyy="0.0233" izz="0.0200" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.1"/>
      <geometry><cylinder radius="0.1" length="0.2"/></geometry>
    </collision>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="shoulder"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="150" velocity="2"/>
  </joint>

  <link name="upper_arm">
    <inertial>
      <origin xyz="0.2 0 0"/>
      <mass value="5"/>
      <inertia ixx="0.0104" iyy="0.0719" izz="0.0719" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.2 0 0"/>
      <geometry><box size="0.4 0.1 0.1"/></geometry>
    </collision>
    <collision>
      <geometry><sphere radius="0.08"/></geometry>
    </collision>
  </link>
  <joint name="j2" type="revolute">
    <parent link="shoulder"/><child link="upper_arm"/>
    <origin xyz="0 0 0.2" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="150" velocity="2"/>
  </joint>

  <link name="forearm">
    <inertial>
      <origin xyz="0.175 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.0024" iyy="0.0318" izz="0.0318" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.175 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.35"/></geometry>
    </collision>
  </link>
  <joint name="j3" type="revolute">
    <parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0.4 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="80" velocity="2"/>
  </joint>

  <link name="wrist1">
    <inertial>
      <mass value="1"/>
      <inertia ixx="0.0016" iyy="0.0016" izz="0.0016" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
  </link>
  <joint name="j4" type="revolute">
    <parent link="forearm"/><child link="wrist1"/>
    <origin xyz="0.35 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="30" velocity="3"/>
  </joint>

  <link name="wrist2">
    <inertial>
      <origin xyz="0.05 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.0006" iyy="0.0010" izz="0.0010" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.05 0 0"/>
      <geometry><box size="0.1 0.07 0.07"/></geometry>
    </collision>
  </link>
  <joint name="j5" type="revolute">
    <parent link="wrist1"/><child link="wrist2"/>
    <origin xyz="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="30" velocity="3"/>
  </joint>

  <link name="flange">
    <inertial>
      <origin xyz="0.02 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0002" iyy="0.0002" izz="0.0002" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.02 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.035" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="j6" type="continuous">
    <parent link="wrist2"/><child link="flange"/>
    <origin xyz="0.1 0 0"/><axis xyz="1 0 0"/>
  </joint>

  <!-- a tool welded to the flange: its shape merges into the flange's body -->
  <link name="tool">
    <inertial>
      <origin xyz="0.05 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0001" iyy="0.0002" izz="0.0002" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.05 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
  <joint name="tool_weld" type="fixed">
    <parent link="flange"/><child link="tool"/>
    <origin xyz="0.04 0 0" rpy="0 0 1.5707963267948966"/>
  </joint>
</robot>
