<?xml version="1.0"?>
<!-- Kane, Ryan and Banerjee (1987), "Dynamics of a cantilever beam attached to a moving base":
     a 10 m beam clamped to a hub that spins about the vertical axis; no gravity. The beam's
     inertial is the rigid beam's (rho A L = 12 kg, m L^2 / 12 about y and z at mid-length), for
     tools that read the URDF alone; flexible.yaml gives its stiffness. -->
<robot name="spin_up_beam">
  <link name="base"/>
  <joint name="hub" type="continuous">
    <parent link="base"/>
    <child link="beam"/>
    <axis xyz="0 0 1"/>
    <limit effort="100000" velocity="10"/>
  </joint>
  <link name="beam">
    <inertial>
      <origin xyz="5 0 0" rpy="0 0 0"/>
      <mass value="12"/>
      <inertia ixx="1e-9" ixy="0" ixz="0" iyy="100" iyz="0" izz="100"/>
    </inertial>
  </link>
  <joint name="tip_joint" type="fixed">
    <parent link="beam"/>
    <child link="tip"/>
    <origin xyz="10 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
