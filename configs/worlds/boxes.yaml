# Boxes and a cylinder: a 3 m x 2 m block on the path turned 30 degrees, a smaller one beyond
# it, and a fixed cylinder; summary.json lists O1, then B1, B2 (cylinders, walls, boxes).
# Fly it with configs/missions/straight_20m.yaml.
home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}
start: {x: 0.0, y: 0.0, yaw_deg: 0.0}       # S of configs/missions/straight_20m.yaml, facing T
obstacles:
  - {id: O1, x: 15.0, y: -1.2, radius_m: 0.5}
boxes:
  - {id: B1, x: 8.0, y: 0.4, length_m: 3.0, width_m: 2.0, yaw_deg: 30.0}   # centre, size, yaw (CCW from east)
  - {id: B2, x: 12.0, y: 2.5, length_m: 1.0, width_m: 1.0}
sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.0}
