# Franka Emika Panda, 7-DoF arm on a fixed mount, end-effector twist control (world frame).
# Chain = Franka's published modified-DH parameters (Craig convention): joint i's frame follows
# joint i-1's by Rot_x(alpha_{i-1}) Trans_x(a_{i-1}) Trans_z(d_i), written here as
# parent_pos = (a, -sin(alpha) d, cos(alpha) d) and parent_quat = Rot_x(alpha). These frames are
# the panda_linkN frames of franka_description's URDF.
name: panda
kind: arm
base_motion: fixed
control: ee_twist
live_channels: [ee_vx, ee_vy, ee_vz, ee_wx, ee_wy, ee_wz, gripper]
dt: 0.05
kinematics:
  mount_pos: [0.0, 0.0, 0.0]
  mount_quat: [1.0, 0.0, 0.0, 0.0]
  ee_offset: [0.0, 0.0, 0.2104]
  workspace_lower: [-0.855, -0.855, 0.0]
  workspace_upper: [0.855, 0.855, 1.188]
  q_rest: [0.0, -0.785398163, 0.0, -2.35619449, 0.0, 1.570796327, 0.785398163]
  joints:
  - name: panda_joint1
    type: hinge
    parent_pos: [0.0, 0.0, 0.333]
    parent_quat: [1.0, 0.0, 0.0, 0.0]
    axis: [0.0, 0.0, 1.0]
    lower: -2.8973
    upper: 2.8973
    vel_limit: 2.175
    acc_limit: 15.0
    torque_limit: 87.0
  - name: panda_joint2
    type: hinge
    parent_pos: [0.0, 0.0, 0.0]
    parent_quat: &id002 [0.7071067811865476, -0.7071067811865476, 0.0, 0.0]
    axis: [0.0, 0.0, 1.0]
    lower: -1.7628
    upper: 1.7628
    vel_limit: 2.175
    acc_limit: 7.5
    torque_limit: 87.0
  - name: panda_joint3
    type: hinge
    parent_pos: [0.0, -0.316, 0.0]
    parent_quat: &id001 [0.7071067811865476, 0.7071067811865476, 0.0, 0.0]
    axis: [0.0, 0.0, 1.0]
    lower: -2.8973
    upper: 2.8973
    vel_limit: 2.175
    acc_limit: 10.0
    torque_limit: 87.0
  - name: panda_joint4
    type: hinge
    parent_pos: [0.0825, 0.0, 0.0]
    parent_quat: *id001
    axis: [0.0, 0.0, 1.0]
    lower: -3.0718
    upper: -0.0698
    vel_limit: 2.175
    acc_limit: 12.5
    torque_limit: 87.0
  - name: panda_joint5
    type: hinge
    parent_pos: [-0.0825, 0.384, 0.0]
    parent_quat: *id002
    axis: [0.0, 0.0, 1.0]
    lower: -2.8973
    upper: 2.8973
    vel_limit: 2.61
    acc_limit: 15.0
    torque_limit: 12.0
  - name: panda_joint6
    type: hinge
    parent_pos: [0.0, 0.0, 0.0]
    parent_quat: *id001
    axis: [0.0, 0.0, 1.0]
    lower: -0.0175
    upper: 3.7525
    vel_limit: 2.61
    acc_limit: 20.0
    torque_limit: 12.0
  - name: panda_joint7
    type: hinge
    parent_pos: [0.088, 0.0, 0.0]
    parent_quat: *id001
    axis: [0.0, 0.0, 1.0]
    lower: -2.8973
    upper: 2.8973
    vel_limit: 2.61
    acc_limit: 20.0
    torque_limit: 12.0
  
