<?xml version="1.0"?>
<!--
  arm3: planar 3-link arm (torchmanifold, paper section V).

  Three revolute joints about z, links of l = 1/3 m along x, so with q = (q1, q2, q3):
    x = l (cos q1 + cos(q1+q2) + cos(q1+q2+q3)),  y = l (sin q1 + sin(q1+q2) + sin(q1+q2+q3)),  z = 0.
  Root link "base", tip frame "tip" at the end of link 3.
  Joint limits are +-pi (the full circle; the paper does not bound the joints).
  Each link is a 1 kg slender rod with its centre of mass at its midpoint
  (inertia m l^2 / 12 about the transverse axes), so the CoM at q = 0 is (0.5, 0, 0).
-->
<robot name="arm3">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.16666666666666666 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="0.009259259259259259" iyz="0" izz="0.009259259259259259"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.16666666666666666 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="0.009259259259259259" iyz="0" izz="0.009259259259259259"/>
    </inertial>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0.16666666666666666 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="0.009259259259259259" iyz="0" izz="0.009259259259259259"/>
    </inertial>
  </link>
  <link name="tip"/>

  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="10" velocity="3"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.3333333333333333 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="10" velocity="3"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.3333333333333333 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="10" velocity="3"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="link3"/>
    <child link="tip"/>
    <origin xyz="0.3333333333333333 0 0" rpy="0 0 0"/>
  </joint>
</robot>
