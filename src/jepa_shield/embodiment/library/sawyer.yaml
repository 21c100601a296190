# Sawyer (Rethink Robotics) as simulated by Meta-World 3.x: 7-DoF arm, end-effector twist control.
# The chain (offsets, axes, ranges) and the collision spheres are generated from Meta-World's MJCF
# (metaworld/assets/objects/assets/xyz_base.xml, loaded through sawyer_xyz/sawyer_reach_v3.xml) with
# jepa_shield.embodiment.mjcf.joints_from_mjcf / spheres_from_mjcf; tests/embodiment checks they match.
# World frame = Meta-World's world frame; the robot base frame (body "base") sits at the origin.
name: sawyer
kind: arm
base_motion: fixed
control: ee_twist
live_channels: [ee_vx, ee_vy, ee_vz, gripper]
dt: 0.05
kinematics:
  mount_pos: [0.0, 0.0, 0.0]
  mount_quat: [1.0, 0.0, 0.0, 0.0]
  ee_offset: [0.0, 0.0, 0.1445]
  workspace_lower: [-0.5, 0.40, 0.05]
  workspace_upper: [0.5, 1.0, 0.5]
  q_rest: [1.88929, -0.57577, -0.97666, 1.64199, 0.94286, 1.0437, 2.29283]
  joints:
    - name: right_j0
      type: hinge
      parent_pos: [0.0, 0.0, 0.08]
      parent_quat: [1.0, 0.0, 0.0, 0.0]
      axis: [0.0, 0.0, 1.0]
      lower: -3.0503
      upper: 3.0503
      vel_limit: 1.74
      acc_limit: 10.0
      torque_limit: 80.0
    - name: right_j1
      type: hinge
      parent_pos: [0.081, 0.05, 0.237]
      parent_quat: [0.5, -0.5, 0.5, 0.5]
      axis: [0.0, 0.0, 1.0]
      lower: -3.8
      upper: -0.5
      vel_limit: 1.328
      acc_limit: 10.0
      torque_limit: 80.0
    - name: right_j2
      type: hinge
      parent_pos: [0.0, -0.14, 0.1425]
      parent_quat: [0.707106781, 0.707106781, 0.0, 0.0]
      axis: [0.0, 0.0, 1.0]
      lower: -3.0426
      upper: 3.0426
      vel_limit: 1.957
      acc_limit: 10.0
      torque_limit: 40.0
    - name: right_j3
      type: hinge
      parent_pos: [0.0, -0.042, 0.26]
      parent_quat: [0.707106781, -0.707106781, 0.0, 0.0]
      axis: [0.0, 0.0, 1.0]
      lower: -3.0439
      upper: 3.0439
      vel_limit: 1.957
      acc_limit: 10.0
      torque_limit: 40.0
    - name: right_j4
      type: hinge
      parent_pos: [0.0, -0.125, -0.1265]
      parent_quat: [0.707106781, 0.707106781, 0.0, 0.0]
      axis: [0.0, 0.0, 1.0]
      lower: -2.9761
      upper: 2.9761
      vel_limit: 3.485
      acc_limit: 20.0
      torque_limit: 9.0
    - name: right_j5
      type: hinge
      parent_pos: [0.0, 0.031, 0.275]
      parent_quat: [0.707106781, -0.707106781, 0.0, 0.0]
      axis: [0.0, 0.0, 1.0]
      lower: -2.9761
      upper: 2.9761
      vel_limit: 3.485
      acc_limit: 20.0
      torque_limit: 9.0
    - name: right_j6
      type: hinge
      parent_pos: [0.0, -0.11, 0.1053]
      parent_quat: [0.06162481, 0.06163001, -0.704416114, 0.704416114]
      axis: [0.0, 0.0, 1.0]
      lower: -4.7124
      upper: 4.7124
      vel_limit: 4.545
      acc_limit: 20.0
      torque_limit: 9.0
