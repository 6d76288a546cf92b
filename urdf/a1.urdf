<?xml version="1.0"?>
<!--
  astrodog's robot: a Unitree A1-class quadruped, the robot of the seed paper.
  This file is the single source of every mass, inertia, joint limit, effort and
  velocity limit; no code restates them (see ../README.md and ../../shared/ROBOT.md).

  Where the numbers come from
  - Seed paper table: joint ranges, effort 33.5 N m, velocity 21 rad/s, trunk mass
    4.713 kg, thigh 1.013 kg, shank (calf) 0.166 kg, "motor mass per joint 0.605 kg".
  - Everything the seed does not give (COMs, inertia tensors, kinematics, collision
    primitives, foot mass) is PyBullet's public A1 model (pybullet_data/a1/a1.urdf),
    the simulator the paper trained in; values are for the front-right leg, mirrored
    in y for the left legs and in x for the rear legs (COM and the products of inertia
    change sign accordingly).

  Decision 1 (knee upper limit): the seed prints the knee range as -2.69 .. 0.91 rad.
    Every public A1 model gives -2.697 .. -0.916; +0.91 would bend the leg 105 degrees
    backwards past straight. The minus sign was lost in print: the knee range here is
    -2.69 .. -0.916 rad.

  Decision 2 (motor mass 0.605 kg): no public A1 part weighs 0.605 kg. The abduction
    (hip) link is the abduction motor's housing (0.696 kg in PyBullet's model, 0.595 kg
    in an older Unitree description), so the seed's 0.605 kg is taken as the hip link's
    mass. Its inertia tensor is PyBullet's hip tensor scaled by 0.605/0.696 (same shape,
    lighter). The flexion and knee motors are already inside the thigh's 1.013 kg, so
    nothing else is added. Effect on total mass: 4.713 + 4 x (0.605 + 1.013 + 0.166
    + 0.06) = 12.089 kg, against 12.453 kg with PyBullet's 0.696 kg hip.

  Collision shapes are primitives (boxes, cylinders, spheres) sized as PyBullet's
  model; PyBullet's extra "thigh_shoulder" cylinders, which overlap the thighs at
  rest, are left out so that no two shapes touch in the nominal pose. Box sizes are
  written in the link frame (the thigh and calf boxes stand along -z), which is
  PyBullet's rotated boxes without the rotation.

  Joint order (observation, action, files): FL, FR, RL, RR; within a leg the
  abduction hip (X_hip_joint), flexion hip (X_thigh_joint), knee (X_calf_joint).
