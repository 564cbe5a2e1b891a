<?xml version="1.0"?>
<!-- An example arm with TWO flexible links and a prismatic axis: a lift (prismatic z), a yaw
     joint, a shoulder and an elbow (about y), an aluminium upper arm (tube 0.03/0.027 m, 1.2 m)
     and forearm (tube 0.02/0.018 m, 1.0 m), both flexible (flexible.yaml), and a tool frame at
     the end of the forearm. The flexible links' inertials are the rigid beams' (rho A L, the
     rotary inertias of the tube), for tools that read the URDF alone. SI units. -->
<robot name="two_flexible_links">
  <link name="base"/>
  <joint name="lift" type="prismatic">
    <parent link="base"/>
    <child link="carriage"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.5" effort="5000" velocity="1"/>
  </joint>
  <link name="carriage">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/>
    </inertial>
  </link>
  <joint name="yaw" type="revolute">
    <parent link="carriage"/>
    <child link="turret"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159265358979" upper="3.14159265358979" effort="500" velocity="3"/>
  </joint>
  <link name="turret">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.012" ixy="0.001" ixz="0" iyy="0.011" iyz="0" izz="0.008"/>
    </inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="turret"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.6" upper="1.6" effort="500" velocity="3"/>
  </joint>
  <link name="upper_arm">
    <inertial>
      <origin xyz="0.6 0 0" rpy="0 0 0"/>
      <mass value="1.7405679937948892"/>
      <inertia ixx="0.0014176926309459365" ixy="0" ixz="0" iyy="0.20957700557085968" iyz="0" izz="0.20957700557085968"/>
    </inertial>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="1.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.5" upper="2.5" effort="200" velocity="3"/>
  </joint>
  <link name="forearm">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="0.644654812516626"/>
      <inertia ixx="0.00023336504213101856" ixy="0" ixz="0" iyy="0.053837916897451016" iyz="0" izz="0.053837916897451016"/>
    </inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="forearm"/>
    <child link="tool"/>
    <origin xyz="1.0 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
  <link name="tool">
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
</robot>
