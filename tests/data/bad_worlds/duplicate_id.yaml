home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}
start: {x: 0.0, y: 0.0, yaw_deg: 35.54}
obstacles:
  - {id: O1, x: 6.5, y: 4.0, radius_m: 1.0}
  - {id: O2, x: 11.0, y: 8.5, radius_m: 1.0}
  - {id: O1, x: 15.0, y: 12.0, radius_m: 1.0}
