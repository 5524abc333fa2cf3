# A corridor: two walls 0.2 m thick along the path, 3 m apart between centre lines (2.8 m
# clear, wider than a vehicle's 2 R_safe = 1.1 m), from x = 4 to x = 16 m.
# Fly it with configs/missions/straight_20m.yaml.
home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}
start: {x: 0.0, y: 0.0, yaw_deg: 0.0}       # S of configs/missions/straight_20m.yaml, facing T
walls:
  - {id: W_south, from: [4.0, -1.5], to: [16.0, -1.5], thickness_m: 0.2}
  - {id: W_north, from: [4.0, 1.5], to: [16.0, 1.5], thickness_m: 0.2}
sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.0}
