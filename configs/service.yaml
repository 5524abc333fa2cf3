# geoavoid serve: the offboard guidance service (docs/service.md explains every field).
# Installed as /etc/geoavoid/service.yaml by deploy/install.sh.
connect: udpin:0.0.0.0:14540     # where the autopilot (or the SITL) sends the onboard stream
target_system: 1
target_component: 1
guidance_rate_hz: 50.0           # guidance + setpoint rate; LOCAL_POSITION_NED/ATTITUDE asked at it
rate_check_s: 2.0                # after this long, the arriving rates are checked
rate_min_fraction: 0.7
position_timeout_s: 0.5          # older LOCAL_POSITION_NED: zero velocity, then hold
attitude_timeout_s: 0.5          # older ATTITUDE: zero velocity, then hold
obstacle_timeout_s: 1.0          # obstacle data older than this while flying: stop
heartbeat_timeout_s: 2.5         # no valid autopilot message (any type) this long: link lost, stop streaming
blind_half_width_deg: 20.0       # unknown sectors within this of the direction of travel: stop
takeoff_tolerance_m: 0.3
phase_timeout_s: 60.0
command_timeout_s: 0.5
command_retries: 10               # a lossy link: 11 tries (docs/reliability.md)
mission_timeout_s: 10.0
start_align_ms: 0                # > 0: a start waits for the next whole multiple (ms, autopilot time); geoavoid sim uses 1000
require_obstacle_data: true
rerun: ""                        # spawn | connect | save:FILE
perception:                      # the obstacle tracker (docs/perception.md)
  gate_m: 1.0                    # a detection this near a track's centre updates it
  smoothing: 0.3                 # weight of a new detection in a track, (0, 1]
  timeout_s: 2.0                 # a track unseen this long is forgotten
  coverage_hold_s: 0.25          # a reading counts as coverage of its sector this long
  ring_bin_deg: 1.0              # resolution of the coverage ring
  max_obstacles: 16              # guidance slots, filled by the tracks nearest to the vehicle
  velocity_gain: 0.2             # beta of the centre's alpha-beta filter (0: obstacles still)
  max_speed_mps: 5.0             # bound on an obstacle's estimated speed
lockstep_answer: true            # answer every LOCAL_POSITION_NED (lockstep SITL); install.sh sets false
log_dir: ""                      # flight record DIR/service.tlog; the unit passes --log-dir
log_max_bytes: 67108864          # one .tlog at most this big, then rotated (service.1.tlog ...)
log_backups: 4                   # rotated .tlog files kept
guidance:                        # defaults of the GA_* MAVLink parameters of component 191
  k1: 0.8                        # GA_K1       1/s   Eq. (8)
  k2: 1.2                        # GA_K2       m     Eq. (8)
  k3: 1.8                        # GA_K3       m/s   Eq. (8)
  k_avoid: 10.0                  # GA_K_AVOID  m/s   Eq. (30)
  d_active_m: 3.0                # GA_D_ACTIVE m     Eq. (23)
  d_detect_m: 5.0                # GA_D_DETECT m     Eq. (9)
  r_mc_m: 0.35                   # GA_R_MC     m     Table 1
  r_safe_margin_m: 0.2           # GA_R_SAFE   m     R_safe = R_mc + margin, Eq. (12-13)
  v_max_mps: 4.0                 # GA_V_MAX    m/s
  omega_max_rad_s: 3.0           # GA_W_MAX    rad/s
  k_pos_per_s: 1.0               # GA_K_POS    1/s   Eq. (31)
  final_approach_m: 2.0          # GA_FIN_APP  m     Eq. (31)
  arrive_tol_m: 0.1              # GA_ARR_TOL  m     ARRIVED within this of T
  yaw_kp_per_s: 2.0              # GA_YAW_KP   1/s   nose follows the commanded heading
  lead_s: 0.3                    # GA_LEAD_T   s     the autopilot velocity loop's lag, led
  lag_margin_m: 0.15             # GA_LAG_MARG m     obstacles grown by the tracking lag
  alt_kp_per_s: 1.0              # GA_ALT_KP   1/s   altitude hold P term
  vz_max_mps: 1.0                # GA_VZ_MAX   m/s
  no_progress_s: 15.0            # GA_NOPROG_T   s    no progress this long: STOPPED (no progress)
  progress_step_m: 0.5           # GA_PROG_STEP  m    progress = distance to go falls by this
  approach_after_s: 3.0          # GA_APPR_AFTER s    stalled this long: Eq. (31) approach if clear
  avoid_exit_hysteresis_m: 0.5   # GA_EXIT_HYST  m    an avoidance ends beyond D_active + this
  avoid_exit_angle_rad: 0.3      # GA_EXIT_ANG   rad  ... or once |alpha| > pi/2 + this
  avoid_min_speed_mps: 0.5       # GA_AVOID_VMIN m/s  least speed in AVOID (<= GA_V_MAX)
  d_active_clear_m: 1.5          # GA_D_ACT_CLR  m    AVOID also within this of a risk circle
  escape_speed_mps: 1.0          # GA_ESC_SPEED  m/s  speed out of a risk circle
  escape_near_m: 0.3             # GA_ESC_NEAR   m    escape away from every circle this near
  escape_exit_m: 0.1             # GA_ESC_EXIT   m    escape until the clearance exceeds this
  merge_gap_m: 0.3               # GA_MERGE_GAP  m    risk circles closer than this are one
  barrier_rate_per_s: 2.0        # GA_BARR_RATE  1/s  safety layer's approach decay rate (0: off)
  offboard_loss_max_s: 0.5       # GA_LOSS_T_MAX s    largest autopilot offboard-loss timeout flown
  offboard_loss_set: 1           # GA_LOSS_T_SET -    1: set a larger one down to it; 0: refuse
  resume_s: 3.0                  # GA_RESUME_T   s    a flight held for stale link/pose resumes within this (0: never)
  tlm_hz: 2.0                    # GA_TLM_HZ     Hz   status NAMED_VALUE_FLOAT to the ground
