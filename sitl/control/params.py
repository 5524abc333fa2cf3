"""Gains and limits of the inner control cascade (``sitl.control.cascade``).

Tuned on the Table 1 airframe (``configs/vehicles/quad_table1.yaml``); the measured step
responses are in ``docs/sitl-physics.md``.
"""

from __future__ import annotations

import math

import msgspec

from sitl.control.pid import PidGains, gains_problems
from sitl.dynamics.params import FieldProblem, raise_field_problems


def _default_vel_xy() -> PidGains:
    return PidGains(kp=3.0, ki=1.0, kd=0.0, i_limit=3.0)


def _default_vel_z() -> PidGains:
    return PidGains(kp=5.0, ki=2.0, kd=0.0, i_limit=3.0)


def _default_rate_rp() -> PidGains:
    return PidGains(kp=20.0, ki=10.0, kd=0.0, i_limit=20.0)


def _default_rate_yaw() -> PidGains:
    return PidGains(kp=10.0, ki=4.0, kd=0.0, i_limit=2.0)


class ControlParams(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The cascade of the paper's inner loop (Fig. 5), outermost first.

    Position P (1/s) -> velocity PID (out m/s^2) -> Eq. (3), Eq. (4) -> attitude P (1/s) ->
    rate PID (out rad/s^2, times the inertia gives U2..U4) -> inverse of Eq. (2).
    """

    pos_xy_p_per_s: float = 1.0
    pos_z_p_per_s: float = 1.5
    heading_p_per_s: float = 2.5
    vel_xy: PidGains = msgspec.field(default_factory=_default_vel_xy)
    vel_z: PidGains = msgspec.field(default_factory=_default_vel_z)
    att_p_per_s: float = 8.0
    rate_rp: PidGains = msgspec.field(default_factory=_default_rate_rp)
    rate_yaw: PidGains = msgspec.field(default_factory=_default_rate_yaw)
    max_tilt_deg: float = 35.0
    max_speed_xy_mps: float = 12.0
    max_climb_mps: float = 3.0
    max_descent_mps: float = 2.0
    max_accel_up_mps2: float = 6.0
    max_accel_down_mps2: float = 5.0
    max_rp_rate_rad_s: float = 6.0
    max_yaw_rate_rad_s: float = 3.0
    max_rp_accel_rad_s2: float = 80.0
    max_yaw_accel_rad_s2: float = 5.0
    # Shape a companion's GUIDED velocity as the personality's real autopilot does
    # (sitl.control.shaping; ArduCopter's AC_PosControl). Off by default: the service's
    # figures against our SITL are tuned without it (docs/sitl.md).
    autopilot_shaping: bool = False


def control_problems(params: ControlParams) -> list[FieldProblem]:
    """Every field that is out of range, as (field path, message)."""
    problems: list[FieldProblem] = []
    for name in ("vel_xy", "vel_z", "rate_rp", "rate_yaw"):
        problems += [((name, *path), msg) for path, msg in gains_problems(getattr(params, name))]
    for name in (
        "pos_xy_p_per_s", "pos_z_p_per_s", "heading_p_per_s", "att_p_per_s", "max_speed_xy_mps",
        "max_climb_mps", "max_descent_mps", "max_accel_up_mps2", "max_accel_down_mps2",
        "max_rp_rate_rad_s", "max_yaw_rate_rad_s", "max_rp_accel_rad_s2", "max_yaw_accel_rad_s2",
    ):
        value = getattr(params, name)
        if not (math.isfinite(value) and value > 0.0):
            problems.append(((name,), f"must be a finite number > 0, got {value!r}"))
    if not (0.0 < params.max_tilt_deg < 80.0):
        problems.append(
            (("max_tilt_deg",), f"must be in (0, 80) degrees, got {params.max_tilt_deg!r}")
        )
    return problems


def validate_control(params: ControlParams, where: str = "control") -> None:
    """Raise ConfigError naming every field that is out of range."""
    raise_field_problems(control_problems(params), where)
