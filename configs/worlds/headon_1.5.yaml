# Head-on: a cylinder of radius 1 m flies down the path at 1.5 m/s, 0.3 m north of it
# (issue 16's measured case). Positions at t = 0, when tracking starts; they meet near x = 9 m
# after about 4.6 s. Fly it with configs/missions/straight_20m.yaml.
home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}
start: {x: 0.0, y: 0.0, yaw_deg: 0.0}       # S of configs/missions/straight_20m.yaml, facing T
obstacles:
  - {id: O1, x: 16.0, y: 0.3, radius_m: 1.0, vx: -1.5, vy: 0.0}   # m/s, enu
sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.0}
