home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}
start: {x: 0.0, y: 0.0, yaw_deg: 35.54}
sensor:
  sectors: 100
  max_range_m: 5.0
  min_range_m: 6.0
  dropout: 1.5
  distance_sensor: maybe
