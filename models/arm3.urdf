<?xml version="1.0"?>
<!--
  3-DOF serial arm of revolute joints for the FJEDR plant "arm3" (see arm3.toml).

  Joint 1 base_yaw       about z (vertical), at the top of the fixed pedestal.
  Joint 2 shoulder_pitch about y, 0.12 m out from the yaw axis along the turret.
  Joint 3 elbow_pitch    about y, 0.35 m below the shoulder along the upper arm.

  Gravity acts along -z.  At theta = 0 both arm links hang straight down (-z), a
  stable equilibrium of the pitch joints; the yaw joint carries no gravity torque at
  any configuration.  The 0.12 m shoulder offset keeps the hanging arm away from the
  yaw axis: the yaw inertia is 0.0217 kg*m^2 hanging down and never below 0.0095 kg*m^2
  (upper arm folded up over the yaw axis), to which the rotor adds 0.039 kg*m^2.
  The smallest eigenvalue of D(theta) over all configurations is 0.0067 kg*m^2, at
  theta = 0 (shoulder and elbow swinging against each other); the largest is 0.30.

  Link masses and inertias are computed from the parts listed in each link
  (aluminium 2700 kg/m^3; thin-walled tubes I_axial = m (ro^2 + ri^2) / 2,
  I_transverse = m (3 (ro^2 + ri^2) + L^2) / 12; solid cylinders and a solid sphere
  for motors and payload), combined about the link centre of mass with the
  parallel-axis theorem.  Each tensor is diagonal in the link frame and satisfies
  the triangle inequalities (positive definite, physically realisable).
  The motor rotors' own inertia is NOT in these links: it is J in arm3.toml.
-->
<robot name="arm3">

  <link name="pedestal">
    <!-- Fixed to the world; its inertia never enters D(theta). -->
    <inertial>
      <origin xyz="0 0 -0.10" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.0125" ixy="0" ixz="0" iyy="0.0125" iyz="0" izz="0.006"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.10" rpy="0 0 0"/>
      <geometry><cylinder radius="0.063" length="0.20"/></geometry>
    </visual>
  </link>

  <joint name="base_yaw" type="revolute">
    <parent link="pedestal"/>
    <child link="turret"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- effort: 100:1 gearbox output, 3 A continuous x 2.3 N*m/A -->
    <limit lower="-2.9" upper="2.9" effort="7.0" velocity="3.0"/>
  </joint>

  <link name="turret">
    <!--
      tube 0.12 m, OD 50 mm, wall 3 mm, along +x from the yaw axis: 0.1435 kg at x = 0.06
      yaw gearbox output flange, disc r = 40 mm, 10 mm thick:       0.15 kg   at x = 0
      shoulder motor + 160:1 gearbox, cylinder r = 21 mm, 120 mm long, axis y:
                                                                     0.45 kg   at x = 0.12
      total 0.7435 kg, centre of mass x = 0.0842 m
    -->
    <inertial>
      <origin xyz="0.084209 0 0" rpy="0 0 0"/>
      <mass value="0.743521"/>
      <inertia ixx="7.3044e-4" ixy="0" ixz="0" iyy="2.09673e-3" iyz="0" izz="2.64586e-3"/>
    </inertial>
    <visual>
      <origin xyz="0.06 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.025" length="0.12"/></geometry>
    </visual>
    <visual>
      <origin xyz="0.12 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.021" length="0.12"/></geometry>
    </visual>
  </link>

  <joint name="shoulder_pitch" type="revolute">
    <parent link="turret"/>
    <child link="upper_arm"/>
    <origin xyz="0.12 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <!-- effort: 160:1 gearbox output, 3 A continuous x 3.7 N*m/A -->
    <limit lower="-2.6" upper="2.6" effort="11.0" velocity="2.0"/>
  </joint>

  <link name="upper_arm">
    <!--
      tube 0.35 m, OD 40 mm, wall 2 mm, along -z:                    0.2256 kg at z = -0.175
      elbow motor + 100:1 gearbox, cylinder r = 18 mm, 100 mm long, axis y:
                                                                     0.30 kg   at z = -0.35
      total 0.5256 kg, centre of mass z = -0.2749 m
    -->
    <inertial>
      <origin xyz="0 0 -0.27488" rpy="0 0 0"/>
      <mass value="0.525629"/>
      <inertia ixx="6.56222e-3" ixy="0" ixz="0" iyy="6.33652e-3" iyz="0" izz="3.5598e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.020" length="0.35"/></geometry>
    </visual>
  </link>

  <joint name="elbow_pitch" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0 0 -0.35" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <!-- effort: 100:1 gearbox output, 1.2 A continuous x 2.1 N*m/A -->
    <limit lower="-2.6" upper="2.6" effort="2.5" velocity="4.0"/>
  </joint>

  <link name="forearm">
    <!--
      tube 0.30 m, OD 30 mm, wall 2 mm, along -z:                    0.1425 kg at z = -0.15
      tool / payload, solid sphere r = 40 mm:                        0.25 kg   at z = -0.30
      total 0.3925 kg, centre of mass z = -0.2455 m
    -->
    <inertial>
      <origin xyz="0 0 -0.245541" rpy="0 0 0"/>
      <mass value="0.392503"/>
      <inertia ixx="3.28503e-3" ixy="0" ixz="0" iyy="3.28503e-3" iyz="0" izz="1.8807e-4"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.15" rpy="0 0 0"/>
      <geometry><cylinder radius="0.015" length="0.30"/></geometry>
    </visual>
    <visual>
      <origin xyz="0 0 -0.30" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </visual>
  </link>

</robot>
