# expect: waypoints[1]
name: broken
frame: global
altitude_m: 5.0
speed_mps: 2.0
turn_radius_m: 0.0
final_approach_m: 2.0
on_arrival: hold
waypoints:
  - [47.39, 8.54]
  - [47.40, 200.0]
