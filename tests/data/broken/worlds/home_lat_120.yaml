# expect: home.lat
home: {lat: 120.0, lon: 8.545594, alt_m: 488.0}
start: {x: 0.0, y: 0.0, yaw_deg: 35.54}
obstacles:
  - {id: O1, x: 6.5, y: 4.0, radius_m: 1.0}
wind: {speed_mps: 0.0, from_deg: 0.0, gust_mps: 0.0}
sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.0}
