name: global_lat_95
frame: global           # x latitude, y longitude, degrees
altitude_m: 5.0
speed_mps: 2.0
waypoints:
  - [47.397742, 8.545594]
  - [95.0, 8.545594]
