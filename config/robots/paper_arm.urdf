<?xml version="1.0"?>
<!--
  The paper's two-link arm with an end effector (eq. 1, 28-32, Table 2; Slotine & Li as ported
  by Liu) as a URDF, for pinocchio and the 3D view (doc/robots.md).

  The arm moves in the x-y plane of base_link, both joints turn about z, gravity acts along
  base_link's -y: the fixed joint world -> base_link turns the arm's plane upright
  (rpy = 90 deg about x), so the usual world gravity (0, 0, -9.81) is -y for the arm.

  Table 2: m1 = 1 kg, l1 = 1 m, I1 = 1/12 kg m^2 (about link 1's centre of mass at lc1 = 0.5 m),
  me = 3 kg, lce = 1 m, Ie = 0.4 kg m^2, delta_e = 0.
  Link 1: centre of mass at x = -0.25 m with Izz = 13/48 kg m^2 about it, so that
  Izz + m1 x^2 = I1 + m1 lc1^2 = 1/3 kg m^2 (M of eq. 28 and C dq of eq. 29 are unchanged) and
  m1 x + me l1 = 2.75 kg m = (rho1 - rho2 + e1): the joint-1 gravity coefficient of eq. 30.
  Eq. 30 is not first principles: with link 1's geometric centre of mass (x = +0.5 m) gravity
  on joint 1 at q = 0 would be (0.5 + 3 + 3) 9.81 = 63.765 N m instead of eq. 30's
  (2.75 + 3) 9.81 = 56.4075 N m (test/test_robot_models.py checks both numbers).
  The end effector: me at lce = 1 m along link 2, Ie about it.
  Limits: effort 400 / 200 N m (the default torque limit, arm/limits.py); the paper states no
  position or velocity limit: +/- 1e5 rad and 1e3 rad/s, the fault bounds of arm/limits.py.
  <dynamics friction> is the Coulomb friction f = 2 N m of eq. 31 (no viscous damping).
-->
<robot name="paper_arm">
  <link name="world"/>
  <joint name="base_joint" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="base_link">
    <visual>
      <geometry><cylinder radius="0.08" length="0.1"/></geometry>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-100000" upper="100000" effort="400" velocity="1000"/>
    <dynamics damping="0" friction="2"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="-0.25 0 0" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.2708333333333333" ixy="0" ixz="0"
               iyy="0.2708333333333333" iyz="0" izz="0.2708333333333333"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1 0.05 0.05"/></geometry>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-100000" upper="100000" effort="200" velocity="1000"/>
    <dynamics damping="0" friction="2"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="1 0 0" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.4" ixy="0" ixz="0" iyy="0.4" iyz="0" izz="0.4"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1 0.05 0.05"/></geometry>
    </visual>
    <visual>
      <origin xyz="1 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.1"/></geometry>
    </visual>
  </link>
</robot>