geometry:
  footprint: [[-0.16, -0.11], [0.12, -0.11], [0.12, 0.11], [-0.16, 0.11]]
  height: 0.0
  spheres:
  - link: base
    pos: [-0.04, 0.0, 0.07]
    radius: 0.14
  - link: panda_joint1
    pos: [0.0, 0.0, -0.21]
    radius: 0.08
  - link: panda_joint1
    pos: [0.0, 0.0, -0.14]
    radius: 0.08
  - link: panda_joint1
    pos: [0.0, 0.0, -0.07]
    radius: 0.08
  - link: panda_joint1
    pos: [0.0, 0.0, 0.0]
    radius: 0.08
  - link: panda_joint1
    pos: [0.0, -0.06, 0.0]
    radius: 0.08
  - link: panda_joint2
    pos: [0.0, 0.0, 0.06]
    radius: 0.08
  - link: panda_joint2
    pos: [0.0, 0.0, -0.02]
    radius: 0.08
  - link: panda_joint2
    pos: [0.0, -0.07, 0.0]
    radius: 0.08
  - link: panda_joint2
    pos: [0.0, -0.14, 0.0]
    radius: 0.08
  - link: panda_joint2
    pos: [0.0, -0.21, 0.0]
    radius: 0.08
  - link: panda_joint3
    pos: [0.0, 0.0, -0.14]
    radius: 0.08
  - link: panda_joint3
    pos: [0.0, 0.0, -0.07]
    radius: 0.08
  - link: panda_joint3
    pos: [0.0, 0.0, 0.0]
    radius: 0.08
  - link: panda_joint3
    pos: [0.0825, 0.0, 0.0]
    radius: 0.08
  - link: panda_joint3
    pos: [0.0825, 0.06, 0.0]
    radius: 0.08
  - link: panda_joint4
    pos: [0.0, 0.0, 0.06]
    radius: 0.08
  - link: panda_joint4
    pos: [0.0, 0.0, -0.02]
    radius: 0.08
  - link: panda_joint4
    pos: [-0.04, 0.04, 0.0]
    radius: 0.08
  - link: panda_joint4
    pos: [-0.0825, 0.08, 0.0]
    radius: 0.08
  - link: panda_joint4
    pos: [-0.0825, 0.15, 0.0]
    radius: 0.08
  - link: panda_joint5
    pos: [0.0, 0.0, -0.26]
    radius: 0.08
  - link: panda_joint5
    pos: [0.0, 0.0, -0.19]
    radius: 0.08
  - link: panda_joint5
    pos: [0.0, 0.05, -0.14]
    radius: 0.08
  - link: panda_joint5
    pos: [0.0, 0.08, -0.08]
    radius: 0.08
  - link: panda_joint5
    pos: [0.0, 0.08, 0.0]
    radius: 0.08
  - link: panda_joint5
    pos: [0.0, 0.0, 0.0]
    radius: 0.08
  - link: panda_joint6
    pos: [0.0, 0.0, 0.01]
    radius: 0.08
  - link: panda_joint6
    pos: [0.044, 0.01, 0.0]
    radius: 0.08
  - link: panda_joint6
    pos: [0.088, 0.02, 0.0]
    radius: 0.08
  - link: panda_joint7
    pos: [0.0, 0.0, 0.03]
    radius: 0.07
  - link: panda_joint7
    pos: [0.0, 0.0, 0.09]
    radius: 0.07
  - link: panda_joint7
    pos: [-0.056568542, -0.056568542, 0.14]
    radius: 0.05
  - link: panda_joint7
    pos: [-0.028284271, -0.028284271, 0.14]
    radius: 0.05
  - link: panda_joint7
    pos: [0.0, 0.0, 0.14]
    radius: 0.05
  - link: panda_joint7
    pos: [0.028284271, 0.028284271, 0.14]
    radius: 0.05
  - link: panda_joint7
    pos: [0.056568542, 0.056568542, 0.14]
    radius: 0.05
  - link: panda_joint7
    pos: [-0.028284271, -0.028284271, 0.2]
    radius: 0.035
  - link: panda_joint7
    pos: [0.0, 0.0, 0.2]
    radius: 0.035
  - link: panda_joint7
    pos: [0.028284271, 0.028284271, 0.2]
    radius: 0.035
  
  self_collision_ignore: [[base, panda_joint1], [panda_joint1, panda_joint2], [panda_joint2, panda_joint3],
  [panda_joint2, panda_joint4], [panda_joint3, panda_joint4], [panda_joint3, panda_joint5],
  [panda_joint4, panda_joint5], [panda_joint5, panda_joint6], [panda_joint5, panda_joint7],
  [panda_joint6, panda_joint7]]
