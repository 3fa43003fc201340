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
  # fallback: geometric         # a sign the network cannot measure (or measures doubtfully) is left to geometry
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
# Signs in a script the text recogniser does not read (`gope models` lists what it reads: no Hangul) are read again
# by Tesseract where the recogniser reads a box empty or less confidently than `below`; `gope config check` names
# each POI whose text no configured recogniser reads. Needs `apt-get install tesseract-ocr tesseract-ocr-kor`.
# perception:
#   fallback_reader: {kind: tesseract, languages: [kor], below: 0.9}
# The signs this robot can find (`gope run --poi NAME`). `gope poi add --config THIS_FILE --name NAME --text TEXT
# [--sign-height-m H] [--map-pose=X,Y,YAW_DEG]` adds one here, keeping this file's comments, and
# `gope poi capture --config THIS_FILE --name NAME` its templates, taken with this robot's camera. An entry:
#   - name: "Lotte Tour"
#     text: "LOTTE TOUR"                  # what the sign reads
#     templates:                          # images of the sign cropped to its board, relative to this file
#       - "templates/lotte-tour/1.png"
#     sign_height_m: 0.6                  # the board's height: the geometric depth source's scale
#     map_pose: {x_m: 12.5, y_m: -3.0, yaw_deg: 90.0}   # the sign on the map, facing yaw_deg: a run that
#                                                       # reaches it then reports the robot's map pose
pois: []
