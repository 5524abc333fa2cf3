"""Kinematic shaping of a companion's velocity command, as ArduCopter's GUIDED mode does it.

ArduCopter 4.6 does not hand a GUIDED velocity to its velocity loop as it comes: the position
controller (``AC_PosControl::input_vel_accel_xy``) moves a desired velocity and acceleration
toward it with ``shape_vel_accel_xy`` (``AP_Math/control.cpp``), integrates them into a desired
position, and its position and velocity loops then track that kinematic path with the
acceleration as a feed-forward. The shaping, one step ``dt``:

- ``kpa = jerk_max / accel_max`` (1/s; WPNAV_ACCEL 250 cm/s^2, PSC_JERK_XY 5 m/s^3 -> 2 /s,
  the 0.5 s time constant);
- correction ``sqrt_controller(v_cmd - v_des, kpa, jerk_max, dt)``: linear ``kpa * e`` up to
  ``jerk_max / kpa^2``, square-root beyond (the acceleration a jerk-limited stop needs), never
  more than ``|e| / dt``; its length capped at ``accel_max``;
- the desired acceleration moves toward it by at most ``jerk_max * dt`` (``shape_accel_xy``);
- ``v_des += a_des dt``, ``p_des += v_des dt + a_des dt^2 / 2``.

The shaped path goes to the cascade as a :class:`~sitl.control.setpoints.Trajectory`
(position, velocity and acceleration feed-forward). Only the horizontal plane is shaped; the
vertical keeps the cascade's own climb-rate loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl.control.setpoints import Trajectory, VelocityYawRate


@dataclass(frozen=True, slots=True)
class ShapingLimits:
    """The kinematic limits of the shaping: ``accel_max_mps2`` and ``jerk_max_mps3`` (> 0)."""

    accel_max_mps2: float
    jerk_max_mps3: float

    @property
    def time_constant_s(self) -> float:
        """accel_max / jerk_max: the e-folding time of a small velocity step."""
        return self.accel_max_mps2 / self.jerk_max_mps3


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt_s: float) -> float:
    """ArduPilot's square-root controller on a scalar ``error`` (its length for a vector).

    Linear ``p * error`` within ``second_ord_lim / p^2`` of zero; beyond, the square root that
    stops the error at the limited second derivative; never more than would cross zero in one
    step (``|error| / dt``).
    """
    if second_ord_lim <= 0.0:
        out = error * p
    elif p <= 0.0:
        out = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error)
    else:
        linear_dist = second_ord_lim / (p * p)
        if abs(error) > linear_dist:
            out = math.copysign(
                math.sqrt(2.0 * second_ord_lim * (abs(error) - linear_dist / 2.0)), error
            )
        else:
            out = error * p
    if dt_s > 0.0:
        bound = abs(error) / dt_s
        out = max(-bound, min(bound, out))
    return out


class VelocityShaper:
    """The desired position, velocity and acceleration ArduCopter's position controller keeps.

    :meth:`reset` starts the path at the vehicle (its position and velocity, no acceleration:
    ``init_xy_controller``); :meth:`step` advances it one control period toward a velocity
    command and returns the :class:`Trajectory` the cascade flies. Memory is constant.
    """

    __slots__ = ("_ax", "_ay", "_dt_s", "_limits", "_vx", "_vy", "_x", "_y", "engaged")

    def __init__(self, limits: ShapingLimits, dt_s: float) -> None:
        self._limits = limits
        self._dt_s = dt_s
        self._x = self._y = self._vx = self._vy = self._ax = self._ay = 0.0
        self.engaged = False  # False: the next step starts from the vehicle's state

    def set_limits(self, limits: ShapingLimits) -> None:
        """New limits (a parameter changed); the path in progress carries on."""
        self._limits = limits

    def reset(self, x_m: float, y_m: float, vx_mps: float, vy_mps: float) -> None:
        """Start the path where the vehicle is, at its velocity."""
        self._x, self._y, self._vx, self._vy = x_m, y_m, vx_mps, vy_mps
        self._ax = self._ay = 0.0
        self.engaged = True

    def step(self, command: VelocityYawRate) -> Trajectory:
        """Advance one period toward ``command``'s horizontal velocity (frame E)."""
        lim = self._limits
        dt = self._dt_s
        kpa = lim.jerk_max_mps3 / lim.accel_max_mps2
        ex = command.vx_mps - self._vx
        ey = command.vy_mps - self._vy
        e = math.hypot(ex, ey)
        tx = ty = 0.0
        if e > 1e-9:
            # the correction along the error, its length from the square-root controller
            mag = min(sqrt_controller(e, kpa, lim.jerk_max_mps3, dt), lim.accel_max_mps2)
            tx, ty = ex / e * mag, ey / e * mag
        dax = tx - self._ax
        day = ty - self._ay
        da = math.hypot(dax, day)
        step_max = lim.jerk_max_mps3 * dt
        if da > step_max:
            dax, day = dax / da * step_max, day / da * step_max
        self._ax += dax
        self._ay += day
        self._x += self._vx * dt + 0.5 * self._ax * dt * dt
        self._y += self._vy * dt + 0.5 * self._ay * dt * dt
        self._vx += self._ax * dt
        self._vy += self._ay * dt
        if command.hold_altitude_m is not None:
            z_m, vz_mps = command.hold_altitude_m, 0.0
        else:
            z_m, vz_mps = None, float(command.vz_mps or 0.0)
        return Trajectory(
            x_m=self._x, y_m=self._y, z_m=z_m, vx_mps=self._vx, vy_mps=self._vy,
            vz_mps=vz_mps, yaw_rate_rad_s=command.yaw_rate_rad_s,
            ax_mps2=self._ax, ay_mps2=self._ay,
        )
