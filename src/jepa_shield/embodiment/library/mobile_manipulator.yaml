# Mobile manipulator: holonomic (mecanum) base, Clearpath Ridgeback class, carrying a Franka Panda.
# Base frame: on the ground under the chassis centre, x forward, z up. The arm's chain, limits and
# spheres are the panda spec's (panda.yaml), mounted on the top plate.
name: mobile_manipulator
kind: mobile_manipulator
base_motion: holonomic
control: base_and_ee_twist
live_channels: [base_vx, base_vy, base_wz, ee_vx, ee_vy, ee_vz, ee_wx, ee_wy, ee_wz, gripper]
dt: 0.05
kinematics:
  mount_pos: [0.0, 0.0, 0.296]
  mount_quat: [1.0, 0.0, 0.0, 0.0]
  ee_offset: [0.0, 0.0, 0.2104]
  workspace_lower: [-0.855, -0.855, 0.05]
  workspace_upper: [0.855, 0.855, 1.484]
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
  footprint: [[-0.48, -0.3965], [0.48, -0.3965], [0.48, 0.3965], [-0.48, 0.3965]]
  height: 0.296
  base_height_m: 0.0
  support_polygon: [[-0.319, -0.2775], [0.319, -0.2775], [0.319, 0.2775], [-0.319, 0.2775]]
  spheres:
    - link: base
      pos: [-0.411428571, -0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.411428571, -0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.411428571, 0.0, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.411428571, 0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.411428571, 0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.274285714, -0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.274285714, -0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.274285714, 0.0, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.274285714, 0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.274285714, 0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.137142857, -0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.137142857, -0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.137142857, 0.0, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.137142857, 0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.137142857, 0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.0, -0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.0, -0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.0, 0.0, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.0, 0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.0, 0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.137142857, -0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.137142857, -0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.137142857, 0.0, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.137142857, 0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.137142857, 0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.274285714, -0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.274285714, -0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.274285714, 0.0, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.274285714, 0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.274285714, 0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.411428571, -0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.411428571, -0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.411428571, 0.0, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.411428571, 0.1586, 0.178]
      radius: 0.1579
    - link: base
      pos: [0.411428571, 0.3172, 0.178]
      radius: 0.1579
    - link: base
      pos: [-0.04, 0.0, 0.366]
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
  base_lin_vel: 1.1
  base_ang_vel: 1.0
  base_lin_acc: 1.0
  base_ang_acc: 1.0
  ee_lin_vel: 1.7
  ee_lin_acc: 13.0
  ee_ang_vel: 2.5
  brake_decel_mps2: 0.8
  brake_ang_decel_radps2: 1.0
  reaction_time_s: 0.1
dynamics:
  stopping_model: constant_decel
  max_slope_rad: 0.0873
  max_step_m: 0.02
  com_height_m: 0.45
  stability_margin_m: 0.05
sensor_margin_m: 0.05
geofence: []
forbidden: []
sources:
  dt: "conservative choice: 20 Hz, as the panda spec"
  kinematics: "panda.yaml (Franka FCI published DH, limits, TCP); mount on the centre of the top plate"
  kinematics.mount_pos: "Clearpath Ridgeback datasheet: height 296 mm (top plate)"
  kinematics.workspace: "Franka datasheet reach 855 mm around the mount, above 5 cm from the ground"
  geometry.footprint: "Clearpath Ridgeback datasheet: external dimensions 960 x 793 x 296 mm"
  geometry.support_polygon: "conservative choice: wheel contact rectangle ~0.64 x 0.56 m (wheelbase/track inside the 960 x 793 mm chassis, shrunk by the wheel radius)"
  geometry.spheres: "base: grid cover (mjcf.cover_box) of the 960 x 793 mm footprint box from 60 mm to the 296 mm top plate, lowest sphere point above 0.02 m; arm: panda.yaml's spheres, its base sphere raised by the mount height"
  geometry.self_collision_ignore: "pairs whose spheres overlap at q_rest (structurally adjacent links)"
  limits.base_lin_vel: "Clearpath Ridgeback datasheet: max speed 1.1 m/s"
  limits.base_ang_vel: "conservative choice: 1.0 rad/s with an arm on top"
  limits.base_lin_acc: "conservative choice: 1.0 m/s^2 with an arm on top (tip-over, payload)"
  limits.base_ang_acc: "conservative choice"
  limits.ee: "panda.yaml (Franka FCI Cartesian limits 1.7 m/s, 13 m/s^2, 2.5 rad/s)"
  limits.brake_decel_mps2: "conservative choice: 0.8 m/s^2, mecanum wheels on smooth floors with the arm's centre of mass high"
  limits.brake_ang_decel_radps2: "conservative choice"
  limits.reaction_time_s: "conservative choice: two 20 Hz control steps"
  dynamics.max_slope_rad: "conservative choice: 5 deg, an indoor platform with a high centre of mass"
  dynamics.max_step_m: "conservative choice: 2 cm (mecanum rollers)"
  dynamics.com_height_m: "conservative choice: 0.45 m, base (135 kg, Ridgeback datasheet) plus an 18 kg arm above the 0.296 m plate"
  dynamics.stability_margin_m: "conservative choice"
  sensor_margin_m: "conservative choice: 5 cm"
