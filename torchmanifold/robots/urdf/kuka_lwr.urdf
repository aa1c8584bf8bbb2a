<?xml version="1.0"?>
<!--
  kuka: KUKA LWR-III / LWR 4 kinematics (torchmanifold, paper section VI).

  Kinematics follow the public datasheet: 7 revolute joints whose axes alternate z, y, z, y, z, y, z;
  joint 1 about z at the base, joint 2 about y 0.3105 m above the base, joint 4 about y 0.40 m above
  joint 2, joint 6 about y 0.39 m above joint 4 and the flange frame "tip" 0.078 m above joint 6.
  Joints 3, 5 and 7 (about z) sit on the way (their position along z does not change the kinematics):
  joint 3 0.20 m above joint 2, joint 5 0.195 m above joint 4, joint 7 at the wrist centre (joint 6).
  At q = 0 the arm points straight up: tip at (0, 0, 1.1785) with identity rotation.
  Joint limits: +-170, +-120, +-170, +-120, +-170, +-120, +-170 degrees.

  Masses are APPROXIMATE (plausible per-link values summing to 14.7 kg, near the datasheet's ~15 kg;
  the base is bolted down and carries no mass); each link's centre of mass is at the middle of the
  segment from its joint to the next joint (the flange link: middle of wrist centre -> flange), and
  inertias are those of solid cylinders of radius 0.06 m. Use them for rough CoM/gravity terms only.
  Root link "base", tip link "tip".
-->
<robot name="kuka_lwr">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0 0 0.15525" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.0241223" ixy="0" ixz="0" iyy="0.0241223" iyz="0" izz="0.00486"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.01143" ixy="0" ixz="0" iyy="0.01143" iyz="0" izz="0.00486"/>
    </inertial>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.0105833" ixy="0" ixz="0" iyy="0.0105833" iyz="0" izz="0.0045"/>
    </inertial>
  </link>
  <link name="link4">
    <inertial>
      <origin xyz="0 0 0.0975" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.0101719" ixy="0" ixz="0" iyy="0.0101719" iyz="0" izz="0.0045"/>
    </inertial>
  </link>
  <link name="link5">
    <inertial>
      <origin xyz="0 0 0.0975" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0081375" ixy="0" ixz="0" iyy="0.0081375" iyz="0" izz="0.0036"/>
    </inertial>
  </link>
  <link name="link6">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.00221667" ixy="0" ixz="0" iyy="0.00221667" iyz="0" izz="0.0036"/>
    </inertial>
  </link>
  <link name="link7">
    <inertial>
      <origin xyz="0 0 0.039" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0004221" ixy="0" ixz="0" iyy="0.0004221" iyz="0" izz="0.00054"/>
    </inertial>
  </link>
  <link name="tip"/>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0.0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="176" velocity="1.9"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.3105" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="176" velocity="1.9"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="176" velocity="1.9"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="176" velocity="1.9"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0.195" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="176" velocity="1.9"/>
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0.195" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" effort="176" velocity="1.9"/>
  </joint>
  <joint name="joint7" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0 0 0.0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="176" velocity="1.9"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="link7"/>
    <child link="tip"/>
    <origin xyz="0 0 0.078" rpy="0 0 0"/>
  </joint>
</robot>
