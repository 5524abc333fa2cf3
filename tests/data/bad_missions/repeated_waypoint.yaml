name: repeated_waypoint
frame: ned
altitude_m: 5.0
speed_mps: 2.0
waypoints:
  - [0.0, 0.0]
  - [10.0, 5.0]
  - [10.0, 5.0]
  - [20.0, 5.0]
