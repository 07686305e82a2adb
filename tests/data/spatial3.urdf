<?xml version="1.0"?>
<!-- A spatial test arm: tilted and unaligned axes, a prismatic joint and off-axis
     inertias, so that every term of the chain code is exercised against pinocchio. -->
<robot name="spatial3">
  <link name="base"/>
  <link name="a">
    <inertial><origin xyz="0.1 0.02 0.05" rpy="0.1 0.2 0.3"/><mass value="3.0"/>
      <inertia ixx="0.03" ixy="0.001" ixz="0.002" iyy="0.04" iyz="0.003" izz="0.05"/></inertial>
  </link>
  <link name="b">
    <inertial><origin xyz="0.2 -0.01 0.0" rpy="0 0.4 0"/><mass value="2.0"/>
      <inertia ixx="0.02" ixy="0.0" ixz="0.001" iyy="0.03" iyz="0.0" izz="0.025"/></inertial>
  </link>
  <link name="c">
    <inertial><origin xyz="0.0 0.05 0.1" rpy="0 0 0"/><mass value="1.0"/>
      <inertia ixx="0.01" ixy="0.0" ixz="0.0" iyy="0.012" iyz="0.0" izz="0.008"/></inertial>
  </link>
  <link name="tip"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="a"/><origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="50"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="a"/><child link="b"/><origin xyz="0.1 0 0.1" rpy="0.3 0 0.2"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-2" upper="2" velocity="2" effort="40"/>
  </joint>
  <joint name="j3" type="prismatic">
    <parent link="b"/><child link="c"/><origin xyz="0.3 0 0" rpy="0 0.5 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.3" velocity="1" effort="100"/>
  </joint>
  <joint name="tip" type="fixed">
    <parent link="c"/><child link="tip"/><origin xyz="0.05 0 0.02" rpy="0 0 0.1"/>
  </joint>
</robot>
