# The paper's example 1 (Table 2): a straight line from S(0, 0) to T(21, 15) at v_r = 2 m/s,
# initial heading atan2(15, 21) = 35.54 degrees. Fly it in configs/worlds/paper_example1.yaml.
name: paper_example1
frame: enu              # x east, y north, metres from home (the paper's frame)
altitude_m: 5.0         # constant flight altitude h above home
speed_mps: 2.0          # reference speed v_r
turn_radius_m: 0.0      # a straight line has no interior waypoint
final_approach_m: 2.0   # the P controller of Eq. (31) flies inside 2 m of T
on_arrival: hold
waypoints:
  - [0.0, 0.0]          # S
  - [21.0, 15.0]        # T
guidance:               # Table 2 gains
  k1: 0.8
  k2: 1.2
  k3: 1.8
  k_avoid: 10.0
