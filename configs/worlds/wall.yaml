# A wall across the path: 0.2 m thick from (10, -1.5) to (10, 6) (the interface's example); the
# way round is past its south end. Fly it with configs/missions/straight_20m.yaml.
home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}
start: {x: 0.0, y: 0.0, yaw_deg: 0.0}       # S of configs/missions/straight_20m.yaml, facing T
walls:
  - {id: W1, from: [10.0, -1.5], to: [10.0, 6.0], thickness_m: 0.2}
sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.0}
