name: bad_frame
frame: ENU-local
altitude_m: 5.0
speed_mps: 2.0
waypoints:
  - [0.0, 0.0]
  - [21.0, 15.0]
