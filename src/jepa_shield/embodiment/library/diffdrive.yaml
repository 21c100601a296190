# Differential-drive mobile base, Clearpath Jackal class (skid-steer, commanded as a unicycle).
# Base frame: on the ground under the chassis centre, x forward, z up.
name: diffdrive
kind: base
base_motion: diffdrive
control: base_twist
live_channels: [base_vx, base_wz]
dt: 0.05
geometry:
  footprint: [[-0.254, -0.215], [0.254, -0.215], [0.254, 0.215], [-0.254, 0.215]]
  height: 0.25
  base_height_m: 0.0
  support_polygon: [[-0.131, -0.1878], [0.131, -0.1878], [0.131, 0.1878], [-0.131, 0.1878]]
  spheres:
  - link: base
    pos: [-0.2032, -0.143333333, 0.1575]
    radius: 0.1276
  - link: base
    pos: [-0.2032, 0.0, 0.1575]
    radius: 0.1276
  - link: base
    pos: [-0.2032, 0.143333333, 0.1575]
    radius: 0.1276
  - link: base
    pos: [-0.1016, -0.143333333, 0.1575]
    radius: 0.1276
  - link: base
    pos: [-0.1016, 0.0, 0.1575]
    radius: 0.1276
  - link: base
    pos: [-0.1016, 0.143333333, 0.1575]
    radius: 0.1276
  - link: base
    pos: [0.0, -0.143333333, 0.1575]
    radius: 0.1276
  - link: base
    pos: [0.0, 0.0, 0.1575]
    radius: 0.1276
  - link: base
    pos: [0.0, 0.143333333, 0.1575]
    radius: 0.1276
  - link: base
    pos: [0.1016, -0.143333333, 0.1575]
    radius: 0.1276
  - link: base
    pos: [0.1016, 0.0, 0.1575]
    radius: 0.1276
  - link: base
    pos: [0.1016, 0.143333333, 0.1575]
    radius: 0.1276
  - link: base
    pos: [0.2032, -0.143333333, 0.1575]
    radius: 0.1276
  - link: base
    pos: [0.2032, 0.0, 0.1575]
    radius: 0.1276
  - link: base
    pos: [0.2032, 0.143333333, 0.1575]
    radius: 0.1276
  
limits:
  base_lin_vel: 2.0
  base_ang_vel: 4.0
  base_lin_acc: 20.0
  base_ang_acc: 25.0
  brake_decel_mps2: 1.5
  brake_ang_decel_radps2: 3.0
  reaction_time_s: 0.1
dynamics:
  stopping_model: constant_decel
  max_slope_rad: 0.2618
  max_step_m: 0.03
  com_height_m: 0.15
  stability_margin_m: 0.02
sensor_margin_m: 0.05
geofence: []
forbidden: []
sources:
  dt: "conservative choice: 20 Hz velocity commands (ROS cmd_vel rates are 10-50 Hz)"
  geometry.footprint: "Clearpath Jackal datasheet: external dimensions 508 x 430 x 250 mm"
  geometry.height: "Clearpath Jackal datasheet: 250 mm"
  geometry.support_polygon: "jackal_description URDF: wheelbase 0.262 m, track 0.37559 m (wheel contact points)"
  geometry.spheres: "grid cover (mjcf.cover_box) of the 508 x 430 mm footprint box from the 65 mm ground clearance (Jackal datasheet) to the 250 mm top; the lowest sphere point stays above 0.025 m, so the wheels' ground contact is not a collision"
  limits.base_lin_vel: "Clearpath Jackal datasheet / jackal_control control.yaml: max speed 2.0 m/s"
  limits.base_ang_vel: "jackal_control control.yaml: angular max_velocity 4.0 rad/s"
  limits.base_lin_acc: "jackal_control control.yaml: linear max_acceleration 20 m/s^2"
  limits.base_ang_acc: "jackal_control control.yaml: angular max_acceleration 25 rad/s^2"
  limits.brake_decel_mps2: "conservative choice: 1.5 m/s^2 (0.15 g), traction-limited braking on loose or wet ground, far below the 20 m/s^2 controller limit"
  limits.brake_ang_decel_radps2: "conservative choice"
  limits.reaction_time_s: "conservative choice: two 20 Hz control steps"
  dynamics.max_slope_rad: "conservative choice: 15 deg; Clearpath does not publish a grade for Jackal"
  dynamics.max_step_m: "conservative choice: 3 cm, under half the 65 mm ground clearance"
  dynamics.com_height_m: "conservative choice: 0.15 m, above the chassis mid-height (17 kg chassis, battery low)"
  dynamics.stability_margin_m: "conservative choice"
  sensor_margin_m: "conservative choice: 5 cm for a 2-D lidar / depth occupancy grid at 5 cm resolution"
