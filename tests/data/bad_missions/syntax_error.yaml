name: syntax_error
frame: enu
altitude_m: 5.0
speed_mps: 2.0
waypoints:
  - [0.0, 0.0
  - [21.0, 15.0]
