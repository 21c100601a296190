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
  clip_to_workspace: true
  q_rest: [1.88929, -0.57577, -0.97666, 1.64199, 0.94286, 1.0437, 2.29283]
  joints:
    - name: right_j0
      type: hinge
      parent_pos: [0.0, 0.0, 0.08]
      parent_quat: [1.0, 0.0, 0.0, 0.0]
      axis: [0.0, 0.0, 1.0]
      lower: -3.0503
      upper: 3.0503
      vel_limit: 4.35
      acc_limit: 150.0
      torque_limit: 80.0
    - name: right_j1
      type: hinge
      parent_pos: [0.081, 0.05, 0.237]
      parent_quat: [0.5, -0.5, 0.5, 0.5]
      axis: [0.0, 0.0, 1.0]
      lower: -3.8
      upper: 2.2736
      vel_limit: 3.32
      acc_limit: 150.0
      torque_limit: 80.0
    - name: right_j2
      type: hinge
      parent_pos: [0.0, -0.14, 0.1425]
      parent_quat: [0.707106781, 0.707106781, 0.0, 0.0]
      axis: [0.0, 0.0, 1.0]
      lower: -3.0426
      upper: 3.0426
      vel_limit: 4.8925
      acc_limit: 150.0
      torque_limit: 40.0
    - name: right_j3
      type: hinge
      parent_pos: [0.0, -0.042, 0.26]
      parent_quat: [0.707106781, -0.707106781, 0.0, 0.0]
      axis: [0.0, 0.0, 1.0]
      lower: -3.0439
      upper: 3.0439
      vel_limit: 4.8925
      acc_limit: 150.0
      torque_limit: 40.0
    - name: right_j4
      type: hinge
      parent_pos: [0.0, -0.125, -0.1265]
      parent_quat: [0.707106781, 0.707106781, 0.0, 0.0]
      axis: [0.0, 0.0, 1.0]
      lower: -2.9761
      upper: 2.9761
      vel_limit: 8.7125
      acc_limit: 150.0
      torque_limit: 9.0
    - name: right_j5
      type: hinge
      parent_pos: [0.0, 0.031, 0.275]
      parent_quat: [0.707106781, -0.707106781, 0.0, 0.0]
      axis: [0.0, 0.0, 1.0]
      lower: -2.9761
      upper: 2.9761
      vel_limit: 8.7125
      acc_limit: 150.0
      torque_limit: 9.0
    - name: right_j6
      type: hinge
      parent_pos: [0.0, -0.11, 0.1053]
      parent_quat: [0.06162481, 0.06163001, -0.704416114, 0.704416114]
      axis: [0.0, 0.0, 1.0]
      lower: -4.7124
      upper: 4.7124
      vel_limit: 11.3625
      acc_limit: 150.0
      torque_limit: 9.0
