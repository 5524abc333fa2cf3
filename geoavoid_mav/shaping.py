"""Setpoint shaping: the guidance core's command made into the setpoint the autopilot flies.

The guidance core (Eq. 7-33) commands a unicycle in the paper's frame (ENU, psi CCW from
east): a speed along the heading psi and a heading rate omega, or a velocity (ESCAPE,
APPROACH). A multicopter's autopilot flies a velocity and a yaw rate through a velocity loop
that lags its command. These rules sit between the two, in this order:

1. **Heading** (:func:`heading_rad`): psi of Eq. (5), (7) and (17) is the direction of the
   velocity v_m, so the measured ground track once faster than ``HEADING_SPEED_MPS``; below
   it the track is noise and the heading the laws last commanded (``psi_cmd``) stands in, or
   the nose (``psi_meas``) before any command.
2. **Lag margin** (:func:`grown_radius_m`): the laws ride the risk circle of Eq. (12) exactly;
   the autopilot's velocity loop lags, so the real track sags inside it. The laws are served
   obstacles grown by ``lag_margin_m``.
3. **Lead** (:func:`shape_guidance`): in TRACK / AVOID the velocity is commanded along
   ``psi + omega * lead_s``: with the loop about a first-order lag of ``lead_s`` the real
   velocity then turns at omega, the unicycle the laws assume. Other modes fly the command's
   own (vx, vy).
4. **Yaw**: yaw rate = omega + ``yaw_kp_per_s`` * wrap(direction - psi_meas) (the nose
   follows the led direction; no P term without a measured yaw). The next ``psi_cmd`` is
   psi + omega dt.
5. **Altitude hold** (:func:`altitude_hold_vz`): vz = ``alt_kp_per_s`` (h - altitude),
   clipped to ``vz_max_mps`` (the paper's laws are planar: Section 5.1, constant h).
6. **Saturation** (:func:`saturate`): a non-finite value becomes 0 (the horizontal pair
   together), the horizontal speed is scaled to ``v_max_mps``, vz and the yaw rate clipped.

Every function is written once against an :class:`~geoavoid_mav.util.ops.Ops` backend, like
:mod:`geoavoid_mav.guidance.laws`: :data:`SCALAR_OPS` with floats (the service, one vehicle
per tick) and :data:`NUMPY_OPS` with (N,) arrays (the batch simulator). A unit test holds the
two to the same numbers (tests/test_shaping.py). No I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from geoavoid_mav.frames import wrap_pi
from geoavoid_mav.guidance.types import Mode
from geoavoid_mav.util.ops import SCALAR_OPS, Num, Ops

HEADING_SPEED_MPS = 0.5  # below this the ground track's direction is not a heading
_UNICYCLE_MAX_MODE = int(Mode.AVOID)  # TRACK (0) and AVOID (1) command speed and omega


@dataclass(frozen=True, slots=True)
class ShapingParams:
    """The service's parameters around the guidance core (GA_* names in brackets).

    yaw_kp_per_s: nose-to-heading P gain [GA_YAW_KP]. lead_s: velocity-loop lag led along
    omega, the autopilot's own shaping included [GA_LEAD_T + allowance]. lag_margin_m:
    obstacle growth for the loop lag [GA_LAG_MARG + allowance]. alt_kp_per_s: altitude hold
    P gain [GA_ALT_KP]. vz_max_mps, v_max_mps, omega_max_rad_s: the limits [GA_VZ_MAX,
    GA_V_MAX, GA_W_MAX]. heading_speed_mps: the ground speed above which the track is the
    heading.
    """

    yaw_kp_per_s: float = 2.0
    lead_s: float = 0.3
    lag_margin_m: float = 0.15
    alt_kp_per_s: float = 1.0
    vz_max_mps: float = 1.0
    v_max_mps: float = 4.0
    omega_max_rad_s: float = 3.0
    heading_speed_mps: float = HEADING_SPEED_MPS


@dataclass(frozen=True, slots=True)
class ShapedSetpoint:
    """One setpoint in ENU (floats for one vehicle, (N,) arrays for many), saturated.

    vx/vy/vz_enu_mps: velocity east, north, up. yaw_rate_enu_rad_s: CCW positive.
    psi_cmd_rad: the heading the laws commanded (the next tick's stand-in heading).
    """

    vx_enu_mps: Num
    vy_enu_mps: Num
    vz_enu_mps: Num
    yaw_rate_enu_rad_s: Num
    psi_cmd_rad: Num


def _finite(value: Num, ops: Ops) -> Num:
    # abs(NaN) < inf and abs(inf) < inf are both False: isfinite with the backends' operators.
    return ops.abs(value) < math.inf


def heading_rad(
    vx_enu_mps: Num,
    vy_enu_mps: Num,
    psi_cmd_rad: Num,
    psi_meas_rad: Num,
    params: ShapingParams,
    *,
    ops: Ops = SCALAR_OPS,
) -> Num:
    """Rule 1: the ground track's direction when moving, else ``psi_cmd`` (if finite), else
    the measured nose ``psi_meas``."""
    o = ops
    stand_in = o.where(_finite(psi_cmd_rad, o), psi_cmd_rad, psi_meas_rad)
    moving = o.hypot(vx_enu_mps, vy_enu_mps) >= params.heading_speed_mps
    return o.where(moving, o.atan2(vy_enu_mps, vx_enu_mps), stand_in)


def grown_radius_m(radius_m: Num, params: ShapingParams) -> Num:
    """Rule 2: the obstacle radius the laws are served (grown by the lag margin)."""
    return radius_m + params.lag_margin_m


def altitude_hold_vz(
    altitude_up_m: Num, altitude_target_m: Num, params: ShapingParams, *, ops: Ops = SCALAR_OPS
) -> Num:
    """Rule 5: vz (up) = kp (h - altitude), clipped to +/- vz_max; 0 when either is unknown
    (NaN or infinite: no vertical motion, never a NaN setpoint)."""
    o = ops
    error_up_m = o.sub(altitude_target_m, altitude_up_m)
    ok = _finite(error_up_m, o) & _finite(params.alt_kp_per_s, o)
    error_up_m = o.where(ok, error_up_m, 0.0)
    vz = o.clip(params.alt_kp_per_s * error_up_m, -params.vz_max_mps, params.vz_max_mps)
    return o.where(ok, vz, 0.0)


def saturate(
    vx_enu_mps: Num,
    vy_enu_mps: Num,
    vz_enu_mps: Num,
    yaw_rate_enu_rad_s: Num,
    psi_cmd_rad: Num,
    params: ShapingParams,
    *,
    ops: Ops = SCALAR_OPS,
) -> ShapedSetpoint:
    """Rule 6: non-finite -> 0 (vx and vy together), speed scaled to v_max, vz and the yaw
    rate clipped to their limits (the arithmetic of the SetpointWriter's own check)."""
    o = ops
    xy_ok = _finite(vx_enu_mps, o) & _finite(vy_enu_mps, o)
    vx = o.where(xy_ok, vx_enu_mps, 0.0)
    vy = o.where(xy_ok, vy_enu_mps, 0.0)
    speed = o.hypot(vx, vy)
    over = speed > params.v_max_mps
    scale = o.where(over, params.v_max_mps / o.maximum(speed, 1e-300), 1.0)
    vz = o.where(_finite(vz_enu_mps, o), vz_enu_mps, 0.0)
    yaw = o.where(_finite(yaw_rate_enu_rad_s, o), yaw_rate_enu_rad_s, 0.0)
    return ShapedSetpoint(
        vx_enu_mps=o.where(over, vx * scale, vx),
        vy_enu_mps=o.where(over, vy * scale, vy),
        vz_enu_mps=o.clip(vz, -params.vz_max_mps, params.vz_max_mps),
        yaw_rate_enu_rad_s=o.clip(yaw, -params.omega_max_rad_s, params.omega_max_rad_s),
        psi_cmd_rad=psi_cmd_rad,
    )


def shape_guidance(
    psi_rad: Num,
    psi_meas_rad: Num,
    mode: Num,
    speed_mps: Num,
    omega_rad_s: Num,
    vx_mps: Num,
    vy_mps: Num,
    vz_enu_mps: Num,
    dt_s: float,
    params: ShapingParams,
    *,
    ops: Ops = SCALAR_OPS,
) -> ShapedSetpoint:
    """Rules 3, 4 and 6 for one guidance command (``mode``, ``speed_mps``, ``omega_rad_s``,
    ``vx_mps``, ``vy_mps`` of :class:`~geoavoid_mav.guidance.Command`), flown from heading
    ``psi_rad`` (rule 1) with the nose at ``psi_meas_rad``; ``vz_enu_mps`` from rule 5."""
    o = ops
    direction = psi_rad + omega_rad_s * params.lead_s
    unicycle = mode <= _UNICYCLE_MAX_MODE
    vx = o.where(unicycle, speed_mps * o.cos(direction), vx_mps)
    vy = o.where(unicycle, speed_mps * o.sin(direction), vy_mps)
    yaw_p = params.yaw_kp_per_s * wrap_pi(direction - psi_meas_rad)
    yaw = omega_rad_s + o.where(_finite(psi_meas_rad, o), yaw_p, 0.0)
    psi_cmd = wrap_pi(psi_rad + omega_rad_s * dt_s)
    return saturate(vx, vy, vz_enu_mps, yaw, psi_cmd, params, ops=o)


def hover(vz_enu_mps: Num, psi_cmd_rad: Num, params: ShapingParams, *, ops: Ops = SCALAR_OPS
          ) -> ShapedSetpoint:
    """No horizontal motion and no yaw rate; the altitude hold's vz (rule 5) still flies."""
    zero = vz_enu_mps * 0.0
    return saturate(zero, zero, vz_enu_mps, zero, psi_cmd_rad, params, ops=ops)


__all__ = [
    "HEADING_SPEED_MPS", "ShapedSetpoint", "ShapingParams", "altitude_hold_vz", "grown_radius_m",
    "heading_rad", "hover", "saturate", "shape_guidance",
]
