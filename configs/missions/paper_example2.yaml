# The paper's example 2 (Table 3): a path of lines and arcs from S(-5, 1) to T(17.6, 14.6)
# at v_r = 2 m/s, omega_r = 0 on lines and +/- v_r / R_ref = +/- 1.333 rad/s on arcs.
#
# The paper's Figure 6, which defines this path, is missing. This line-and-arc path stands
# in for it: waypoints S(-5, 1), (1.6, 1), (8.2, 16), (13.5, 16), T(17.6, 14.6) with 1.5 m
# fillets. It starts with heading 0 (as the paper's text says) and puts O1(5, 8) 0.29 m just
# RIGHT of the path and O2(7, 14) 0.29 m just LEFT of it, so the vehicle passes O1 on its left
# and O2 on its right as in the paper's Figure 8; avoidance first activates at about 5.6 s
# (paper: t2 = 5.6 s). Path length 32.17 m. Fly it in configs/worlds/paper_example2.yaml.
name: paper_example2
frame: enu              # x east, y north, metres from home (the paper's frame)
altitude_m: 5.0         # constant flight altitude h above home
speed_mps: 2.0          # reference speed v_r
turn_radius_m: 1.5      # R_ref, fillet radius at every interior waypoint
final_approach_m: 2.0   # the P controller of Eq. (31) flies inside 2 m of T
on_arrival: hold
waypoints:
  - [-5.0, 1.0]         # S
  - [1.6, 1.0]          # A: left turn of 66.25 degrees
  - [8.2, 16.0]         # B: right turn back to east
  - [13.5, 16.0]        # C: right turn of 18.85 degrees
  - [17.6, 14.6]        # T
guidance:               # Table 3 gains
  k1: 0.5
  k2: 0.8
  k3: 2.8
  k_avoid: 10.0
