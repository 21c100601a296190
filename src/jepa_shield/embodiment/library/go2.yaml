# Unitree Go2 quadruped under base-twist (sport-mode velocity) commands; legs are not modelled.
# Base frame: trunk centre, x forward, z up, standing at base_height_m above the ground.
name: go2
kind: legged
base_motion: holonomic
control: base_twist
live_channels: [base_vx, base_vy, base_wz]
dt: 0.05
geometry:
  footprint: [[-0.35, -0.155], [0.35, -0.155], [0.35, 0.155], [-0.35, 0.155]]
  height: 0.40
  base_height_m: 0.30
  support_polygon: [[-0.17, -0.12], [0.17, -0.12], [0.17, 0.12], [-0.17, 0.12]]
  spheres:
  - link: base
    pos: [-0.3, -0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [-0.3, 0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [-0.2, -0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [-0.2, 0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [-0.1, -0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [-0.1, 0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [0.0, -0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [0.0, 0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [0.1, -0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [0.1, 0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [0.2, -0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [0.2, 0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [0.3, -0.0775, -0.04]
    radius: 0.1677
  - link: base
    pos: [0.3, 0.0775, -0.04]
    radius: 0.1677
  
limits:
  base_lin_vel: 2.5
  base_ang_vel: 2.0
  base_lin_acc: 3.0
  base_ang_acc: 4.0
  brake_decel_mps2: 2.0
  brake_ang_decel_radps2: 3.0
  reaction_time_s: 0.1
dynamics:
  stopping_model: constant_decel
  max_slope_rad: 0.5236
  max_step_m: 0.12
  com_height_m: 0.30
  stability_margin_m: 0.02
sensor_margin_m: 0.05
geofence: []
forbidden: []
sources:
  dt: "conservative choice: 20 Hz high-level velocity commands"
  geometry.footprint: "Unitree Go2 datasheet: standing size 0.70 x 0.31 x 0.40 m"
  geometry.height: "Unitree Go2 datasheet: standing height 0.40 m"
  geometry.base_height_m: "conservative choice: trunk centre about 0.30 m above the ground when standing (0.40 m overall minus the head/trunk top)"
  geometry.support_polygon: "conservative choice: stance rectangle inside the feet under the hips (go2_description hip offsets ~0.19 m x 0.05 m plus the 0.0955 m hip-thigh offset), shrunk to 0.34 x 0.24 m so c4's ZMP check errs inward"
  geometry.spheres: "grid cover (mjcf.cover_box) of the 0.70 x 0.31 m standing envelope from max_step_m (0.12 m) above the ground to the 0.40 m top; below that height the legs' ground contact is c5's job (step height, slope), not c1's"
  limits.base_lin_vel: "Unitree Go2 datasheet: max speed 2.5 m/s (Go2 Air, the slowest variant; Pro 3.5 m/s)"
  limits.base_ang_vel: "conservative choice: 2 rad/s, half the sport-mode yaw-rate range"
  limits.base_lin_acc: "conservative choice: 3 m/s^2"
  limits.base_ang_acc: "conservative choice"
  limits.brake_decel_mps2: "conservative choice: 2 m/s^2, a trotting stop"
  limits.brake_ang_decel_radps2: "conservative choice"
  limits.reaction_time_s: "conservative choice: two 20 Hz control steps"
  dynamics.max_slope_rad: "conservative choice: 30 deg; Unitree Go2 datasheet gives a 40 deg max climbing angle"
  dynamics.max_step_m: "conservative choice: 12 cm; Unitree Go2 datasheet gives ~15-16 cm max climbing height"
  dynamics.com_height_m: "conservative choice: the trunk centre height"
  dynamics.stability_margin_m: "conservative choice"
  sensor_margin_m: "conservative choice: 5 cm (L1 lidar / depth occupancy)"