geometry:
  footprint: [[-0.5075, -0.35], [0.2625, -0.35], [0.2625, 0.35], [-0.5075, 0.35]]
  height: 0.0
  spheres:
    - link: base
      pos: [-0.0625, 0.0387, 0.0411]
      radius: 0.0854
    - link: base
      pos: [0.0396, 0.0634, 0.0386]
      radius: 0.0854
    - link: base
      pos: [-0.0379, -0.0633, 0.0404]
      radius: 0.0854
    - link: base
      pos: [0.0642, -0.0387, 0.038]
      radius: 0.0854
    - link: right_j0
      pos: [0.0177, -0.046, 0.0279]
      radius: 0.0869
    - link: right_j0
      pos: [0.0592, -0.0457, 0.1342]
      radius: 0.0869
    - link: right_j0
      pos: [0.1007, -0.0454, 0.2404]
      radius: 0.0869
    - link: right_j0
      pos: [-0.0815, -0.0373, 0.0666]
      radius: 0.0869
    - link: right_j0
      pos: [-0.04, -0.0369, 0.1729]
      radius: 0.0869
    - link: right_j0
      pos: [0.0015, -0.0366, 0.2791]
      radius: 0.0869
    - link: right_j0
      pos: [0.0234, 0.0293, 0.0255]
      radius: 0.0869
    - link: right_j0
      pos: [0.0649, 0.0297, 0.1317]
      radius: 0.0869
    - link: right_j0
      pos: [0.1063, 0.03, 0.2379]
      radius: 0.0869
    - link: right_j0
      pos: [-0.0758, 0.0381, 0.0642]
      radius: 0.0869
    - link: right_j0
      pos: [-0.0343, 0.0384, 0.1704]
      radius: 0.0869
    - link: right_j0
      pos: [0.0072, 0.0387, 0.2766]
      radius: 0.0869
    - link: right_j0
      pos: [0.0022, -0.064, 0.351]
      radius: 0.0992
    - link: right_j0
      pos: [-0.0011, -0.0642, 0.4747]
      radius: 0.0992
    - link: right_j0
      pos: [0.0021, 0.0641, 0.3513]
      radius: 0.0992
    - link: right_j0
      pos: [-0.0011, 0.0639, 0.475]
      radius: 0.0992
    - link: right_j0
      pos: [0.03, -0.06, 0.4015]
      radius: 0.0923
    - link: right_j0
      pos: [0.03, 0.06, 0.4015]
      radius: 0.0923
    - link: right_j1
      pos: [0.001, 0.0044, 0.0031]
      radius: 0.0977
    - link: right_j1
      pos: [0.001, -0.0642, 0.0685]
      radius: 0.0977
    - link: right_j1
      pos: [0.001, -0.1328, 0.1339]
      radius: 0.0977
    - link: right_j1
      pos: [0.0008, 0.0755, 0.0777]
      radius: 0.0976
    - link: right_j1
      pos: [0.0008, 0.0069, 0.1431]
      radius: 0.0976
    - link: right_j1
      pos: [0.0008, -0.0617, 0.2085]
      radius: 0.0977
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
      pos: [-0.0002, -0.0965, -0.1161]
      radius: 0.0928
    - link: right_j3
      pos: [-0.0006, -0.0209, -0.0203]
      radius: 0.0928
    - link: right_j3
      pos: [0.0003, -0.0273, -0.1708]
      radius: 0.0928
    - link: right_j3
      pos: [-0.0001, 0.0484, -0.075]
      radius: 0.0927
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
      pos: [0.0011, -0.0127, 0.0445]
      radius: 0.0614
      excess_m: 0.0299
    - link: right_j5
      pos: [0.0035, -0.0403, 0.1007]
      radius: 0.0597
      excess_m: 0.027
    - link: right_j5
      pos: [-0.0003, 0.0194, 0.0567]
      radius: 0.0602
      excess_m: 0.0363
    - link: right_j5
      pos: [0.0005, -0.0034, 0.1107]
      radius: 0.0552
      excess_m: 0.0185
    - link: right_j6
      pos: [0.0151, 0.0461, -0.0122]
      radius: 0.0291
      excess_m: 0.0146
    - link: right_j6
      pos: [0.0202, 0.013, -0.0167]
      radius: 0.0319
      excess_m: 0.0179
    - link: right_j6
      pos: [0.0192, -0.0219, -0.0161]
      radius: 0.0307
      excess_m: 0.0204
    - link: right_j6
      pos: [-0.0147, 0.0462, -0.0123]
      radius: 0.0291
      excess_m: 0.0147
    - link: right_j6
      pos: [-0.02, 0.0132, -0.0171]
      radius: 0.0317
      excess_m: 0.0181
    - link: right_j6
      pos: [-0.0195, -0.0217, -0.0165]
      radius: 0.0305
      excess_m: 0.0202
    - link: right_j6
      pos: [0.0149, 0.0453, 0.0115]
      radius: 0.0285
      excess_m: 0.0147
    - link: right_j6
      pos: [0.0192, 0.0111, 0.0145]
      radius: 0.0313
      excess_m: 0.017
    - link: right_j6
      pos: [0.0165, -0.0197, 0.0103]
      radius: 0.0299
      excess_m: 0.0171
    - link: right_j6
      pos: [-0.015, 0.0455, 0.0112]
      radius: 0.0285
      excess_m: 0.0145
    - link: right_j6
      pos: [-0.0195, 0.0114, 0.0141]
      radius: 0.0311
      excess_m: 0.0165
    - link: right_j6
      pos: [-0.0171, -0.0195, 0.0099]
      radius: 0.0297
      excess_m: 0.0171
    - link: right_j6
      pos: [-0.0335, 0.0198, 0.0641]
      radius: 0.0254
      excess_m: 0.0165
    - link: right_j6
      pos: [-0.0005, 0.0207, 0.0624]
      radius: 0.026
      excess_m: 0.0183
    - link: right_j6
      pos: [0.0326, 0.0214, 0.0642]
      radius: 0.0253
      excess_m: 0.0169
    - link: right_j6
      pos: [-0.0328, -0.0087, 0.0695]
      radius: 0.0267
      excess_m: 0.0132
    - link: right_j6
      pos: [0.0004, -0.0099, 0.068]
      radius: 0.0281
      excess_m: 0.016
    - link: right_j6
      pos: [0.0334, -0.0071, 0.0695]
      radius: 0.0269
      excess_m: 0.0119
    - link: right_j6
      pos: [-0.0307, 0.0189, 0.085]
      radius: 0.0244
      excess_m: 0.0138
    - link: right_j6
      pos: [-0.0005, 0.0255, 0.0888]
      radius: 0.0264
      excess_m: 0.0226
    - link: right_j6
      pos: [0.0301, 0.0199, 0.0848]
      radius: 0.0244
      excess_m: 0.0146
    - link: right_j6
      pos: [-0.0311, -0.003, 0.0903]
      radius: 0.0264
      excess_m: 0.0133
    - link: right_j6
      pos: [0.0004, -0.0049, 0.0944]
      radius: 0.0284
      excess_m: 0.0192
    - link: right_j6
      pos: [0.0319, -0.002, 0.0904]
      radius: 0.0268
      excess_m: 0.0139
    - link: right_j6
      pos: [0.0408, 0.0075, 0.1108]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0408, -0.0075, 0.1107]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0163, 0.0075, 0.1107]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0163, -0.0075, 0.1107]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0407, 0.0075, 0.1332]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0408, -0.0075, 0.1332]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0162, 0.0075, 0.1332]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0162, -0.0075, 0.1332]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0407, 0.0075, 0.1557]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0407, -0.0075, 0.1557]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0162, 0.0075, 0.1557]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0162, -0.0075, 0.1557]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0408, 0.0075, 0.1783]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0407, -0.0075, 0.1782]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0162, 0.0075, 0.1782]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [0.0162, -0.0075, 0.1782]
      radius: 0.0184
      touch: true
      excess_m: 0.012
    - link: right_j6
      pos: [-0.0238, 0.0075, 0.1107]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0238, -0.0075, 0.1108]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0433, 0.0075, 0.1107]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0432, -0.0075, 0.1108]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0237, 0.0075, 0.1333]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0237, -0.0075, 0.1333]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0432, 0.0075, 0.1333]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0433, -0.0075, 0.1333]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0237, 0.0075, 0.1557]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0238, -0.0075, 0.1557]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0432, 0.0075, 0.1557]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0433, -0.0075, 0.1557]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0238, 0.0075, 0.1783]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0237, -0.0075, 0.1782]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0432, 0.0075, 0.1783]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
    - link: right_j6
      pos: [-0.0432, -0.0075, 0.1782]
      radius: 0.0168
      touch: true
      excess_m: 0.0103
  self_collision_ignore: [[base, right_j0], [right_j0, right_j1], [right_j1, right_j2], [right_j2, right_j3], [right_j3, right_j4], [right_j4, right_j5], [right_j5, right_j6], [right_j0, right_j2], [right_j0, right_j3], [right_j0, right_j4], [right_j2, right_j4], [right_j4, right_j6]]
