# The 18.85 degree turn at waypoint 3 with a 30 m fillet needs 4.98 m of straight line on
# each side, but the last segment is 4.33 m long.
name: fillet_too_big
frame: enu
altitude_m: 5.0
speed_mps: 2.0
turn_radius_m: 1.5
waypoints:
  - [-5.0, 1.0]
  - [1.6, 1.0]
  - [8.2, 16.0]
  - {x: 13.5, y: 16.0, turn_radius_m: 30.0}
  - [17.6, 14.6]
