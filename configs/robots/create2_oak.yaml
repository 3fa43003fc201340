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
perception:
  vanishing_normals: true     # the facade normal from its lines too, where they are surer than the depth fit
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
