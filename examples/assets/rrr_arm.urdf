<?xml version="1.0"?>
<!--
  rrr_arm: a MADE-UP 3-joint spatial teaching arm (it models no real robot).

  Kinematics (all angles zero = arm stretched horizontally along +x):
    base_yaw  revolute about z at the base origin
    shoulder  revolute about y, 0.30 m above the base (top of the column)
    elbow     revolute about y, 0.30 m along the upper arm
    tip       fixed frame 0.30 m along the forearm (the contact point / end-effector)

  Links are uniform solid cylinders along their own axis; the inertias are
  I_axial = m r^2 / 2 and I_transverse = m (3 r^2 + L^2) / 12 about the centre of mass:
    column     m = 3.0 kg, r = 0.05 m, L = 0.30 m (along z)
    upper_arm  m = 2.0 kg, r = 0.04 m, L = 0.30 m (along x)
    forearm    m = 1.0 kg, r = 0.03 m, L = 0.30 m (along x)
  Positive shoulder/elbow angles (right-handed about +y) turn the arm downwards.
-->
<robot name="rrr_arm">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/>
    </inertial>
  </link>

  <joint name="base_yaw" type="revolute">
    <parent link="base_link"/>
    <child link="column"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="50" velocity="3.0"/>
  </joint>

  <link name="column">
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.02437" ixy="0" ixz="0" iyy="0.02437" iyz="0" izz="0.00375"/>
    </inertial>
  </link>

  <joint name="shoulder" type="revolute">
    <parent link="column"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0.30" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="50" velocity="3.0"/>
  </joint>

  <link name="upper_arm">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.00160" ixy="0" ixz="0" iyy="0.01580" iyz="0" izz="0.01580"/>
    </inertial>
  </link>

  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0.30 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" effort="30" velocity="3.0"/>
  </joint>

  <link name="forearm">
    <inertial>
      <origin xyz="0.15 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.00045" ixy="0" ixz="0" iyy="0.00772" iyz="0" izz="0.00772"/>
    </inertial>
  </link>

  <!-- the end-effector: a massless frame at the forearm's end -->
  <joint name="tip_joint" type="fixed">
    <parent link="forearm"/>
    <child link="tip"/>
    <origin xyz="0.30 0 0" rpy="0 0 0"/>
  </joint>

  <link name="tip"/>
</robot>