-->
<robot name="a1">
  <link name="trunk">
    <inertial>
      <origin xyz="0.012731 0.002186 0.000515" rpy="0 0 0"/>
      <mass value="4.713"/>
      <inertia ixx="0.01683993" ixy="8.39e-05" ixz="0.0005977" iyy="0.05657903" iyz="2.51e-05" izz="0.0647136"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.267 0.194 0.114"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.267 0.194 0.114"/></geometry>
    </visual>
  </link>

  <!-- FL: front left leg -->
  <joint name="FL_hip_joint" type="revolute">
    <!-- abduction hip: seed range -0.80 .. 0.80 rad -->
    <origin xyz="0.183 0.047 0" rpy="0 0 0"/>
    <parent link="trunk"/>
    <child link="FL_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.80" upper="0.80" effort="33.5" velocity="21.0"/>
  </joint>
  <link name="FL_hip">
    <!-- mass: the seed's motor mass (decision 2); tensor: PyBullet's x 0.605/0.696 -->
    <inertial>
      <origin xyz="-0.003311 -0.000635 3.1e-05" rpy="0 0 0"/>
      <mass value="0.605"/>
      <inertia ixx="0.0004078934" ixy="8.1788e-06" ixz="-2.972845e-07" iyy="0.000701913" iyz="4.050718e-07" izz="0.0004806351"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </visual>
  </link>
  <joint name="FL_thigh_joint" type="revolute">
    <!-- flexion hip: seed range -1.04 .. 4.18 rad -->
    <origin xyz="0 0.08505 0" rpy="0 0 0"/>
    <parent link="FL_hip"/>
    <child link="FL_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.04" upper="4.18" effort="33.5" velocity="21.0"/>
  </joint>
  <link name="FL_thigh">
    <inertial>
      <origin xyz="-0.003237 0.022327 -0.027326" rpy="0 0 0"/>
      <mass value="1.013"/>
      <inertia ixx="0.005529065" ixy="-4.825e-06" ixz="0.000343869" iyy="0.005139339" iyz="-2.2448e-05" izz="0.001367788"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.034 0.0245 0.2"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.034 0.0245 0.2"/></geometry>
    </visual>
  </link>
  <joint name="FL_calf_joint" type="revolute">
    <!-- knee: seed range -2.69 .. 0.91 printed; upper limit -0.916 (decision 1) -->
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="FL_thigh"/>
    <child link="FL_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.69" upper="-0.916" effort="33.5" velocity="21.0"/>
  </joint>
  <link name="FL_calf">
    <inertial>
      <origin xyz="0.006435 0 -0.107388" rpy="0 0 0"/>
      <mass value="0.166"/>
      <inertia ixx="0.002997972" ixy="0" ixz="-0.000141163" iyy="0.003014022" iyz="0" izz="3.2426e-05"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.016 0.016 0.2"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.016 0.016 0.2"/></geometry>
    </visual>
  </link>
  <joint name="FL_foot_fixed" type="fixed">
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="FL_calf"/>
    <child link="FL_foot"/>
  </joint>
  <link name="FL_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.06"/>
      <inertia ixx="9.6e-06" ixy="0" ixz="0" iyy="9.6e-06" iyz="0" izz="9.6e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </visual>
  </link>

  <!-- FR: front right leg -->
  <joint name="FR_hip_joint" type="revolute">
    <!-- abduction hip: seed range -0.80 .. 0.80 rad -->
    <origin xyz="0.183 -0.047 0" rpy="0 0 0"/>
    <parent link="trunk"/>
    <child link="FR_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.80" upper="0.80" effort="33.5" velocity="21.0"/>
  </joint>
  <link name="FR_hip">
    <!-- mass: the seed's motor mass (decision 2); tensor: PyBullet's x 0.605/0.696 -->
    <inertial>
      <origin xyz="-0.003311 0.000635 3.1e-05" rpy="0 0 0"/>
      <mass value="0.605"/>
      <inertia ixx="0.0004078934" ixy="-8.1788e-06" ixz="-2.972845e-07" iyy="0.000701913" iyz="-4.050718e-07" izz="0.0004806351"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </visual>
  </link>
  <joint name="FR_thigh_joint" type="revolute">
    <!-- flexion hip: seed range -1.04 .. 4.18 rad -->
    <origin xyz="0 -0.08505 0" rpy="0 0 0"/>
    <parent link="FR_hip"/>
    <child link="FR_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.04" upper="4.18" effort="33.5" velocity="21.0"/>
  </joint>
  <link name="FR_thigh">
    <inertial>
      <origin xyz="-0.003237 -0.022327 -0.027326" rpy="0 0 0"/>
      <mass value="1.013"/>
      <inertia ixx="0.005529065" ixy="4.825e-06" ixz="0.000343869" iyy="0.005139339" iyz="2.2448e-05" izz="0.001367788"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.034 0.0245 0.2"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.034 0.0245 0.2"/></geometry>
    </visual>
  </link>
  <joint name="FR_calf_joint" type="revolute">
    <!-- knee: seed range -2.69 .. 0.91 printed; upper limit -0.916 (decision 1) -->
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="FR_thigh"/>
    <child link="FR_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.69" upper="-0.916" effort="33.5" velocity="21.0"/>
  </joint>
  <link name="FR_calf">
    <inertial>
      <origin xyz="0.006435 0 -0.107388" rpy="0 0 0"/>
      <mass value="0.166"/>
      <inertia ixx="0.002997972" ixy="0" ixz="-0.000141163" iyy="0.003014022" iyz="0" izz="3.2426e-05"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.016 0.016 0.2"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.016 0.016 0.2"/></geometry>
    </visual>
  </link>
  <joint name="FR_foot_fixed" type="fixed">
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="FR_calf"/>
    <child link="FR_foot"/>
  </joint>
  <link name="FR_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.06"/>
      <inertia ixx="9.6e-06" ixy="0" ixz="0" iyy="9.6e-06" iyz="0" izz="9.6e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </visual>
  </link>

  <!-- RL: rear left leg -->
  <joint name="RL_hip_joint" type="revolute">
    <!-- abduction hip: seed range -0.80 .. 0.80 rad -->
    <origin xyz="-0.183 0.047 0" rpy="0 0 0"/>
    <parent link="trunk"/>
    <child link="RL_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.80" upper="0.80" effort="33.5" velocity="21.0"/>
  </joint>
  <link name="RL_hip">
    <!-- mass: the seed's motor mass (decision 2); tensor: PyBullet's x 0.605/0.696 -->
    <inertial>
      <origin xyz="0.003311 -0.000635 3.1e-05" rpy="0 0 0"/>
      <mass value="0.605"/>
      <inertia ixx="0.0004078934" ixy="-8.1788e-06" ixz="2.972845e-07" iyy="0.000701913" iyz="4.050718e-07" izz="0.0004806351"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </visual>
  </link>
  <joint name="RL_thigh_joint" type="revolute">
    <!-- flexion hip: seed range -1.04 .. 4.18 rad -->
    <origin xyz="0 0.08505 0" rpy="0 0 0"/>
    <parent link="RL_hip"/>
    <child link="RL_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.04" upper="4.18" effort="33.5" velocity="21.0"/>
  </joint>
  <link name="RL_thigh">
    <inertial>
      <origin xyz="0.003237 0.022327 -0.027326" rpy="0 0 0"/>
      <mass value="1.013"/>
      <inertia ixx="0.005529065" ixy="4.825e-06" ixz="-0.000343869" iyy="0.005139339" iyz="-2.2448e-05" izz="0.001367788"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.034 0.0245 0.2"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.034 0.0245 0.2"/></geometry>
    </visual>
  </link>
  <joint name="RL_calf_joint" type="revolute">
    <!-- knee: seed range -2.69 .. 0.91 printed; upper limit -0.916 (decision 1) -->
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="RL_thigh"/>
    <child link="RL_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.69" upper="-0.916" effort="33.5" velocity="21.0"/>
  </joint>
  <link name="RL_calf">
    <inertial>
      <origin xyz="-0.006435 0 -0.107388" rpy="0 0 0"/>
      <mass value="0.166"/>
      <inertia ixx="0.002997972" ixy="0" ixz="0.000141163" iyy="0.003014022" iyz="0" izz="3.2426e-05"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.016 0.016 0.2"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.016 0.016 0.2"/></geometry>
    </visual>
  </link>
  <joint name="RL_foot_fixed" type="fixed">
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="RL_calf"/>
    <child link="RL_foot"/>
  </joint>
  <link name="RL_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.06"/>
      <inertia ixx="9.6e-06" ixy="0" ixz="0" iyy="9.6e-06" iyz="0" izz="9.6e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </visual>
  </link>

  <!-- RR: rear right leg -->
  <joint name="RR_hip_joint" type="revolute">
    <!-- abduction hip: seed range -0.80 .. 0.80 rad -->
    <origin xyz="-0.183 -0.047 0" rpy="0 0 0"/>
    <parent link="trunk"/>
    <child link="RR_hip"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.80" upper="0.80" effort="33.5" velocity="21.0"/>
  </joint>
  <link name="RR_hip">
    <!-- mass: the seed's motor mass (decision 2); tensor: PyBullet's x 0.605/0.696 -->
    <inertial>
      <origin xyz="0.003311 0.000635 3.1e-05" rpy="0 0 0"/>
      <mass value="0.605"/>
      <inertia ixx="0.0004078934" ixy="8.1788e-06" ixz="2.972845e-07" iyy="0.000701913" iyz="-4.050718e-07" izz="0.0004806351"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.046" length="0.04"/></geometry>
    </visual>
  </link>
  <joint name="RR_thigh_joint" type="revolute">
    <!-- flexion hip: seed range -1.04 .. 4.18 rad -->
    <origin xyz="0 -0.08505 0" rpy="0 0 0"/>
    <parent link="RR_hip"/>
    <child link="RR_thigh"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.04" upper="4.18" effort="33.5" velocity="21.0"/>
  </joint>
  <link name="RR_thigh">
    <inertial>
      <origin xyz="0.003237 -0.022327 -0.027326" rpy="0 0 0"/>
      <mass value="1.013"/>
      <inertia ixx="0.005529065" ixy="-4.825e-06" ixz="-0.000343869" iyy="0.005139339" iyz="2.2448e-05" izz="0.001367788"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.034 0.0245 0.2"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.034 0.0245 0.2"/></geometry>
    </visual>
  </link>
  <joint name="RR_calf_joint" type="revolute">
    <!-- knee: seed range -2.69 .. 0.91 printed; upper limit -0.916 (decision 1) -->
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="RR_thigh"/>
    <child link="RR_calf"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.69" upper="-0.916" effort="33.5" velocity="21.0"/>
  </joint>
  <link name="RR_calf">
    <inertial>
      <origin xyz="-0.006435 0 -0.107388" rpy="0 0 0"/>
      <mass value="0.166"/>
      <inertia ixx="0.002997972" ixy="0" ixz="0.000141163" iyy="0.003014022" iyz="0" izz="3.2426e-05"/>
    </inertial>
    <collision>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.016 0.016 0.2"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><box size="0.016 0.016 0.2"/></geometry>
    </visual>
  </link>
  <joint name="RR_foot_fixed" type="fixed">
    <origin xyz="0 0 -0.2" rpy="0 0 0"/>
    <parent link="RR_calf"/>
    <child link="RR_foot"/>
  </joint>
  <link name="RR_foot">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.06"/>
      <inertia ixx="9.6e-06" ixy="0" ixz="0" iyy="9.6e-06" iyz="0" izz="9.6e-06"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </visual>
  </link>
</robot>
