<?xml version="1.0"?>
<!--
  EvoBot (SUTD MEC lab) as a two-wheel differential-drive robot for PyBullet.

  Single source of the robot's geometry: evobot_sim/robot/model.py reads the wheel radius,
  the track width and the IR sensor poses from this file (issue 4), never from Python.

  Frames: x forward, y left, z up.  base_link's frame is the midpoint of the wheel axle,
  at axle height (wheel radius = 0.020 m above the floor when the robot stands).

  Dimensions (issue 7, read from SUTDMEC/EvoBot_Downloads):
    bottom shell   0.087 (x) x 0.080 (y) x 0.022 (z) m, floor clearance 0.006 m
    top cover      0.080 (x) x 0.0845 (y) x 0.040 (z) m, sitting on the shell
    wheels         radius 0.020 m = the tracks' sprocket radius; width 0.012 m.
                   Collision: a 2 mm-wide disc of radius 0.020 m carries the floor contact
                   and a 12 mm-wide cylinder of radius 0.0195 m gives the track's width
                   for side contacts.  (A single 12 mm rigid cylinder touches the floor at
                   one edge in Bullet: the contact shifted sideways by up to 6 mm and the
                   curves' speeds became asymmetric by +-4 %.)  The rolling radius is the
                   largest collision radius.  PyBullet must load the file with
                   URDF_USE_IMPLICIT_CYLINDER: its default convex-hull cylinders add a
                   1 mm collision margin and roll 4 % too far.
    track width    0.098 m between the wheel joint origins = the firmware's track
                   separation.  (The MATLAB EKF uses 0.11 m; turning in place the real
                   robot behaves like ~0.115-0.117 m because the tracks skid.)
    mass           0.150 kg in total (the authors' lumped model value, never weighed)

  Tracks modelled as wheels: a wheel touches the floor at one point and does not skid,
  so (i) a turn in place yaws at exactly (vR - vL) / 0.098 m, ~16 % faster than the real
  tracked robot at the same track speeds; (ii) the body needs a support: a passive ball
  caster at the rear.  The axle sits 0.022 m ahead of the chassis centre so that the
  centre of mass (x = -0.018 m, 0.026 m above the floor) lies between the axle and the
  caster; the robot tips forward only when braking harder than g * 0.018 / 0.026
  ~ 6.8 m/s^2, far above what the motor force limit in evobot_sim/robot/drive.py allows.

  Caster: a sphere (radius 0.008 m) on a *fixed* joint with zero lateral, rolling and
  spinning friction: an ideal omnidirectional ball caster.  A fixed joint has no motor
  to release; load_into() still releases the default velocity motor of any non-driven
  movable joint, should a variant model the caster as a rolling joint.

  IR sensors: three Sharp-type rangers (GP2Y0A02 class) of the five-sensor ring, the
  active centre and +-72 deg ones (paper Sec. 4.2).  Their frames are fixed links on a
  circle of radius 0.046 m about the chassis centre, 0.050 m above the floor, x-axis =
  beam direction.  Every sensor origin lies outside all collision shapes (the side
  ones 1.5 mm outside the cover, above the wheels), so rays never start inside the
  robot.  Sensor links have no collision shape.

  Masses (sum 0.150 kg) and inertias of uniform solids about their centres
  (m = mass; a, b, c = box edges along x, y, z; r = radius; h = cylinder length):
    box       Ixx = m (b^2 + c^2) / 12, Iyy = m (a^2 + c^2) / 12, Izz = m (a^2 + b^2) / 12
    cylinder  axis along y: Iyy = m r^2 / 2, Ixx = Izz = m (3 r^2 + h^2) / 12
    sphere    I = 2 m r^2 / 5
    base_link   shell + motors + battery, box 0.087 x 0.080 x 0.022, m 0.080
                -> 4.5893e-5, 5.3687e-5, 9.3127e-5
    cover_link  box 0.080 x 0.0845 x 0.040, m 0.035 -> 2.5492e-5, 2.3333e-5, 3.9492e-5
    wheels      cylinder r 0.020, h 0.012, m 0.013 each -> 1.4560e-6, 2.6000e-6, 1.4560e-6
    caster      sphere r 0.008, m 0.003 -> 7.6800e-8 (all three)
    ir_*        box 0.006 x 0.010 x 0.008, m 0.002 each -> 2.7333e-8, 1.6667e-8, 2.2667e-8
-->
<robot name="evobot">
  <material name="white"><color rgba="0.95 0.95 0.95 1"/></material>
  <material name="grey"><color rgba="0.55 0.55 0.58 1"/></material>
  <material name="dark"><color rgba="0.12 0.12 0.12 1"/></material>
  <material name="red"><color rgba="0.85 0.15 0.1 1"/></material>

  <!-- Bottom shell; its centre is 0.022 m behind the axle and 0.003 m below it. -->
  <link name="base_link">
    <inertial>
      <origin xyz="-0.022 0 -0.003" rpy="0 0 0"/>
      <mass value="0.080"/>
      <inertia ixx="4.5893e-5" ixy="0" ixz="0" iyy="5.3687e-5" iyz="0" izz="9.3127e-5"/>
    </inertial>
    <visual>
      <origin xyz="-0.022 0 -0.003" rpy="0 0 0"/>
      <geometry><box size="0.087 0.080 0.022"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="-0.022 0 -0.003" rpy="0 0 0"/>
      <geometry><box size="0.087 0.080 0.022"/></geometry>
    </collision>
  </link>

  <link name="cover_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.035"/>
      <inertia ixx="2.5492e-5" ixy="0" ixz="0" iyy="2.3333e-5" iyz="0" izz="3.9492e-5"/>
    </inertial>
    <visual>
      <geometry><box size="0.080 0.0845 0.040"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <geometry><box size="0.080 0.0845 0.040"/></geometry>
    </collision>
  </link>
  <joint name="cover_joint" type="fixed">
    <parent link="base_link"/>
    <child link="cover_link"/>
    <origin xyz="-0.022 0 0.028" rpy="0 0 0"/>
  </joint>

  <!-- Driven wheels: continuous joints about +y; a positive velocity drives forward. -->
  <link name="left_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.013"/>
      <inertia ixx="1.4560e-6" ixy="0" ixz="0" iyy="2.6000e-6" iyz="0" izz="1.4560e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.020" length="0.012"/></geometry>
      <material name="dark"/>
    </visual>
    <!-- rolling surface: a 2 mm disc at the track's centre line (see the header) -->
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.020" length="0.002"/></geometry>
    </collision>
    <!-- the track's full 12 mm width for side contacts, 0.5 mm clear of the floor -->
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.0195" length="0.012"/></geometry>
    </collision>
    <contact>
      <lateral_friction value="1.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
  </link>
  <joint name="left_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="left_wheel"/>
    <origin xyz="0 0.049 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <link name="right_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.013"/>
      <inertia ixx="1.4560e-6" ixy="0" ixz="0" iyy="2.6000e-6" iyz="0" izz="1.4560e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.020" length="0.012"/></geometry>
      <material name="dark"/>
    </visual>
    <!-- rolling surface: a 2 mm disc at the track's centre line (see the header) -->
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.020" length="0.002"/></geometry>
    </collision>
    <!-- the track's full 12 mm width for side contacts, 0.5 mm clear of the floor -->
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.0195" length="0.012"/></geometry>
    </collision>
    <contact>
      <lateral_friction value="1.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
  </link>
  <joint name="right_wheel_joint" type="continuous">
    <parent link="base_link"/>
    <child link="right_wheel"/>
    <origin xyz="0 -0.049 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <!-- Passive ball caster at the rear: frictionless sphere on a fixed joint. -->
  <link name="caster_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.003"/>
      <inertia ixx="7.68e-8" ixy="0" ixz="0" iyy="7.68e-8" iyz="0" izz="7.68e-8"/>
    </inertial>
    <visual>
      <geometry><sphere radius="0.008"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <geometry><sphere radius="0.008"/></geometry>
    </collision>
    <contact>
      <lateral_friction value="0.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
  </link>
  <joint name="caster_joint" type="fixed">
    <parent link="base_link"/>
    <child link="caster_link"/>
    <origin xyz="-0.0555 0 -0.012" rpy="0 0 0"/>
  </joint>

  <!-- IR sensor frames (x = beam), on the cover: centre of the ring = cover centre,
       ring radius 0.046 m, 0.002 m above the cover centre = 0.050 m above the floor. -->
  <link name="ir_center">
    <inertial>
      <mass value="0.002"/>
      <inertia ixx="2.7333e-8" ixy="0" ixz="0" iyy="1.6667e-8" iyz="0" izz="2.2667e-8"/>
    </inertial>
    <visual>
      <origin xyz="-0.003 0 0" rpy="0 0 0"/>
      <geometry><box size="0.006 0.010 0.008"/></geometry>
      <material name="red"/>
    </visual>
  </link>
  <joint name="ir_center_joint" type="fixed">
    <parent link="cover_link"/>
    <child link="ir_center"/>
    <origin xyz="0.046 0 0.002" rpy="0 0 0"/>
  </joint>

  <link name="ir_left">
    <inertial>
      <mass value="0.002"/>
      <inertia ixx="2.7333e-8" ixy="0" ixz="0" iyy="1.6667e-8" iyz="0" izz="2.2667e-8"/>
    </inertial>
    <visual>
      <origin xyz="-0.003 0 0" rpy="0 0 0"/>
      <geometry><box size="0.006 0.010 0.008"/></geometry>
      <material name="red"/>
    </visual>
  </link>
  <joint name="ir_left_joint" type="fixed">
    <parent link="cover_link"/>
    <child link="ir_left"/>
    <!-- 0.046 (cos 72 deg, sin 72 deg), yaw +72 deg = 1.2566371 rad -->
    <origin xyz="0.0142148 0.0437486 0.002" rpy="0 0 1.2566371"/>
  </joint>

  <link name="ir_right">
    <inertial>
      <mass value="0.002"/>
      <inertia ixx="2.7333e-8" ixy="0" ixz="0" iyy="1.6667e-8" iyz="0" izz="2.2667e-8"/>
    </inertial>
    <visual>
      <origin xyz="-0.003 0 0" rpy="0 0 0"/>
      <geometry><box size="0.006 0.010 0.008"/></geometry>
      <material name="red"/>
    </visual>
  </link>
  <joint name="ir_right_joint" type="fixed">
    <parent link="cover_link"/>
    <child link="ir_right"/>
    <origin xyz="0.0142148 -0.0437486 0.002" rpy="0 0 -1.2566371"/>
  </joint>
</robot>
