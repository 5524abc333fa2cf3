"""What the autopilot asks of the inner loops: frozen set-point dataclasses, frame E (ENU).

Every field is checked finite at construction (NaN never reaches a set-point; the error names
the field). Magnitudes are saturated by the cascade to ``ControlParams`` limits, not here, so a
set-point may ask for more than the vehicle can give.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from geoavoid_mav.errors import ConfigError


def _check_finite(obj: object) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(
                f"{type(obj).__name__}.{f.name}: expected a number, got {value!r}"
            )
        if not math.isfinite(value):
            raise ConfigError(f"{type(obj).__name__}.{f.name}: must be finite, got {value!r}")


@dataclass(frozen=True, slots=True)
class VelocityYawRate:
    """Fly at a velocity (frame E, m/s) turning at a yaw rate (paper sign: CCW positive, rad/s).

    Vertically give exactly one of ``vz_mps`` (climb rate, up positive) or ``hold_altitude_m``
    (altitude above the ground z = 0, held by the altitude P loop).
    """

    vx_mps: float
    vy_mps: float
    vz_mps: float | None = None
    hold_altitude_m: float | None = None
    yaw_rate_rad_s: float = 0.0

    def __post_init__(self) -> None:
        _check_finite(self)
        if (self.vz_mps is None) == (self.hold_altitude_m is None):
            raise ConfigError(
                "VelocityYawRate: give exactly one of vz_mps and hold_altitude_m, got "
                f"vz_mps={self.vz_mps!r}, hold_altitude_m={self.hold_altitude_m!r}"
            )


@dataclass(frozen=True, slots=True)
class PositionHold:
    """Go to and hold a point (frame E, m) and heading ``psi_rad`` (CCW from east).

    The hold, brake and loiter of an autopilot, and take-off (a hold above the start point).
    ``max_speed_mps`` / ``max_climb_mps`` / ``max_descent_mps`` cap the approach (None: the
    ``ControlParams`` limit), which makes take-off a climb at a limited rate.
    """

    x_m: float
    y_m: float
    z_m: float
    psi_rad: float
    max_speed_mps: float | None = None
    max_climb_mps: float | None = None
    max_descent_mps: float | None = None

    def __post_init__(self) -> None:
        _check_finite(self)
        for name in ("max_speed_mps", "max_climb_mps", "max_descent_mps"):
            value = getattr(self, name)
            if value is not None and value <= 0.0:
                raise ConfigError(f"PositionHold.{name}: must be > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class Trajectory:
    """A companion's position and / or velocity target with a heading or a yaw rate (frame E).

    What an autopilot's guided / offboard position controller flies for a position-target
    message: horizontally the point (``x_m``, ``y_m``; both or neither) plus the velocity
    feed-forward (``vx_mps``, ``vy_mps``); vertically the altitude ``z_m`` (above the ground)
    plus ``vz_mps``, or only the climb rate ``vz_mps`` when ``z_m`` is None; the heading
    ``psi_rad`` (CCW from east) plus the yaw-rate feed-forward, or only the yaw rate when
    ``psi_rad`` is None; ``ax_mps2``, ``ay_mps2`` a horizontal acceleration feed-forward (the
    shaped path of ``sitl.control.shaping``).
    """

    x_m: float | None = None
    y_m: float | None = None
    z_m: float | None = None
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    vz_mps: float = 0.0
    psi_rad: float | None = None
    yaw_rate_rad_s: float = 0.0
    ax_mps2: float = 0.0
    ay_mps2: float = 0.0

    def __post_init__(self) -> None:
        _check_finite(self)
        if (self.x_m is None) != (self.y_m is None):
            raise ConfigError(
                f"Trajectory: give both or neither of x_m and y_m, got {self.x_m!r}, {self.y_m!r}"
            )


@dataclass(frozen=True, slots=True)
class Land:
    """Descend at ``descent_rate_mps`` over (x_m, y_m) holding ``psi_rad`` until the ground.

    On the ground the climb-rate loop winds the thrust down to (g - 5 m/s^2) m, 49 % of the
    weight (the acceleration cap), and the vehicle sits; the autopilot sees
    ``SimVehicle.on_ground`` and disarms with :class:`Idle`.
    """

    x_m: float
    y_m: float
    psi_rad: float
    descent_rate_mps: float = 0.7

    def __post_init__(self) -> None:
        _check_finite(self)
        if self.descent_rate_mps <= 0.0:
            raise ConfigError(f"Land.descent_rate_mps: must be > 0, got {self.descent_rate_mps!r}")


@dataclass(frozen=True, slots=True)
class AttitudeHold:
    """Hold a roll and pitch (rad, Eq. (4)'s phi_r, theta_r), a yaw rate and an altitude.

    No horizontal position or velocity loop: the vehicle drifts with the wind (the stabilise /
    altitude-hold modes of an autopilot).
    """

    phi_rad: float
    theta_rad: float
    hold_altitude_m: float
    yaw_rate_rad_s: float = 0.0

    def __post_init__(self) -> None:
        _check_finite(self)


@dataclass(frozen=True, slots=True)
class Idle:
    """Disarmed: motors stopped. On the ground the vehicle stays; in the air it falls."""


Setpoint = VelocityYawRate | PositionHold | Trajectory | Land | AttitudeHold | Idle