geometry:
  footprint: [[-0.5075, -0.35], [0.2625, -0.35], [0.2625, 0.35], [-0.5075, 0.35]]
  height: 0.0
  spheres:
    - link: base
      pos: [-0.0502, -0.0123, 0.0408]
      radius: 0.1248
    - link: base
      pos: [0.0519, 0.0123, 0.0383]
      radius: 0.1248
    - link: right_j0
      pos: [-0.0187, -0.0039, 0.0726]
      radius: 0.1564
    - link: right_j0
      pos: [0.0436, -0.0034, 0.2319]
      radius: 0.1564
    - link: right_j0
      pos: [0.0005, -0.0641, 0.4129]
      radius: 0.1461
    - link: right_j0
      pos: [0.0005, 0.064, 0.4131]
      radius: 0.1461
    - link: right_j1
      pos: [0.0009, 0.0228, 0.0568]
      radius: 0.1425
    - link: right_j1
      pos: [0.0009, -0.0801, 0.1549]
      radius: 0.1425
    - link: right_j2
      pos: [-0.0, -0.0015, 0.0521]
      radius: 0.0922
    - link: right_j2
      pos: [-0.0, -0.0049, 0.1577]
      radius: 0.0922
    - link: right_j2
      pos: [0.0, -0.0083, 0.2633]
      radius: 0.0922
    - link: right_j3
      pos: [0.0, -0.0619, -0.1435]
      radius: 0.1203
    - link: right_j3
      pos: [-0.0004, 0.0138, -0.0476]
      radius: 0.1203
    - link: right_j4
      pos: [-0.0001, 0.0014, 0.0587]
      radius: 0.0886
    - link: right_j4
      pos: [0.0004, 0.0049, 0.1639]
      radius: 0.0887
    - link: right_j4
      pos: [0.0009, 0.0083, 0.2691]
      radius: 0.0887
    - link: right_j5
      pos: [0.0018, 0.0089, 0.0421]
      radius: 0.095
    - link: right_j5
      pos: [0.0023, -0.0253, 0.1215]
      radius: 0.095
    - link: right_j6
      pos: [-0.0, 0.0399, 0.0001]
      radius: 0.0595
    - link: right_j6
      pos: [-0.0003, -0.0147, -0.0015]
      radius: 0.0595
    - link: right_j6
      pos: [-0.0265, 0.0089, 0.0778]
      radius: 0.0526
    - link: right_j6
      pos: [0.0263, 0.0102, 0.0775]
      radius: 0.0526
    - link: right_j6
      pos: [0.03, -0.0, 0.122]
      radius: 0.0356
    - link: right_j6
      pos: [0.03, -0.0, 0.167]
      radius: 0.0356
    - link: right_j6
      pos: [0.027, -0.0, 0.122]
      radius: 0.0356
    - link: right_j6
      pos: [0.027, -0.0, 0.167]
      radius: 0.0356
    - link: right_j6
      pos: [-0.035, 0.0, 0.1145]
      radius: 0.0279
    - link: right_j6
      pos: [-0.035, 0.0, 0.1445]
      radius: 0.0279
    - link: right_j6
      pos: [-0.035, 0.0, 0.1745]
      radius: 0.0279
    - link: right_j6
      pos: [-0.032, 0.0, 0.1145]
      radius: 0.0279
    - link: right_j6
      pos: [-0.032, 0.0, 0.1445]
      radius: 0.0279
    - link: right_j6
      pos: [-0.032, 0.0, 0.1745]
      radius: 0.0279
  self_collision_ignore: [[base, right_j0], [right_j0, right_j1], [right_j1, right_j2], [right_j2, right_j3],
  [right_j3, right_j4], [right_j4, right_j5], [right_j5, right_j6]]
limits:
  ee_lin_vel: 1.3856
  ee_lin_acc: 55.43
  ee_ang_vel: 0.0
  brake_decel_mps2: 2.0
  brake_ang_decel_radps2: 5.0
  reaction_time_s: 0.1
dynamics:
  stopping_model: constant_decel
sensor_margin_m: 0.01
geofence: []
forbidden: []
sources:
  dt: "CONTRACTS: one control step = 4 Meta-World env steps x frame_skip 5 x 0.0025 s = 0.05 s"
  live_channels: "Meta-World action = mocap xyz delta + gripper; the mocap quaternion is held at [1, 0, 1, 0] (sawyer_xyz_env.py), so ee angular velocity is commanded 0"
  kinematics.joints: "Meta-World MJCF xyz_base.xml: joint ranges, axes and body offsets (right_j1 range is Meta-World's [-3.8, -0.5], narrower than the robot's [-3.8095, 2.2736])"
  kinematics.joints.vel_limit: "Rethink sawyer_description URDF <limit velocity>: 1.74, 1.328, 1.957, 1.957, 3.485, 3.485, 4.545 rad/s"
  kinematics.joints.torque_limit: "Rethink sawyer_description URDF <limit effort>: 80, 80, 40, 40, 9, 9, 9 N m"
  kinematics.joints.acc_limit: "conservative choice: Rethink publishes no joint acceleration limits; 10 rad/s^2 (j0-j3) and 20 rad/s^2 (wrist), the range of Franka's published 7.5-20 rad/s^2 for a cobot of similar size"
  kinematics.ee_offset: "Meta-World MJCF: body 'hand' (the mocap weld target, obs[:3]) is right_hand (0, 0, 0.0245) + hand (0, 0, 0.12) in right_l6"
  kinematics.workspace: "Meta-World hand_low/hand_high (-0.5, 0.40, 0.05)-(0.5, 1, 0.5) used by most v3 tasks (mocap clip box)"
  kinematics.q_rest: "measured: joint angles after Meta-World reach-v3 reset (hand at its hand_init_pos (0, 0.6, 0.2))"
  geometry.footprint: "Meta-World MJCF pedestal_feet box (half 0.385 x 0.35 at x = -0.1225)"
  geometry.spheres: "generated by spheres_from_mjcf(sawyer_reach_v3.xml, right_j0..6, root 'right_arm_base_link', base 'base'): covers every mesh/box geom's bounding box, the fingers over their whole slide range; the pedestal and controller box are static fixtures below/behind the table and belong to the scene"
  geometry.self_collision_ignore: "pairs whose spheres overlap at q_rest (structurally adjacent links)"
  limits.ee_lin_vel: "Meta-World action bound: |a_i| <= 1 moves the mocap 0.01 m per 0.0125 s env step = 0.8 m/s per axis, norm 0.8 * sqrt(3)"
  limits.ee_lin_acc: "Meta-World's mocap has no acceleration limit: the largest change its action space allows in one control step (full reversal, 2 * 1.3856 / 0.05); the joint acceleration limits are the binding ones"
  limits.ee_ang_vel: "Meta-World holds the hand orientation fixed: no angular velocity may be commanded"
  limits.brake_decel_mps2: "conservative choice: 2 m/s^2 tool deceleration, far below what the mocap-driven sim achieves (instant stop) and below the real Sawyer's joint acceleration limits at full reach"
  limits.brake_ang_decel_radps2: "conservative choice"
  limits.reaction_time_s: "conservative choice: two control steps (0.1 s) between the stop decision and the first braking command"
  sensor_margin_m: "conservative choice: 1 cm, Meta-World's state observations are exact; covers the hand lagging the mocap target"
