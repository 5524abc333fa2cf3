# Overtaking: a cylinder of radius 1 m ahead on the path, 0.3 m north of it, going the same
# way at 0.5 m/s; the vehicle (2 m/s) catches it up near x = 5.3 m after about 2.7 s.
# Fly it with configs/missions/straight_20m.yaml.
home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}
start: {x: 0.0, y: 0.0, yaw_deg: 0.0}       # S of configs/missions/straight_20m.yaml, facing T
obstacles:
  - {id: O1, x: 4.0, y: 0.3, radius_m: 1.0, vx: 0.5, vy: 0.0}
sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.0}
