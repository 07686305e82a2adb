<?xml version="1.0"?>
<!-- A planar 3R arm in the x-y plane (links 0.5, 0.4, 0.3 m), joints about z:
     with a position-only task in the plane it has one redundant degree of freedom,
     so a null-space term can change its manipulability (report Section 5). -->
<robot name="planar3r">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0.25 0 0" rpy="0 0 0"/><mass value="4.0"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.0833" iyz="0" izz="0.0833"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.2 0 0" rpy="0 0 0"/><mass value="3.0"/>
      <inertia ixx="0.0015" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="0.04"/></inertial>
  </link>
  <link name="link3">
    <inertial><origin xyz="0.15 0 0" rpy="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.015" iyz="0" izz="0.015"/></inertial>
  </link>
  <link name="tool"/>
  <joint name="q1" type="revolute">
    <parent link="base"/><child link="link1"/><origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" velocity="3.0" effort="100.0"/>
  </joint>
  <joint name="q2" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="0.5 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="60.0"/>
  </joint>
  <joint name="q3" type="revolute">
    <parent link="link2"/><child link="link3"/><origin xyz="0.4 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" velocity="3.0" effort="30.0"/>
  </joint>
  <joint name="tool" type="fixed">
    <parent link="link3"/><child link="tool"/><origin xyz="0.3 0 0" rpy="0 0 0"/>
  </joint>
</robot>
