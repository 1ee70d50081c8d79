<?xml version="1.0"?>
<!-- The planar 2-link arm of the qilc presets (docs/design.md#the-papers-simulations; the paper gives no parameter table):
     m1 = m2 = 1 kg, l1 = l2 = 1 m, centres of mass at lc1 = lc2 = 0.5 m, I1 = I2 = 1/12 kg·m²
     about the centres of mass. The arm moves in the x-y plane of `base`, whose y axis points up:
     `base` is mounted on `world` turned by +90° about x, so URDF's gravity (−z of `world`) acts
     along −y of `base`, and q1 is measured from the horizontal, q2 relative to link 1 — the
     convention of qilc's TwoLinkArm. Chain: root `world`, tip `link2`. -->
<robot name="two_link">
  <link name="world"/>
  <link name="base"/>
  <joint name="mount" type="fixed">
    <parent link="world"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.08333333333333333" iyz="0" izz="0.08333333333333333"/>
    </inertial>
  </link>
  <joint name="joint1" type="continuous">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.08333333333333333" iyz="0" izz="0.08333333333333333"/>
    </inertial>
  </link>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
</robot>
