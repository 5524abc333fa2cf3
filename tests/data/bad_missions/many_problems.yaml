name: many_problems
frame: enu
altitude_m: 150.0
speed_mps: 25.0
final_approach_m: -1.0
on_arrival: crash
waypoints:
  - [0.0, 0.0]
  - [10.0, 0.0, 3.0]
  - {x: 20.0, y: .nan}
guidance:
  k1: 0.0
  k_avoidance: 10.0
