<?xml version="1.0"?>
<!--
  rsur_spatial: a spatial RSUR four-bar (crank revolute R, ball S, universal U, rocker
  revolute R) with skew pivot axes, as an open tree plus one universal loop closure
  (robot.yaml). Gravity -z (the default).

  Crank: pivot crank_pivot at O = origin about world z (actuated); ball centre A at
  (crank_radius, 0, 0) in the crank frame. The ball is the tree's three hinges ball_z, ball_y,
  ball_x at A (axes z, y, x of the crank frame, then of the massless links ball_link1,
  ball_link2), so the coupler frame is R_crank Rz(q1) Ry(q2) Rx(q3): its x axis is the coupler
  line from A to B at distance coupler_length, and its z axis is the coupler's cross axis of
  the universal joint. Rocker: pivot rocker_pivot at B0 = (rocker_pivot_x, _y, _z) about world
  y; the universal joint's centre B is the rocker tip at (0, 0, -rocker_length) in the rocker
  frame. The loop is closed at B by a `universal` closure between coupler_tip (C_A: x_A = the
  coupler's z axis, from the rpy (0, -pi/2, 0)) and rocker_tip (C_B: y_B = the rocker's y =
  its pivot axis): origins coincide and x_A stays normal to y_B. Tree dof 5, closure rows 4:
  one degree of freedom, no idle spin (the universal joint holds the coupler about its line).

  Every physical value is a plain-number xacro property below (unit, source); the analytical
  model (rsur_analytic.py) reads the same properties. Inertias about the CoM, in the link
  frame, with products of inertia on purpose (no term of the model vanishes). The schema-only
  limits are not used by the engines.
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="rsur_spatial">
  <!-- geometry [m]: chosen for this test mechanism; a crank-rocker (the crank turns fully,
       rocker swing -17..+34 deg, transmission angle >= 47 deg, |coupler . rocker axis| <= 0.36) -->
  <xacro:property name="crank_radius" value="0.05"/>     <!-- |OA| [m] -->
  <xacro:property name="coupler_length" value="0.25"/>   <!-- |AB| [m] -->
  <xacro:property name="rocker_length" value="0.12"/>    <!-- |B0 B| [m] -->
  <xacro:property name="rocker_pivot_x" value="0.26"/>   <!-- B0 [m], world frame -->
  <xacro:property name="rocker_pivot_y" value="0.04"/>   <!-- [m] -->
  <xacro:property name="rocker_pivot_z" value="0.14"/>   <!-- [m] -->
  <!-- mass properties: chosen for this test (small steel/aluminium parts), CoM [m] in the link
       frame, inertia [kg m^2] about the CoM in the link axes; positive definite and
       satisfying the triangle inequalities (tests/test_own_mechanisms.py checks both) -->
  <xacro:property name="crank_mass" value="0.30"/>
  <xacro:property name="crank_com_x" value="0.020"/>
  <xacro:property name="crank_com_y" value="0.003"/>
  <xacro:property name="crank_com_z" value="0.006"/>
  <xacro:property name="crank_ixx" value="3.0e-5"/>
  <xacro:property name="crank_iyy" value="1.2e-4"/>
  <xacro:property name="crank_izz" value="1.3e-4"/>
  <xacro:property name="crank_ixy" value="4.0e-6"/>
  <xacro:property name="crank_ixz" value="-2.0e-6"/>
  <xacro:property name="crank_iyz" value="1.0e-6"/>
  <xacro:property name="coupler_mass" value="0.45"/>
  <xacro:property name="coupler_com_x" value="0.125"/>
  <xacro:property name="coupler_com_y" value="0.006"/>
  <xacro:property name="coupler_com_z" value="-0.004"/>
  <xacro:property name="coupler_ixx" value="6.0e-5"/>
  <xacro:property name="coupler_iyy" value="2.4e-3"/>
  <xacro:property name="coupler_izz" value="2.4e-3"/>
  <xacro:property name="coupler_ixy" value="3.0e-5"/>
  <xacro:property name="coupler_ixz" value="-2.0e-5"/>
  <xacro:property name="coupler_iyz" value="1.0e-5"/>
  <xacro:property name="rocker_mass" value="0.35"/>
  <xacro:property name="rocker_com_x" value="0.004"/>
  <xacro:property name="rocker_com_y" value="-0.002"/>
  <xacro:property name="rocker_com_z" value="-0.060"/>
  <xacro:property name="rocker_ixx" value="4.2e-4"/>
  <xacro:property name="rocker_iyy" value="4.3e-4"/>
  <xacro:property name="rocker_izz" value="3.0e-5"/>
  <xacro:property name="rocker_ixy" value="2.0e-6"/>
  <xacro:property name="rocker_ixz" value="-8.0e-6"/>
  <xacro:property name="rocker_iyz" value="5.0e-6"/>
  <xacro:property name="big" value="1.0e3"/>             <!-- schema-only limits [rad, N m, rad/s] -->

  <xacro:macro name="body" params="name m cx cy cz ixx iyy izz ixy ixz iyz">
    <link name="${name}">
      <inertial>
        <origin xyz="${cx} ${cy} ${cz}" rpy="0 0 0"/>
        <mass value="${m}"/>
        <inertia ixx="${ixx}" ixy="${ixy}" ixz="${ixz}" iyy="${iyy}" iyz="${iyz}" izz="${izz}"/>
      </inertial>
    </link>
  </xacro:macro>

  <xacro:macro name="hinge" params="name parent child xyz axis">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="${xyz}" rpy="0 0 0"/>
      <axis xyz="${axis}"/>
      <limit lower="${-big}" upper="${big}" effort="${big}" velocity="${big}"/>
    </joint>
  </xacro:macro>

  <link name="base"/>

  <xacro:body name="crank" m="${crank_mass}"
              cx="${crank_com_x}" cy="${crank_com_y}" cz="${crank_com_z}"
              ixx="${crank_ixx}" iyy="${crank_iyy}" izz="${crank_izz}"
              ixy="${crank_ixy}" ixz="${crank_ixz}" iyz="${crank_iyz}"/>
  <xacro:hinge name="crank_pivot" parent="base" child="crank" xyz="0 0 0" axis="0 0 1"/>

  <!-- the ball at A: three hinges through two massless links -->
  <link name="ball_link1"/>
  <xacro:hinge name="ball_z" parent="crank" child="ball_link1" xyz="${crank_radius} 0 0"
               axis="0 0 1"/>
  <link name="ball_link2"/>
  <xacro:hinge name="ball_y" parent="ball_link1" child="ball_link2" xyz="0 0 0" axis="0 1 0"/>
  <xacro:body name="coupler" m="${coupler_mass}"
              cx="${coupler_com_x}" cy="${coupler_com_y}" cz="${coupler_com_z}"
              ixx="${coupler_ixx}" iyy="${coupler_iyy}" izz="${coupler_izz}"
              ixy="${coupler_ixy}" ixz="${coupler_ixz}" iyz="${coupler_iyz}"/>
  <xacro:hinge name="ball_x" parent="ball_link2" child="coupler" xyz="0 0 0" axis="1 0 0"/>

  <link name="coupler_tip"/>
  <joint name="coupler_tip_fix" type="fixed">
    <parent link="coupler"/>
    <child link="coupler_tip"/>
    <origin xyz="${coupler_length} 0 0" rpy="0 ${-pi/2} 0"/>
  </joint>

  <xacro:body name="rocker" m="${rocker_mass}"
              cx="${rocker_com_x}" cy="${rocker_com_y}" cz="${rocker_com_z}"
              ixx="${rocker_ixx}" iyy="${rocker_iyy}" izz="${rocker_izz}"
              ixy="${rocker_ixy}" ixz="${rocker_ixz}" iyz="${rocker_iyz}"/>
  <xacro:hinge name="rocker_pivot" parent="base" child="rocker"
               xyz="${rocker_pivot_x} ${rocker_pivot_y} ${rocker_pivot_z}" axis="0 1 0"/>

  <link name="rocker_tip"/>
  <joint name="rocker_tip_fix" type="fixed">
    <parent link="rocker"/>
    <child link="rocker_tip"/>
    <origin xyz="0 0 ${-rocker_length}" rpy="0 0 0"/>
  </joint>
</robot>