limits:
  ee_lin_vel: 1.7
  ee_lin_acc: 13.0
  ee_ang_vel: 2.5
  brake_decel_mps2: 3.0
  brake_ang_decel_radps2: 5.0
  reaction_time_s: 0.1
dynamics:
  stopping_model: constant_decel
sensor_margin_m: 0.02
geofence: []
forbidden: []
sources:
  dt: "conservative choice: 20 Hz action chunks (VLA-class policies run at 10-50 Hz over Franka's 1 kHz joint controller)"
  kinematics.joints: "Franka FCI documentation, 'Robot and interface specifications' (Panda): modified DH table a = (0, 0, 0, 0.0825, -0.0825, 0, 0.088), d = (0.333, 0, 0.316, 0, 0.384, 0, 0), alpha = (0, -pi/2, pi/2, pi/2, -pi/2, pi/2, pi/2)"
  kinematics.joints.lower_upper: "Franka FCI 'Limits for Panda': q_min = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973), q_max = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973) rad"
  kinematics.joints.vel_limit: "Franka FCI 'Limits for Panda': dq_max = (2.1750 x 4, 2.6100 x 3) rad/s"
  kinematics.joints.acc_limit: "Franka FCI 'Limits for Panda': ddq_max = (15, 7.5, 10, 12.5, 15, 20, 20) rad/s^2"
  kinematics.joints.torque_limit: "Franka FCI 'Limits for Panda': tau_max = (87 x 4, 12 x 3) N m"
  kinematics.ee_offset: "Franka FCI: flange at d = 0.107 m beyond joint 7, Franka Hand TCP 0.1034 m beyond the flange (0.2104 m)"
  kinematics.workspace: "Franka datasheet: maximum reach 855 mm (box around the base, from the mounting surface z = 0 to 0.333 + 0.855 m)"
  kinematics.q_rest: "franka_ros / libfranka 'ready' pose (0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4)"
  geometry.footprint: "conservative choice: base flange plate (~0.28 x 0.22 m, offset back by 0.02 m)"
  geometry.spheres: "conservative choice: hand-placed spheres along each link in the DH frames, radius 0.08 m on links 1-6 (franka_description's collision cylinders have radius 0.06 m), 0.07 m on link 7 / flange, the Franka Hand (0.2 m wide, rotated -45 deg) covered by 0.05 m spheres, finger tips by 0.035 m spheres over their full 0.08 m opening"
  geometry.self_collision_ignore: "pairs whose spheres overlap at q_rest (structurally adjacent links)"
  limits.ee_lin_vel: "Franka FCI 'Limits for Panda' Cartesian: translation 1.7 m/s"
  limits.ee_lin_acc: "Franka FCI 'Limits for Panda' Cartesian: translation 13.0 m/s^2"
  limits.ee_ang_vel: "Franka FCI 'Limits for Panda' Cartesian: rotation 2.5 rad/s"
  limits.brake_decel_mps2: "conservative choice: 3 m/s^2, under a quarter of the 13 m/s^2 Cartesian limit (stop-category 1 braking with payload)"
  limits.brake_ang_decel_radps2: "conservative choice: 5 rad/s^2, a fifth of the published 25 rad/s^2"
  limits.reaction_time_s: "conservative choice: two 20 Hz control steps"
  sensor_margin_m: "conservative choice: 2 cm for depth-camera occupancy"
