# Crossing: a cylinder of radius 1 m crosses the path from the south at 1.0 m/s, timed to
# reach (10, 0) at t = 5 s, when the vehicle (2 m/s) would be there too.
# Fly it with configs/missions/straight_20m.yaml.
home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}
start: {x: 0.0, y: 0.0, yaw_deg: 0.0}       # S of configs/missions/straight_20m.yaml, facing T
obstacles:
  - {id: O1, x: 10.0, y: -5.0, radius_m: 1.0, vx: 0.0, vy: 1.0}
sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.0}
