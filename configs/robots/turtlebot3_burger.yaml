# ROBOTIS TurtleBot3 Burger: two XL430-W250 wheels on Dynamixel Protocol 2.0 (OpenCR or U2D2), USB camera.
name: turtlebot3_burger
camera:
  driver: opencv
  device: 0                     # index, device path or GStreamer pipeline string
  width: 640
  height: 480
  fx: 525.0                     # replace with your calibration (or set calibration_file)
  fy: 525.0
  cx: 319.5
  cy: 239.5
  # z_m: the lens above the floor, which the geometric depth source's ground line scales by. The Burger is 192 mm
  # tall: a USB camera on its top plate sits about there; measure yours.
  mount: {x_m: 0.05, y_m: 0.0, yaw_deg: 0.0, z_m: 0.19}
depth:
  source: geometric             # no model file: vanishing lines, the POIs' sign_height_m and the ground under z_m
  # A monocular depth network instead: `source: monocular` and uncomment below. The model is your own ONNX file
  # (none is shipped or fetchable); `gope config check` refuses the config while the file is missing.
  # monocular:
  #   model: models/depth.onnx  # relative to this file
  #   output: normalized
  #   scale_m: 19.2
base:
  driver: dynamixel
  port: /dev/ttyACM0
  baud: 1000000
  left_id: 1
  right_id: 2
  mirrored: right
  model: XL430-W250
  watchdog_ms: 100
  wheel_radius_m: 0.033
  wheel_separation_m: 0.160
  max_linear_m_s: 0.2           # the XL430-W250's Velocity Limit (265 x 0.229 rpm) on 33 mm wheels: 0.21 m/s
  max_angular_rad_s: 2.84
  max_linear_accel_m_s2: 0.5
  max_angular_accel_rad_s2: 3.0
executor:
  rate_hz: 50
  max_drive_m: 10      # longest drive one command may ask for: a lab-sized limit, raise it for a long street
planner:
  method: exact
  optimal_ratio: 0.10
pois: []
