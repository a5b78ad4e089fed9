<?xml version="1.0"?>
<!--
  The planar 2-link arm of fjedr.rigid.Planar2Link with the values of
  models/two_link_planar.toml: both joint axes along y, both links along -z at
  theta = 0 (hanging down), joint 2 at the end of link 1 so theta[2] is relative.
  Only iyy enters the planar dynamics; ixx/izz are chosen to keep each tensor
  positive definite and physically realisable.
-->
<robot name="planar_2link">
  <link name="base"/>

  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="50" velocity="10"/>
  </joint>

  <link name="link1">
    <!-- m1 = 1.0 kg, lc1 = 0.15 m, I1 = 7.5e-3 kg*m^2 -->
    <inertial>
      <origin xyz="0 0 -0.15" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="7.5e-3" ixy="0" ixz="0" iyy="7.5e-3" iyz="0" izz="1.0e-4"/>
    </inertial>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <!-- l1 = 0.30 m -->
    <origin xyz="0 0 -0.30" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="50" velocity="10"/>
  </joint>

  <link name="link2">
    <!-- m2 = 0.6 kg, lc2 = 0.125 m, I2 = 3.125e-3 kg*m^2 -->
    <inertial>
      <origin xyz="0 0 -0.125" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="3.125e-3" ixy="0" ixz="0" iyy="3.125e-3" iyz="0" izz="5.0e-5"/>
    </inertial>
  </link>
</robot>
