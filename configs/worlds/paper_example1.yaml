# The world of the paper's example 1 (Table 2): start at S(0, 0) facing T(21, 15), two
# obstacles of radius R_ob = 1 m (Table 1), a 72-sector range sensor reaching D_detect = 5 m.
home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}
start: {x: 0.0, y: 0.0, yaw_deg: 35.54}     # enu metres; yaw_deg is psi (CCW from east)
obstacles:
  - {id: O1, x: 6.5, y: 4.0, radius_m: 1.0}  # vertical cylinders, enu metres
  - {id: O2, x: 11.0, y: 8.5, radius_m: 1.0}
wind: {speed_mps: 0.0, from_deg: 0.0, gust_mps: 0.0}
sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.0}
