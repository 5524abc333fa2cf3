# A patrol and a second vehicle. P1 (radius 0.8 m) walks back and forth across the path
# between (8, -4) and (8, 4) at 1 m/s, starting from (8, -4) at t = 0. V2, a second multicopter
# of radius 0.35 m, flies its own line once from (15, -6) to (5, 6) at 2 m/s and then hovers
# there: it crosses the path at (10, 0) at t = 3.9 s. Fly it with
# configs/missions/straight_20m.yaml.
home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}
start: {x: 0.0, y: 0.0, yaw_deg: 0.0}       # S of configs/missions/straight_20m.yaml, facing T
obstacles:
  - id: P1
    x: 8.0
    y: -4.0
    radius_m: 0.8
    patrol: {waypoints: [[8.0, 4.0]], speed_mps: 1.0}
  - id: V2
    x: 15.0
    y: -6.0
    radius_m: 0.35
    route: {waypoints: [[5.0, 6.0]], speed_mps: 2.0}
sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.0}
