<?xml version="1.0"?>
<!-- A three-joint arm for the import tests: a fixed tool link at the tip and a camera on a fixed
     joint off the chain, each merged into the link it hangs from. Written for this project. -->
<robot name="arm3">
  <link name="world"/>
  <link name="base_link">
    <inertial><origin xyz="0 0 0.05"/><mass value="4.0"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><cylinder radius="0.06" length="0.1"/></geometry></visual>
  </link>
  <link name="shoulder">
    <inertial><origin xyz="0 -0.002 0.03" rpy="0 0 0"/><mass value="3.7"/>
      <inertia ixx="0.0103" iyy="0.0103" izz="0.0067" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="upper_arm">
    <inertial><origin xyz="-0.21 0 0.11" rpy="0 1.5707963267948966 0"/><mass value="8.0"/>
      <inertia ixx="0.134" iyy="0.134" izz="0.0151" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="forearm">
    <inertial><origin xyz="-0.24 0 0.027" rpy="0 1.5707963267948966 0"/><mass value="2.8"/>
      <inertia ixx="0.0312" iyy="0.0312" izz="0.0041" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="camera">
    <inertial><origin xyz="0.01 0 0.02"/><mass value="0.3"/>
      <inertia ixx="0.0002" iyy="0.0003" izz="0.0002" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="tool0"/>
  <joint name="world_joint" type="fixed"><parent link="world"/><child link="base_link"/></joint>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/><child link="shoulder"/>
    <origin xyz="0 0 0.1625" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283" upper="6.283" effort="150" velocity="3.14"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder"/><child link="upper_arm"/>
    <origin xyz="0 0 0" rpy="1.570796327 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283" upper="6.283" effort="150" velocity="3.14"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="150" velocity="3.14"/>
  </joint>
  <joint name="camera_joint" type="fixed">
    <parent link="upper_arm"/><child link="camera"/><origin xyz="-0.2 0.05 0.1" rpy="0 0.3 0"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="forearm"/><child link="tool0"/><origin xyz="-0.3922 0 0.1333" rpy="0 0 0"/>
  </joint>
</robot>
