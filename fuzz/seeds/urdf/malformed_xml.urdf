<?xml version="1.0"?>
<!-- Not well-formed XML: the <link name="link1"> element is never closed (</robot> comes first). -->
<robot name="malformed_xml">
  <link name="base"/>
  <link name="link1">
    <inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/>
  </joint>
</robot>
