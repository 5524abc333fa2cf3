# The world of the paper's example 2 (Table 3): start at S(-5, 1) with heading 0 (east), two
# obstacles of radius R_ob = 1 m (Table 1), a 72-sector range sensor reaching D_detect = 5 m.
# O1 sits 0.29 m right of configs/missions/paper_example2.yaml's path, O2 0.29 m left of it.
home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}
start: {x: -5.0, y: 1.0, yaw_deg: 0.0}      # enu metres; yaw_deg is psi (CCW from east)
obstacles:
  - {id: O1, x: 5.0, y: 8.0, radius_m: 1.0}  # vertical cylinders, enu metres
  - {id: O2, x: 7.0, y: 14.0, radius_m: 1.0}
wind: {speed_mps: 0.0, from_deg: 0.0, gust_mps: 0.0}
sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.0}
