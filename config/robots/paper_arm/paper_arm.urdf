<?xml version="1.0"?>
<!-- The manipulator of Adamiec-Wojcik (2010), section 2, fig. 1: the rigid chain. SI units.
     Link 3 is flexible: flexible.yaml (next to this file) gives its beam data; its inertial below
     is the rigid beam's (rho A L, a box 0.06/0.0598 m of steel, 2.5 m), for tools that read the
     URDF alone. The inertials are the paper's data: column 14.8 kg as given (inertia of its tube
     scaled to that mass), link 2 and link 4 steel boxes (0.06/0.0598 m, 1.0 m; 0.1/0.08 m, 0.6 m).
     Frames: x along each link; theta2 and theta3 rotate about -y (positive raises the arm); the
     wrist theta4z, theta4y, theta4x is chained through the frame links wrist_z and wrist_y, which
     carry tiny inertials (1e-12 kg, 1e-14 kg m^2) only so that MuJoCo accepts them as moving
     bodies (their effect on any figure is below 1e-12 relative). P is the end of link 4. -->
<robot name="paper_arm">
  <link name="base"/>
  <joint name="theta1" type="continuous">
    <parent link="base"/>
    <child link="column"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="10000" velocity="10"/>
  </joint>
  <link name="column">
    <inertial>
      <origin xyz="0 0 0.29" rpy="0 0 0"/>
      <mass value="14.8"/>
      <inertia ixx="0.42414333333333326" ixy="0" ixz="0" iyy="0.42414333333333326" iyz="0" izz="0.0185"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.29" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.58"/></geometry>
    </visual>
  </link>
  <joint name="theta2" type="revolute">
    <parent link="column"/>
    <child link="link2"/>
    <origin xyz="0 0 0.58" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159265358979" upper="3.14159265358979" effort="10000" velocity="10"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="0.18691195999999963"/>
      <inertia ixx="0.0002235479502397311" ixy="0" ixz="0" iyy="0.0156877706417865" iyz="0" izz="0.0156877706417865"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 0.06 0.06"/></geometry>
    </visual>
  </link>
  <joint name="theta3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159265358979" upper="3.14159265358979" effort="10000" velocity="10"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="1.25 0 0" rpy="0 0 0"/>
      <mass value="0.4672798999999991"/>
      <inertia ixx="0.0005588698755993278" ixy="0" ixz="0" iyy="0.24365438285446583" iyz="0" izz="0.24365438285446583"/>
    </inertial>
    <visual>
      <origin xyz="1.25 0 0" rpy="0 0 0"/>
      <geometry><box size="2.5 0.06 0.06"/></geometry>
    </visual>
  </link>
  <joint name="theta4z" type="revolute">
    <parent link="link3"/>
    <child link="wrist_z"/>
    <origin xyz="2.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318530717959" upper="6.28318530717959" effort="10000" velocity="10"/>
  </joint>
  <link name="wrist_z">
    <inertial>
      <mass value="1e-12"/>
      <inertia ixx="1e-14" ixy="0" ixz="0" iyy="1e-14" iyz="0" izz="1e-14"/>
    </inertial>
  </link>
  <joint name="theta4y" type="revolute">
    <parent link="wrist_z"/>
    <child link="wrist_y"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.28318530717959" upper="6.28318530717959" effort="10000" velocity="10"/>
  </joint>
  <link name="wrist_y">
    <inertial>
      <mass value="1e-12"/>
      <inertia ixx="1e-14" ixy="0" ixz="0" iyy="1e-14" iyz="0" izz="1e-14"/>
    </inertial>
  </link>
  <joint name="theta4x" type="revolute">
    <parent link="wrist_y"/>
    <child link="link4"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-6.28318530717959" upper="6.28318530717959" effort="10000" velocity="10"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0.3 0 0" rpy="0 0 0"/>
      <mass value="16.850160000000006"/>
      <inertia ixx="0.04605710400000001" ixy="0" ixz="0" iyy="0.5285333520000002" iyz="0" izz="0.5285333520000002"/>
    </inertial>
    <visual>
      <origin xyz="0.3 0 0" rpy="0 0 0"/>
      <geometry><box size="0.6 0.1 0.1"/></geometry>
    </visual>
  </link>
  <joint name="P_joint" type="fixed">
    <parent link="link4"/>
    <child link="P"/>
    <origin xyz="0.6 0 0" rpy="0 0 0"/>
  </joint>
  <link name="P"/>
</robot>
