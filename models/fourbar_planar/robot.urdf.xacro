<?xml version="1.0"?>
<!--
  fourbar_planar: a planar crank-rocker four-bar in the x-y plane (all joint axes +z), as an
  open tree plus one revolute loop closure (robot.yaml). Gravity is in the plane, along -y
  (robot.yaml `gravity`). Crank O-A (actuated pivot at O = origin), coupler A-B, rocker D-B
  (pivot at D = (d, 0, 0)); the loop is closed at the pin B between the coupler's tip frame
  (coupler_tip, C_A) and the rocker's tip frame (rocker_tip, C_B), whose z axes are the pin axis.

  Every physical value is a plain-number xacro property below (unit, source); the analytical
  model (fourbar_analytic.py) reads the same properties. The link frames: x along the link
  (from its pivot to its far pin), z = the joint axis; each link's CoM is at (com_x, com_y, 0)
  in its frame, the inertia is about the CoM in the link axes (principal). Grashof crank-rocker:
  s + l = a + b = 0.45 m < p + q = d + c = 0.55 m, the crank the shortest link.
  Limits are required by the URDF schema only: the engines use none.
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="fourbar_planar">
  <!-- geometry [m]: chosen for this test mechanism (a Grashof crank-rocker) -->
  <xacro:property name="ground_length" value="0.30"/>   <!-- d = |OD| [m] -->
  <xacro:property name="crank_length" value="0.10"/>    <!-- a = |OA| [m] -->
  <xacro:property name="coupler_length" value="0.35"/>  <!-- b = |AB| [m] -->
  <xacro:property name="rocker_length" value="0.25"/>   <!-- c = |DB| [m] -->
  <!-- mass properties: chosen for this test (about 6 mm x 20 mm aluminium bars; the CoM
       offsets off the link lines are deliberate, so that no term of the model vanishes) -->
  <xacro:property name="crank_mass" value="0.20"/>      <!-- [kg] -->
  <xacro:property name="crank_com_x" value="0.05"/>     <!-- [m] in the crank frame -->
  <xacro:property name="crank_com_y" value="0.004"/>    <!-- [m] -->
  <xacro:property name="crank_ixx" value="2.0e-6"/>     <!-- [kg m^2] about the CoM -->
  <xacro:property name="crank_iyy" value="1.8e-4"/>     <!-- [kg m^2] -->
  <xacro:property name="crank_izz" value="1.8e-4"/>     <!-- [kg m^2] -->
  <xacro:property name="coupler_mass" value="0.50"/>    <!-- [kg] -->
  <xacro:property name="coupler_com_x" value="0.175"/>  <!-- [m] in the coupler frame -->
  <xacro:property name="coupler_com_y" value="0.015"/>  <!-- [m] -->
  <xacro:property name="coupler_ixx" value="1.0e-5"/>   <!-- [kg m^2] about the CoM -->
  <xacro:property name="coupler_iyy" value="5.2e-3"/>   <!-- [kg m^2] -->
  <xacro:property name="coupler_izz" value="5.2e-3"/>   <!-- [kg m^2] -->
  <xacro:property name="rocker_mass" value="0.40"/>     <!-- [kg] -->
  <xacro:property name="rocker_com_x" value="0.125"/>   <!-- [m] in the rocker frame -->
  <xacro:property name="rocker_com_y" value="-0.010"/>  <!-- [m] -->
  <xacro:property name="rocker_ixx" value="8.0e-6"/>    <!-- [kg m^2] about the CoM -->
  <xacro:property name="rocker_iyy" value="2.1e-3"/>    <!-- [kg m^2] -->
  <xacro:property name="rocker_izz" value="2.1e-3"/>    <!-- [kg m^2] -->
  <xacro:property name="big" value="1.0e3"/>            <!-- schema-only limits [rad, N m, rad/s] -->

  <xacro:macro name="bar" params="name mass cx cy ixx iyy izz">
    <link name="${name}">
      <inertial>
        <origin xyz="${cx} ${cy} 0" rpy="0 0 0"/>
        <mass value="${mass}"/>
        <inertia ixx="${ixx}" ixy="0" ixz="0" iyy="${iyy}" iyz="0" izz="${izz}"/>
      </inertial>
    </link>
  </xacro:macro>

  <xacro:macro name="pivot" params="name parent child x">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="${x} 0 0" rpy="0 0 0"/>
      <axis xyz="0 0 1"/>
      <limit lower="${-big}" upper="${big}" effort="${big}" velocity="${big}"/>
    </joint>
  </xacro:macro>

  <link name="base"/>

  <xacro:bar name="crank" mass="${crank_mass}" cx="${crank_com_x}" cy="${crank_com_y}"
             ixx="${crank_ixx}" iyy="${crank_iyy}" izz="${crank_izz}"/>
  <xacro:pivot name="crank_pivot" parent="base" child="crank" x="0"/>

  <xacro:bar name="coupler" mass="${coupler_mass}" cx="${coupler_com_x}" cy="${coupler_com_y}"
             ixx="${coupler_ixx}" iyy="${coupler_iyy}" izz="${coupler_izz}"/>
  <xacro:pivot name="crank_pin" parent="crank" child="coupler" x="${crank_length}"/>

  <link name="coupler_tip"/>
  <joint name="coupler_tip_fix" type="fixed">
    <parent link="coupler"/>
    <child link="coupler_tip"/>
    <origin xyz="${coupler_length} 0 0" rpy="0 0 0"/>
  </joint>

  <xacro:bar name="rocker" mass="${rocker_mass}" cx="${rocker_com_x}" cy="${rocker_com_y}"
             ixx="${rocker_ixx}" iyy="${rocker_iyy}" izz="${rocker_izz}"/>
  <xacro:pivot name="rocker_pivot" parent="base" child="rocker" x="${ground_length}"/>

  <link name="rocker_tip"/>
  <joint name="rocker_tip_fix" type="fixed">
    <parent link="rocker"/>
    <child link="rocker_tip"/>
    <origin xyz="${rocker_length} 0 0" rpy="0 0 0"/>
  </joint>
</robot>
