"""Physical parameters of the simulated quadcopter (paper Table 1 plus what Table 1 leaves out).

Rotor layout of Eq. (2) ('+' layout, body frame FLU: x forward, y left, z up, in the paper's
frame E with x east, y north, z up)::

              1 (front, +x, spins CW)
                     |
    4 (left, +y, CCW) -- + -- 2 (right, -y, CCW)
                     |
              3 (back, -x, spins CW)

This is the only layout Eq. (2) admits: ``U2 = b(-W2^2 + W4^2)`` is the roll torque about +x,
so motor 4 sits on +y (left) and motor 2 on -y (right); ``U3 = b(-W1^2 + W3^2)`` is the pitch
torque about +y (left), which a thrust at -x makes positive, so motor 3 is at the back (-x)
and motor 1 at the front (+x) (positive pitch theta is nose down and, by Eq. (1), accelerates
the vehicle forward);
``U4 = d(W1^2 - W2^2 + W3^2 - W4^2)`` is the yaw reaction torque, so motors 1 and 3 spin clockwise
seen from above (their drag torque on the frame is counter-clockwise, positive psi).

Eq. (2) as printed has no arm length in U2 and U3, which makes them forces, not torques; the
model it cites (ref. [60]) writes ``l*b``. We use ``U2 = l b (W4^2 - W2^2)`` and
``U3 = l b (W3^2 - W1^2)`` with ``arm_length_m`` l = 0.225 m (a 450 mm frame: 0.225 m arm plus
a 0.125 m propeller radius makes Table 1's R_mc = 0.35 m).
"""

from __future__ import annotations

import math

import msgspec

from geoavoid_mav.errors import ConfigError


class AirframeParams(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Airframe, rotor and aerodynamic parameters (SI units; Table 1 where it has them).

    ``drag_xy_n_s_m`` / ``drag_z_n_s_m``: linear drag on the air-relative velocity,
    F = -c (v - v_wind) per axis in frame E (rotor drag of a small multicopter is close to linear
    in airspeed at these speeds). Not in the paper's Eq. (1); 0 gives Eq. (1) exactly.
    """

    mass_kg: float = 1.12
    ixx_kg_m2: float = 0.0119
    iyy_kg_m2: float = 0.0119
    izz_kg_m2: float = 0.0223
    g_mps2: float = 9.81
    thrust_coeff_n_s2: float = 7.73213e-6  # b of Eq. (2): F_i = b W_i^2
    torque_coeff_n_m_s2: float = 1.27513e-7  # d of Eq. (2): yaw torque d W_i^2
    arm_length_m: float = 0.225
    radius_m: float = 0.35  # R_mc, propellers included
    motor_min_rad_s: float = 100.0  # armed idle speed
    motor_max_rad_s: float = 1000.0
    motor_time_constant_s: float = 0.025  # first-order lag: dW/dt = (W_cmd - W) / tau
    drag_xy_n_s_m: float = 0.25
    drag_z_n_s_m: float = 0.25

    @property
    def hover_motor_rad_s(self) -> float:
        """Motor speed at which four rotors carry the weight: sqrt(m g / 4 b)."""
        return math.sqrt(self.mass_kg * self.g_mps2 / (4.0 * self.thrust_coeff_n_s2))


FieldProblem = tuple[tuple[str | int, ...], str]  # (field path, message), for the YAML loader


def raise_field_problems(problems: list[FieldProblem], where: str) -> None:
    """Raise one ConfigError listing every problem as ``where.field: message`` (none: return)."""
    if not problems:
        return
    lines = tuple(
        ".".join([where, *(str(part) for part in path)]) + f": {message}"
        for path, message in problems
    )
    raise ConfigError(lines[0] if len(lines) == 1 else f"{len(lines)} problems in {where}", lines)


def airframe_problems(params: AirframeParams) -> list[FieldProblem]:
    """Every field that is out of range, as (field path, message)."""
    problems: list[FieldProblem] = []
    positive = (
        "mass_kg", "ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2", "g_mps2", "thrust_coeff_n_s2",
        "torque_coeff_n_m_s2", "arm_length_m", "radius_m", "motor_max_rad_s",
        "motor_time_constant_s",
    )
    for name in positive:
        value = getattr(params, name)
        if not (math.isfinite(value) and value > 0.0):
            problems.append(((name,), f"must be a finite number > 0, got {value!r}"))
    for name in ("motor_min_rad_s", "drag_xy_n_s_m", "drag_z_n_s_m"):
        value = getattr(params, name)
        if not (math.isfinite(value) and value >= 0.0):
            problems.append(((name,), f"must be a finite number >= 0, got {value!r}"))
    if not problems:
        hover = params.hover_motor_rad_s
        if params.motor_max_rad_s < 1.2 * hover:
            problems.append((("motor_max_rad_s",), (
                f"{params.motor_max_rad_s} leaves no climb margin; hover needs {hover:.1f} "
                f"rad/s, so it must be >= {1.2 * hover:.1f}"
            )))
        if params.motor_min_rad_s >= hover:
            problems.append((("motor_min_rad_s",), (
                f"{params.motor_min_rad_s} must be below the hover speed {hover:.1f} rad/s"
            )))
    return problems


def validate_airframe(params: AirframeParams, where: str = "airframe") -> None:
    """Raise ConfigError naming every field that is out of range."""
    raise_field_problems(airframe_problems(params), where)
