# The paper's quadcopter (Table 1) for the bundled SITL, with what Table 1 leaves out.
# Frame E (the paper's): x east, y north, z up. Rotor layout of Eq. (2), '+' configuration:
# motor 1 front (+x, CW), 2 right (-y, CCW), 3 back (-x, CW), 4 left (+y, CCW).
# See docs/sitl-physics.md for the derivations and the measured step responses.
name: quad_table1
airframe:
  mass_kg: 1.12                 # Table 1
  ixx_kg_m2: 0.0119             # Table 1
  iyy_kg_m2: 0.0119             # Table 1
  izz_kg_m2: 0.0223             # Table 1
  g_mps2: 9.81                  # Table 1
  thrust_coeff_n_s2: 7.73213e-6 # b, Table 1: F_i = b W_i^2
  torque_coeff_n_m_s2: 1.27513e-7  # d, Table 1: yaw torque d W_i^2
  arm_length_m: 0.225           # l (not in Table 1): U2 = l b (W4^2 - W2^2), U3 = l b (W3^2 - W1^2)
  radius_m: 0.35                # R_mc, Table 1 (arm 0.225 m + propeller 0.125 m)
  motor_min_rad_s: 100.0        # armed idle; hover is sqrt(m g / 4 b) = 596.0 rad/s
  motor_max_rad_s: 1000.0       # 1.68x hover: thrust-to-weight 2.82
  motor_time_constant_s: 0.025  # first-order motor lag
  drag_xy_n_s_m: 0.25           # linear drag on airspeed (not in Eq. 1): 0.5 N at 2 m/s
  drag_z_n_s_m: 0.25
control:
  # Outer loops, 1/s
  pos_xy_p_per_s: 1.0
  pos_z_p_per_s: 1.5
  heading_p_per_s: 2.5
  # Velocity PIDs: output m/s^2 (kp 1/s, ki 1/s^2, i_limit m/s^2)
  vel_xy: {kp: 3.0, ki: 1.0, kd: 0.0, i_limit: 3.0}
  vel_z: {kp: 5.0, ki: 2.0, kd: 0.0, i_limit: 3.0}
  # Attitude P (1/s) -> body-rate PIDs: output rad/s^2, times the inertia gives U2..U4
  att_p_per_s: 8.0
  rate_rp: {kp: 20.0, ki: 10.0, kd: 0.0, i_limit: 20.0}
  rate_yaw: {kp: 10.0, ki: 4.0, kd: 0.0, i_limit: 2.0}
  # Limits
  max_tilt_deg: 35.0
  max_speed_xy_mps: 12.0
  max_climb_mps: 3.0
  max_descent_mps: 2.0
  max_accel_up_mps2: 6.0
  max_accel_down_mps2: 5.0
  max_rp_rate_rad_s: 6.0
  max_yaw_rate_rad_s: 3.0
  max_rp_accel_rad_s2: 80.0
  max_yaw_accel_rad_s2: 5.0
# Measured (docs/sitl-physics.md): a 2 m/s velocity step settles to 5 % in 0.63 s with 2.9 %
# overshoot (t90 0.55 s); a 0.5 rad/s yaw-rate step is within 10 % after 0.18 s.
