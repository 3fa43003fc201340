# The simulated robot used by `gope dry-run` and the benchmark: a differential base with a forward-looking
# camera mounted ahead of the wheel axle, in the simulated Kwanjeong-like street (configs/worlds/).
# POIs come from the world file (its signs flagged `poi`), which also gives their map poses.
name: sim
camera:
  driver: sim
  width: 640
  height: 480
  hfov_deg: 70
  fps: 30
  stereo_baseline_m: 0.075      # OAK-D
  mount: {x_m: 0.12, y_m: 0.0, yaw_deg: 0.0}
depth:
  source: sim                   # monocular | stereo | sim
  monocular:
    output: normalized
    scale_m: 19.2               # the paper's M
  sim_error:
    scale_sigma: 0.15
    spatial_sigma: 0.10
    normal_sigma_deg: 15
perception:
  vanishing_normals: true     # the facade normal from its lines too, where they are surer than the depth fit
base:
  driver: sim
  wheel_radius_m: 0.05
  wheel_separation_m: 0.30
  ticks_per_rev: 4096
  max_linear_m_s: 0.6
  max_angular_rad_s: 1.5
  max_linear_accel_m_s2: 0.8
  max_angular_accel_rad_s2: 3.0
  sim:
    wheel_radius_error: 0.002     # a calibrated robot: 0.2 % radius mismatch per wheel, one sigma
    slip_sigma: 0.01
    motor_time_constant_s: 0.05
executor:
  rate_hz: 50
  position_tolerance_m: 0.02
  heading_tolerance_deg: 1.0
  # no max_drive_m: the benchmark measures the planners' commands as planned, the paper method's blow-ups included
planner:
  method: exact
  optimal_ratio: 0.10
  center_tolerance_deg: 2.0
agent:
  search_step_deg: 30
  max_replans: 2
