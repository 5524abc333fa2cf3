"""The inner control cascade the paper assumes (Section 2, Fig. 5), written once for both backends.

One control step, frame E (ENU), from a :class:`Target` to motor-speed commands:

1. horizontal velocity reference v_r = v_ff + K_xy (p_r - p), capped at ``vxy_max``; vertical
   v_z,r = v_z,ff + K_z (z_r - z), capped to [vz_min, vz_max];
2. velocity PIDs -> desired accelerations (a_x, a_y, a_z); the horizontal vector is capped at
   (g + a_z) tan(tilt_max), and the integrators freeze while that cap holds them back;
3. Eq. (3): u_x = m a_x / U1, u_y = m a_y / U1 with U1 = m |(a_x, a_y, g + a_z)|;
4. Eq. (4): phi_r = asin(u_x sin psi - u_y cos psi),
   theta_r = asin((u_x cos psi + u_y sin psi) / cos phi_r), psi the measured heading
   (the yaw is rate-controlled, so the measured heading is the reference the paper's psi_r
   stands for), both capped at tilt_max;
5. thrust U1 = m (g + a_z) / (cos phi cos theta) (tilt compensation);
6. attitude P -> rate references; yaw rate reference r_ff + K_psi wrap(psi_r - psi);
7. rate PIDs (angular acceleration) times the inertia -> U2, U3, U4;
8. inverse of Eq. (2) -> W_i^2, desaturated in the order roll/pitch, thrust, yaw (see
   :func:`make_mixer`), then each clipped; W_i = sqrt(W_i^2).

On the ground (z <= 0) the attitude and yaw-rate references are zero and only the climb-rate
loop integrates: the contact holds the vehicle level and still, so nothing there is the loops'
to correct, and a torque or integral built up there would kick the lift-off.

Mode flags are floats 0/1 blended by multiplication (see ``geoavoid_mav.util.ops``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from geoavoid_mav.util.ops import Num, Ops
from sitl.control.params import ControlParams
from sitl.control.pid import Pid
from sitl.control.setpoints import (
    AttitudeHold,
    Idle,
    Land,
    PositionHold,
    Setpoint,
    Trajectory,
    VelocityYawRate,
)
from sitl.dynamics.model import Motors, State
from sitl.dynamics.params import AirframeParams


class Target:
    """The normalised form of every set-point, the cascade's input (floats or (N,) arrays).

    ``active`` 1 flying / 0 motors stopped. Horizontal: velocity feed-forward ``vx_ff``,
    ``vy_ff`` (m/s) plus ``kxy`` (1/s, 0 = no position loop) times (``x_r``, ``y_r``) - p, capped
    at ``vxy_max`` (m/s). Vertical alike (``kz``, ``z_r``, ``vz_ff``, ``vz_min``, ``vz_max``).
    Yaw: rate ``r_ff`` (rad/s, CCW) plus ``kpsi`` (1/s) times wrap(``psi_r`` - psi).
    ``ax_ff``, ``ay_ff`` (m/s^2): added to the velocity loop's horizontal acceleration.
    ``att`` 1: roll/pitch come from ``phi_c``, ``theta_c`` (rad) instead of the velocity loop.
    """

    __slots__ = (
        "active", "att", "ax_ff", "ay_ff", "kpsi", "kxy", "kz", "phi_c", "psi_r", "r_ff",
        "theta_c", "vx_ff", "vxy_max", "vy_ff", "vz_ff", "vz_max", "vz_min", "x_r", "y_r", "z_r",
    )

    def __init__(self, **values: Num) -> None:
        for name in self.__slots__:
            setattr(self, name, values.pop(name, 0.0))
        if values:
            raise TypeError(f"Target: unknown fields {sorted(values)}")


def target_from_setpoint(setpoint: Setpoint, control: ControlParams) -> Target:
    """The scalar :class:`Target` of one set-point, with the ``ControlParams`` limits applied."""
    c = control
    if isinstance(setpoint, Idle):
        return Target(active=0.0, vxy_max=c.max_speed_xy_mps)
    if isinstance(setpoint, VelocityYawRate):
        if setpoint.hold_altitude_m is not None:
            kz, z_r, vz_ff = c.pos_z_p_per_s, setpoint.hold_altitude_m, 0.0
        else:
            kz, z_r, vz_ff = 0.0, 0.0, float(setpoint.vz_mps)  # type: ignore[arg-type]
        return Target(
            active=1.0, vx_ff=setpoint.vx_mps, vy_ff=setpoint.vy_mps,
            vxy_max=c.max_speed_xy_mps, kz=kz, z_r=z_r, vz_ff=vz_ff,
            vz_min=-c.max_descent_mps, vz_max=c.max_climb_mps, r_ff=setpoint.yaw_rate_rad_s,
        )
    if isinstance(setpoint, PositionHold):
        return Target(
            active=1.0, kxy=c.pos_xy_p_per_s, x_r=setpoint.x_m, y_r=setpoint.y_m,
            vxy_max=min(setpoint.max_speed_mps or c.max_speed_xy_mps, c.max_speed_xy_mps),
            kz=c.pos_z_p_per_s, z_r=setpoint.z_m,
            vz_min=-min(setpoint.max_descent_mps or c.max_descent_mps, c.max_descent_mps),
            vz_max=min(setpoint.max_climb_mps or c.max_climb_mps, c.max_climb_mps),
            kpsi=c.heading_p_per_s, psi_r=setpoint.psi_rad,
        )
    if isinstance(setpoint, Trajectory):
        return Target(
            active=1.0, kxy=0.0 if setpoint.x_m is None else c.pos_xy_p_per_s,
            x_r=setpoint.x_m or 0.0, y_r=setpoint.y_m or 0.0,
            vx_ff=setpoint.vx_mps, vy_ff=setpoint.vy_mps, vxy_max=c.max_speed_xy_mps,
            kz=0.0 if setpoint.z_m is None else c.pos_z_p_per_s, z_r=setpoint.z_m or 0.0,
            vz_ff=setpoint.vz_mps, vz_min=-c.max_descent_mps, vz_max=c.max_climb_mps,
            kpsi=0.0 if setpoint.psi_rad is None else c.heading_p_per_s,
            psi_r=setpoint.psi_rad or 0.0, r_ff=setpoint.yaw_rate_rad_s,
            ax_ff=setpoint.ax_mps2, ay_ff=setpoint.ay_mps2,
        )
    if isinstance(setpoint, Land):
        rate = min(setpoint.descent_rate_mps, c.max_descent_mps)
        return Target(
            active=1.0, kxy=c.pos_xy_p_per_s, x_r=setpoint.x_m, y_r=setpoint.y_m,
            vxy_max=c.max_speed_xy_mps, vz_ff=-rate, vz_min=-rate, vz_max=c.max_climb_mps,
            kpsi=c.heading_p_per_s, psi_r=setpoint.psi_rad,
        )
    if isinstance(setpoint, AttitudeHold):
        return Target(
            active=1.0, att=1.0, vxy_max=c.max_speed_xy_mps, kz=c.pos_z_p_per_s,
            z_r=setpoint.hold_altitude_m, vz_min=-c.max_descent_mps, vz_max=c.max_climb_mps,
            r_ff=setpoint.yaw_rate_rad_s, phi_c=setpoint.phi_rad, theta_c=setpoint.theta_rad,
        )
    raise TypeError(f"not a set-point: {setpoint!r}")


def u_from_attitude(phi: Num, theta: Num, psi: Num, ops: Ops) -> tuple[Num, Num]:
    """Eq. (3): the horizontal thrust directions u_x, u_y of an attitude (x'' = U1/m u_x)."""
    sphi, cphi = ops.sin(phi), ops.cos(phi)
    sth = ops.sin(theta)
    spsi, cpsi = ops.sin(psi), ops.cos(psi)
    return (cphi * sth * cpsi + sphi * spsi, cphi * sth * spsi - sphi * cpsi)


def attitude_from_u(ux: Num, uy: Num, sin_psi: Num, cos_psi: Num, ops: Ops) -> tuple[Num, Num]:
    """Eq. (4): the roll and pitch set-points phi_r, theta_r that give (u_x, u_y) at heading psi.

    The asin arguments are clipped to [-1, 1], so an infeasible (u_x, u_y) gives the nearest
    attitude instead of NaN.
    """
    clip = ops.clip
    phi_r = ops.asin(clip(ux * sin_psi - uy * cos_psi, -1.0, 1.0))
    theta_r = ops.asin(clip((ux * cos_psi + uy * sin_psi) / ops.cos(phi_r), -1.0, 1.0))
    return phi_r, theta_r


def make_mixer(
    airframe: AirframeParams, ops: Ops
) -> Callable[[Num, Num, Num, Num], Motors]:
    """The inverse of Eq. (2): (U1 N, U2, U3, U4 N m) -> motor speed commands W_1..4 (rad/s).

    W1^2 = U1/4b - U3/2lb + U4/4d      W2^2 = U1/4b - U2/2lb - U4/4d
    W3^2 = U1/4b + U3/2lb + U4/4d      W4^2 = U1/4b + U2/2lb - U4/4d

    Saturation is resolved in the order of the autopilots' sequential desaturation (roll and
    pitch, then thrust, then yaw): roll and pitch are mixed with the collective first, and if
    a W_i^2 leaves [W_min^2, W_max^2] the collective is shifted so the roll and pitch torques
    survive; then the yaw term is cut to the headroom left (the weak yaw torque of d = 1.3e-7
    would otherwise eat thrust); what still does not fit is clipped.
    """
    b = airframe.thrust_coeff_n_s2
    inv_4b = 1.0 / (4.0 * b)
    inv_2lb = 1.0 / (2.0 * airframe.arm_length_m * b)
    inv_4d = 1.0 / (4.0 * airframe.torque_coeff_n_m_s2)
    w2_min = airframe.motor_min_rad_s**2
    w2_max = airframe.motor_max_rad_s**2
    sqrt, clip, minimum, maximum = ops.sqrt, ops.clip, ops.minimum, ops.maximum
    max4, min4 = ops.max4, ops.min4

    def mix(u1: Num, u2: Num, u3: Num, u4: Num) -> Motors:
        coll = u1 * inv_4b
        roll = u2 * inv_2lb
        pitch = u3 * inv_2lb
        r1 = coll - pitch
        r2 = coll - roll
        r3 = coll + pitch
        r4 = coll + roll
        shift = minimum(0.0, w2_max - max4(r1, r2, r3, r4)) + maximum(
            0.0, w2_min - min4(r1, r2, r3, r4)
        )
        r1 = r1 + shift
        r2 = r2 + shift
        r3 = r3 + shift
        r4 = r4 + shift
        # Yaw adds to motors 1 and 3 and takes from 2 and 4: cut it to what both sides allow.
        room_up = minimum(w2_max - maximum(r1, r3), minimum(r2, r4) - w2_min)
        room_down = minimum(w2_max - maximum(r2, r4), minimum(r1, r3) - w2_min)
        yaw = clip(u4 * inv_4d, -maximum(room_down, 0.0), maximum(room_up, 0.0))
        return (
            sqrt(clip(r1 + yaw, w2_min, w2_max)),
            sqrt(clip(r2 - yaw, w2_min, w2_max)),
            sqrt(clip(r3 + yaw, w2_min, w2_max)),
            sqrt(clip(r4 - yaw, w2_min, w2_max)),
        )

    return mix


class Cascade:
    """The controller of one vehicle (scalar backend) or of N vehicles (numpy backend).

    ``dt_s`` is the control step (an integer multiple of the physics step, checked by the
    caller). ``zero`` is 0.0 for the scalar path or ``np.zeros(N)`` for the batch path.
    """

    def __init__(
        self, airframe: AirframeParams, control: ControlParams, dt_s: float, ops: Ops,
        zero: Num = 0.0,
    ) -> None:
        self.dt_s = dt_s
        self._ops = ops
        self._a = airframe
        self._c = control
        g = airframe.g_mps2
        self._tilt = math.radians(control.max_tilt_deg)
        self._tan_tilt = math.tan(self._tilt)
        self._cos_min = 0.5 * math.cos(self._tilt)
        a_xy_max = (g + control.max_accel_up_mps2) * self._tan_tilt
        self.vx = Pid(control.vel_xy, a_xy_max, dt_s, ops, zero)
        self.vy = Pid(control.vel_xy, a_xy_max, dt_s, ops, zero)
        self.vz = Pid(control.vel_z, 0.0, dt_s, ops, zero)  # limits are asymmetric: see update
        self.p = Pid(control.rate_rp, control.max_rp_accel_rad_s2, dt_s, ops, zero)
        self.q = Pid(control.rate_rp, control.max_rp_accel_rad_s2, dt_s, ops, zero)
        self.r = Pid(control.rate_yaw, control.max_yaw_accel_rad_s2, dt_s, ops, zero)
        self._mix = make_mixer(airframe, ops)
        self._u1_max = 4.0 * airframe.thrust_coeff_n_s2 * airframe.motor_max_rad_s**2

    def reset(self, keep: Num = 0.0) -> None:
        """Clear every integrator and derivative history (``keep`` 1.0 spares a vehicle)."""
        for pid in (self.vx, self.vy, self.vz, self.p, self.q, self.r):
            pid.reset(keep)

    def update(self, s: State, t: Target) -> Motors:
        """One control step: state (16 components) and target -> motor commands W_cmd (rad/s)."""
        o = self._ops
        c = self._c
        a = self._a
        sin, cos, sqrt, clip = o.sin, o.cos, o.sqrt, o.clip
        minimum, maximum = o.minimum, o.maximum
        (x, y, z, vx, vy, vz, phi, theta, psi, p, q, r, _w1, _w2, _w3, _w4) = s
        g = a.g_mps2
        active = t.active
        att = t.att

        # 1. velocity references
        vxr = t.vx_ff + t.kxy * (t.x_r - x)
        vyr = t.vy_ff + t.kxy * (t.y_r - y)
        speed = sqrt(vxr * vxr + vyr * vyr)
        scale = minimum(1.0, t.vxy_max / maximum(speed, 1e-9))
        # In attitude mode the velocity loop tracks the measurement: no error, no wind-up.
        vxr = att * vx + (1.0 - att) * vxr * scale
        vyr = att * vy + (1.0 - att) * vyr * scale
        vzr = clip(t.vz_ff + t.kz * (t.z_r - z), t.vz_min, t.vz_max)

        # 2. velocity PIDs -> accelerations; the tilt cap feeds their conditional integration
        ez = vzr - vz
        az_u = self.vz.compute(ez, vz)
        az = clip(az_u, -c.max_accel_down_mps2, c.max_accel_up_mps2)
        self.vz.integrate(ez, az_u, az)
        ex = vxr - vx
        ey = vyr - vy
        ax_u = self.vx.compute(ex, vx) + t.ax_ff
        ay_u = self.vy.compute(ey, vy) + t.ay_ff
        fz = g + az
        ah = sqrt(ax_u * ax_u + ay_u * ay_u)
        scale = minimum(1.0, fz * self._tan_tilt / maximum(ah, 1e-9))
        ax = ax_u * scale
        ay = ay_u * scale
        self.vx.integrate(ex, ax_u, ax)
        self.vy.integrate(ey, ay_u, ay)

        # 3. Eq. (3) and 4. Eq. (4)
        fn = sqrt(ax * ax + ay * ay + fz * fz)
        ux = ax / fn
        uy = ay / fn
        spsi = sin(psi)
        cpsi = cos(psi)
        phi_r, theta_r = attitude_from_u(ux, uy, spsi, cpsi, o)
        # On the ground the gear holds the vehicle level: ask for no attitude there, or the
        # motors would lift off spinning unevenly (a torque kick at lift-off).
        airborne = (z > 0.0) * 1.0
        phi_r = clip(att * t.phi_c + (1.0 - att) * phi_r, -self._tilt, self._tilt) * airborne
        theta_r = clip(att * t.theta_c + (1.0 - att) * theta_r, -self._tilt, self._tilt) * (
            airborne
        )

        # 5. thrust with tilt compensation
        u1 = a.mass_kg * fz / maximum(cos(phi) * cos(theta), self._cos_min)
        u1 = clip(u1, 0.0, self._u1_max)

        # 6. attitude P -> rate references; yaw rate reference
        max_rate = c.max_rp_rate_rad_s
        pr = clip(c.att_p_per_s * (phi_r - phi), -max_rate, max_rate)
        qr = clip(c.att_p_per_s * (theta_r - theta), -max_rate, max_rate)
        e_psi = t.psi_r - psi
        e_psi = o.atan2(sin(e_psi), cos(e_psi))
        rr = clip(t.r_ff + t.kpsi * e_psi, -c.max_yaw_rate_rad_s, c.max_yaw_rate_rad_s) * airborne

        # 7. rate PIDs -> torques
        u2 = a.ixx_kg_m2 * self.p.update(pr - p, p)
        u3 = a.iyy_kg_m2 * self.q.update(qr - q, q)
        u4 = a.izz_kg_m2 * self.r.update(rr - r, r)

        # 8. inverse of Eq. (2), desaturated roll/pitch first, then thrust, then yaw
        w1, w2, w3, w4 = self._mix(u1, u2, u3, u4)
        w1 = w1 * active
        w2 = w2 * active
        w3 = w3 * active
        w4 = w4 * active
        # Disarmed, nothing integrates. On the ground the contact holds the vehicle level and
        # still, so the horizontal and attitude errors there are not the loops' to integrate:
        # a wound roll integrator would kick at lift-off. The climb-rate loop keeps its own.
        self.vz.integral = self.vz.integral * active
        keep = active * airborne
        for pid in (self.vx, self.vy, self.p, self.q, self.r):
            pid.integral = pid.integral * keep
        return (w1, w2, w3, w4)
