<?xml version="1.0"?>
<!-- motionlab: the two-mass interaction robot (issue 8), a 1-D chain along x.
     Joint x1 is the actuated mass m1, joint x2 the end mass m2 that touches the world; both
     slide along world x from their own rest points (q = 0: both at rest, spring relaxed), so
     q = (x1, x2) are absolute displacements in metres. The spring k and damper b3 between the
     masses and the environment spring k_e are MuJoCo tendons added by scenes/interaction.py;
     the dampers to ground b1, b2 are the joints' damping (physics.damping). 10 kg each, as in
     the text; the tiny rotational inertia only keeps MuJoCo's bodies well-posed. The "wall"
     link is a picture of where the environment sits: it has no inertia and no joint. -->
<robot name="two_mass">
  <material name="base_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="actuator_blue"><color rgba="0.20 0.45 0.80 1"/></material>
  <material name="end_orange"><color rgba="0.90 0.55 0.15 1"/></material>
  <material name="wall_green"><color rgba="0.30 0.65 0.35 0.6"/></material>

  <link name="base">
    <visual>
      <origin xyz="0.35 0 0.0" rpy="0 0 0"/>
      <geometry><box size="1.1 0.1 0.02"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <joint name="x1" type="prismatic">
    <parent link="base"/>
    <child link="m1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-10" upper="10" effort="1000" velocity="100"/>
  </joint>

  <link name="m1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <geometry><box size="0.16 0.16 0.16"/></geometry>
      <material name="actuator_blue"/>
    </visual>
  </link>

  <joint name="x2" type="prismatic">
    <parent link="base"/>
    <child link="m2"/>
    <origin xyz="0.5 0 0.1" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-10" upper="10" effort="1000" velocity="100"/>
  </joint>

  <link name="m2">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <geometry><box size="0.16 0.16 0.16"/></geometry>
      <material name="end_orange"/>
    </visual>
  </link>

  <!-- the contact point: the end mass's outer face -->
  <joint name="ee_joint" type="fixed">
    <parent link="m2"/>
    <child link="ee"/>
    <origin xyz="0.08 0 0" rpy="0 0 0"/>
  </joint>
  <link name="ee"/>

  <joint name="wall_joint" type="fixed">
    <parent link="base"/>
    <child link="wall"/>
    <origin xyz="0.59 0 0.1" rpy="0 0 0"/>
  </joint>
  <link name="wall">
    <visual>
      <geometry><box size="0.02 0.3 0.3"/></geometry>
      <material name="wall_green"/>
    </visual>
  </link>
</robot>
