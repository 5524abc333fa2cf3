# A gap too narrow: a wall across the path at x = 10 m with a 0.8 m opening on the path, less
# than a vehicle's 2 R_safe = 1.1 m (R_mc 0.35 m + margin 0.2 m, twice): the flight must end in
# a safe stop, not through the gap. Fly it with configs/missions/straight_20m.yaml.
home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}
start: {x: 0.0, y: 0.0, yaw_deg: 0.0}       # S of configs/missions/straight_20m.yaml, facing T
walls:
  - {id: W_south, from: [10.0, -8.0], to: [10.0, -0.4], thickness_m: 0.2}
  - {id: W_north, from: [10.0, 0.4], to: [10.0, 8.0], thickness_m: 0.2}
sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.0}
