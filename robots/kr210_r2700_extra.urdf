<?xml version="1.0"?>
<!-- KUKA KR 210 R2700 extra: joint chain of ROS-Industrial kuka_experimental kuka_kr210_support/urdf/kr210r2700extra_macro.xacro
     (xacro expanded by hand: lengths in metres, angles in radians = radians(deg) of the macro).
     Joint values equal the controller axis values A1..A6; tool0 is KUKA FLANGE. -->
<robot name="kr210_r2700_extra">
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
    <!-- -185 .. 185 deg, 123 deg/s -->
    <limit lower="-3.2288591161895095" upper="3.2288591161895095" effort="0" velocity="2.1467549799530254"/>
  </joint>
  <joint name="joint_a2" type="revolute">
    <origin xyz="0.35 0 0" rpy="0 0 0"/>
    <parent link="link_1"/>
    <child link="link_2"/>
    <axis xyz="0 1 0"/>
    <!-- -140 .. -5 deg, 115 deg/s -->
    <limit lower="-2.443460952792061" upper="-0.08726646259971647" effort="0" velocity="2.007128639793479"/>
  </joint>
  <joint name="joint_a3" type="revolute">
    <origin xyz="1.15 0 0" rpy="0 0 0"/>
    <parent link="link_2"/>
    <child link="link_3"/>
    <axis xyz="0 1 0"/>
    <!-- -120 .. 155 deg, 112 deg/s -->
    <limit lower="-2.0943951023931953" upper="2.705260340591211" effort="0" velocity="1.9547687622336491"/>
  </joint>
  <joint name="joint_a4" type="revolute">
    <origin xyz="0 0 -0.041" rpy="0 0 0"/>
    <parent link="link_3"/>
    <child link="link_4"/>
    <axis xyz="-1 0 0"/>
    <!-- -350 .. 350 deg, 179 deg/s -->
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" effort="0" velocity="3.12413936106985"/>
  </joint>
  <joint name="joint_a5" type="revolute">
    <origin xyz="1.2 0 0" rpy="0 0 0"/>
    <parent link="link_4"/>
    <child link="link_5"/>
    <axis xyz="0 1 0"/>
    <!-- -125 .. 125 deg, 172 deg/s -->
    <limit lower="-2.181661564992912" upper="2.181661564992912" effort="0" velocity="3.001966313430247"/>
  </joint>
  <joint name="joint_a6" type="revolute">
    <origin xyz="0.215 0 0" rpy="0 0 0"/>
    <parent link="link_5"/>
    <child link="link_6"/>
    <axis xyz="-1 0 0"/>
    <!-- -350 .. 350 deg, 219 deg/s -->
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" effort="0" velocity="3.822271061867582"/>
  </joint>
  <joint name="joint_a6-flange" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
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
