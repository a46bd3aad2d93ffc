<?xml version="1.0"?>
<!-- KUKA KR 16-2: joint chain of ROS-Industrial kuka_experimental kuka_kr16_support/urdf/kr16_2_macro.xacro
     (xacro expanded by hand: lengths in metres, angles in radians = radians(deg) of the macro).
     Joint values equal the controller axis values A1..A6; tool0 is KUKA FLANGE. -->
<robot name="kr16_2">
  <link name="base_link"/>
  <link name="link_1"/>
  <link name="link_2"/>
  <link name="link_3"/>
  <link name="link_4"/>
  <link name="link_5"/>
  <link name="link_6"/>
  <link name="flange"/>
  <link name="tool0"/>
  <joint name="joint_a1" type="revolute">
    <origin xyz="0 0 0.675" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="link_1"/>
    <axis xyz="0 0 -1"/>
    <!-- -185 .. 185 deg, 156 deg/s -->
    <limit lower="-3.2288591161895095" upper="3.2288591161895095" effort="0" velocity="2.722713633111154"/>
  </joint>
  <joint name="joint_a2" type="revolute">
    <origin xyz="0.26 0 0" rpy="0 0 0"/>
    <parent link="link_1"/>
    <child link="link_2"/>
    <axis xyz="0 1 0"/>
    <!-- -155 .. 35 deg, 156 deg/s -->
    <limit lower="-2.705260340591211" upper="0.6108652381980153" effort="0" velocity="2.722713633111154"/>
  </joint>
  <joint name="joint_a3" type="revolute">
    <origin xyz="0.68 0 0" rpy="0 0 0"/>
    <parent link="link_2"/>
    <child link="link_3"/>
    <axis xyz="0 1 0"/>
    <!-- -130 .. 154 deg, 156 deg/s -->
    <limit lower="-2.2689280275926285" upper="2.6878070480712677" effort="0" velocity="2.722713633111154"/>
  </joint>
  <joint name="joint_a4" type="revolute">
    <origin xyz="0.67 0 -0.035" rpy="0 0 0"/>
    <parent link="link_3"/>
    <child link="link_4"/>
    <axis xyz="-1 0 0"/>
    <!-- -350 .. 350 deg, 330 deg/s -->
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" effort="0" velocity="5.759586531581287"/>
  </joint>
  <joint name="joint_a5" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="link_4"/>
    <child link="link_5"/>
    <axis xyz="0 1 0"/>
    <!-- -130 .. 130 deg, 330 deg/s -->
    <limit lower="-2.2689280275926285" upper="2.2689280275926285" effort="0" velocity="5.759586531581287"/>
  </joint>
  <joint name="joint_a6" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="link_5"/>
    <child link="link_6"/>
    <axis xyz="-1 0 0"/>
    <!-- -350 .. 350 deg, 615 deg/s -->
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" effort="0" velocity="10.733774899765127"/>
  </joint>
  <joint name="joint_a6-flange" type="fixed">
    <origin xyz="0.158 0 0" rpy="0 0 0"/>
    <parent link="link_6"/>
    <child link="flange"/>
  </joint>
  <!-- KUKA FLANGE: the flange frame rotated +90 deg about Y, +Z out of the flange. -->
  <joint name="flange-tool0" type="fixed">
    <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
    <parent link="flange"/>
    <child link="tool0"/>
  </joint>
</robot>
