# iRobot Create 2 (Open Interface over its USB serial cable) with a Luxonis OAK-D: on-device stereo depth.
# Needs the `oak` extra: pip install -e '.[oak]'
name: create2_oak
camera:
  driver: oak
  width: 640
  height: 480
  fps: 30
  stereo_baseline_m: 0.075
  # z_m: the OAK-D's lens above the floor. 0.30 m is a placeholder for a short mast on the Create 2's 92 mm
  # deck: measure yours (depth.source geometric scales by it; stereo does not use it).
  mount: {x_m: 0.10, y_m: 0.0, yaw_deg: 0.0, z_m: 0.30}
depth:
  source: stereo
base:
  driver: create2
  port: /dev/ttyUSB0
  baud: 115200
  # wheel geometry: the OI specification's 72 mm wheels, 235 mm apart, unless you calibrate
  # wheel_radius_m / wheel_separation_m; the encoders' 508.8 counts per turn are fixed by the OI
  max_linear_m_s: 0.5
  max_angular_rad_s: 4.25
  max_linear_accel_m_s2: 0.5
  max_angular_accel_rad_s2: 3.0
executor:
  rate_hz: 50
  max_drive_m: 15      # longest drive one command may ask for: a lab-sized limit, raise it for a long street
planner:
  method: exact
  optimal_ratio: 0.10
pois: []