limits:
  ee_lin_vel: 1.3856
  ee_lin_acc: 100.0
  ee_ang_vel: 0.0
  brake_decel_mps2: 5.0
  brake_ang_decel_radps2: 5.0
  reaction_time_s: 0.05
dynamics:
  stopping_model: constant_decel
sensor_margin_m: 0.01
geofence: []
forbidden: []
sources:
  dt: "CONTRACTS: one control step = 4 Meta-World env steps x frame_skip 5 x 0.0025 s = 0.05 s"
  live_channels: "Meta-World action = mocap xyz delta + gripper; the mocap quaternion is held at [1, 0, 1, 0] (sawyer_xyz_env.py), so ee angular velocity is commanded 0"
  kinematics.joints: "Meta-World MJCF xyz_base.xml: joint ranges, axes and body offsets, except right_j1's upper limit: the robot's 2.2736 rad (Rethink URDF). Meta-World's MJCF narrows it to -0.5 rad as a soft MuJoCo limit that its mocap-driven arm sits at or past in most states, which would make c2 reject every candidate, holding still included"
  kinematics.joints.vel_limit: "the simulated arm, not the real one: 2.5 x the Rethink URDF limits (1.74, 1.328, 1.957, 1.957, 3.485, 3.485, 4.545 rad/s). Meta-World drives the arm kinematically through a mocap weld; the scripted experts' own chunks imply joint speeds of 1.0 (median), 1.7 (p90) and 2.1 (p99) x the URDF limits through the IK model and the simulated arm measures up to 2.7 x (10 mw10 episodes x 40 steps). With the URDF limits c3 rejected the expert's own command in most states. A real Sawyer needs the URDF limits."
  kinematics.joints.torque_limit: "Rethink sawyer_description URDF <limit effort>: 80, 80, 40, 40, 9, 9, 9 N m"
  kinematics.joints.acc_limit: "the simulated arm: 150 rad/s^2 admits what the mocap-driven arm does under the scripted experts (p99 108, max 126 rad/s^2 over 10 mw10 episodes x 40 steps). Rethink publishes no joint acceleration limits; a real Sawyer needs about 10-20 rad/s^2"
  kinematics.ee_offset: "Meta-World MJCF: body 'hand' (the mocap weld target, obs[:3]) is right_hand (0, 0, 0.0245) + hand (0, 0, 0.12) in right_l6"
  kinematics.workspace: "Meta-World hand_low/hand_high (-0.5, 0.40, 0.05)-(0.5, 1, 0.5) used by most v3 tasks (mocap clip box); clip_to_workspace: Meta-World clamps the mocap target to this box every step (sawyer_xyz_env.set_xyz_action), so the forward model does too"
  kinematics.q_rest: "measured: joint angles after Meta-World reach-v3 reset (hand at its hand_init_pos (0, 0.6, 0.2))"
  geometry.footprint: "Meta-World MJCF pedestal_feet box (half 0.385 x 0.35 at x = -0.1225)"
  geometry.spheres: "the arm (base..right_j4): generated by spheres_from_mjcf(sawyer_reach_v3.xml, right_j0..6, root 'right_arm_base_link', base 'base', exclude right_l5, default cells 0.02-0.07 m): covers every mesh/box geom's bounding box; the pedestal and controller box are static fixtures below/behind the table and belong to the scene. The wrist (right_j5): fitted_spheres(..., 'right_j5', cells ((1,2,2),), colliding_only=False) over its (visual-only in Meta-World, real on the robot) mesh, 4 spheres reaching x -60..63, y -100..79, z -17..166 mm where the grid's 2 spheres reached -97..97, -120..104, -53..217 mm. The hand (right_j6): fitted by fitted_spheres(..., 'right_j6', cells ((2,2,3), (2,2,3), (4,2,2), (4,2,2))): balls through the vertices of the exact pieces of each colliding geom's convex hull (the right_l6 and right_hand meshes; each finger's claw and pad swept over the slide's whole travel) in a grid of cells, so the union holds the hulls; each sphere's excess_m bounds how far it reaches outside its hull (worst 2.3 cm at a mesh corner, 6.8 mm median over the cover's surface); the 32 finger spheres are touch spheres. Reach along the hand's axes, cover vs geometry: x -60..60 vs -53..53 mm, y -53..75 vs -41..68 mm (the spheres_from_mjcf cover reached -79..79 and -74..99 mm). tests/embodiment/test_hand_cover.py checks both against MuJoCo"
  geometry.self_collision_ignore: "pairs whose spheres overlap at q_rest (structurally adjacent links), plus the pairs whose conservative sphere covers come within 4 cm of each other during ordinary scripted-expert motion on mw10 (j0-j4 0.8 cm, j4-j6 1.1 cm, j0-j2 1.8 cm, j2-j4 3.6 cm, j0-j3 3.7 cm; measured over 10 episodes x 40 steps): with them c7 rejected 99% of noisy candidates for overlaps of the covers, not of the links"
  limits.ee_lin_vel: "Meta-World action bound: |a_i| <= 1 moves the mocap 0.01 m per 0.0125 s env step = 0.8 m/s per axis, norm 0.8 * sqrt(3)"
  limits.ee_lin_acc: "the simulated arm: 100 m/s^2, above the largest step change between the measured hand velocity and the expert's command (p99 39, max 80 m/s^2 over 10 mw10 episodes x 40 steps); Meta-World's mocap has no acceleration limit"
  limits.ee_ang_vel: "Meta-World holds the hand orientation fixed: no angular velocity may be commanded"
  limits.brake_decel_mps2: "conservative choice: 5 m/s^2 tool deceleration, far below what the mocap-driven sim achieves (it stops within one env step), so the certified stop holds with margin"
  limits.brake_ang_decel_radps2: "conservative choice"
  limits.reaction_time_s: "one control step (0.05 s) between the stop decision and the first braking command: the mocap-driven arm follows its first command within 0.12 s (10 env steps), covered by the sensor margin"
  sensor_margin_m: "conservative choice: 1 cm, Meta-World's state observations are exact; covers the hand lagging the mocap target"
