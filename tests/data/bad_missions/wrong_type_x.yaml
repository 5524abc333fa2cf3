name: wrong_type_x
frame: enu
altitude_m: 5.0
speed_mps: 2.0
waypoints:
  - [-5.0, 1.0]
  - [1.6, 1.0]
  - [abc, 16.0]
  - [13.5, 16.0]
