name: unknown_key
frame: enu
altitude_m: 5.0
speed_mps: 2.0
turn_raduis_m: 1.5
waypoints:
  - [0.0, 0.0]
  - [21.0, 15.0]
