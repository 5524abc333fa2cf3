# A straight 20 m line east from S(0, 0) to T(20, 0) at v_r = 2 m/s: the path of the
# encounter worlds in configs/worlds/ (head-on, crossing, overtaking, walls, boxes).
name: straight_20m
frame: enu              # x east, y north, metres from home (the paper's frame)
altitude_m: 5.0         # constant flight altitude h above home
speed_mps: 2.0          # reference speed v_r
turn_radius_m: 0.0      # a straight line has no interior waypoint
final_approach_m: 2.0   # the P controller of Eq. (31) flies inside 2 m of T
on_arrival: hold
waypoints:
  - [0.0, 0.0]          # S
  - [20.0, 0.0]         # T
