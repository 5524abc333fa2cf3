"""Velocity + yaw-rate setpoints to the autopilot: SET_POSITION_TARGET_LOCAL_NED, 0x05C7.

Input is the guidance command in the paper's frame (ENU: vx east, vy north, vz up, omega
counter-clockwise; the paper's v cos psi, v sin psi and omega of Eq. 5), converted to the NED
wire frame only through :mod:`geoavoid_mav.frames`. Every setpoint is checked before it is
encoded:

- a non-finite horizontal component zeroes the whole horizontal velocity (a half-valid vector
  points somewhere nobody chose); a non-finite vz or yaw rate becomes 0. Each replaced value
  is counted in ``nan_replaced``: a NaN never reaches the wire.
- the horizontal speed is limited to ``v_max_mps`` keeping its direction, |vz| to
  ``vz_max_mps``, |yaw rate| to ``yaw_rate_max_rad_s``; each setpoint that needed it counts
  once in ``saturated``.

The yaw rate is always sent explicitly (bit 11 of the mask clear): ArduPilot falls back to its
own auto-yaw when a velocity setpoint carries no yaw rate. ``time_boot_ms`` echoes the
LOCAL_POSITION_NED being answered, which is the lockstep contract of the SITL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.frames import ned_from_enu, yawrate_ned_from_omega_enu
from geoavoid_mav.mavlink.link import MessageLink
from geoavoid_mav.mavlink.messages import (
    AUTOPILOT_COMPONENT_ID,
    SYSTEM_ID,
    TYPE_MASK_VELOCITY_YAW_RATE,
    mavlink,
)

_UINT32_MAX = 0xFFFFFFFF


@dataclass(frozen=True)
class SetpointLimits:
    """Saturation limits of every setpoint.

    Fields:
        v_max_mps: horizontal speed limit, m/s (norm of vx, vy).
        vz_max_mps: vertical speed limit, m/s (either direction).
        yaw_rate_max_rad_s: yaw-rate limit, rad/s (either direction).
    """

    v_max_mps: float = 3.0
    vz_max_mps: float = 1.0
    yaw_rate_max_rad_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("v_max_mps", "vz_max_mps", "yaw_rate_max_rad_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise ConfigError(f"{name}: {value!r} is not a limit > 0")


@dataclass(frozen=True)
class SentSetpoint:
    """What went on the wire (NED frame, after the checks).

    Fields:
        time_boot_ms: the echoed autopilot time stamp, ms.
        vx_ned_mps / vy_ned_mps / vz_ned_mps: velocity north, east, down, m/s.
        yaw_rate_ned_rad_s: yaw rate, clockwise positive seen from above, rad/s.
        saturated: a limit was applied.
        nan_replaced: how many input values were non-finite and replaced by 0 (0..4).
    """

    time_boot_ms: int
    vx_ned_mps: float
    vy_ned_mps: float
    vz_ned_mps: float
    yaw_rate_ned_rad_s: float
    saturated: bool
    nan_replaced: int


@dataclass(frozen=True)
class SetpointStats:
    """Counters since the writer was made.

    Fields:
        sent: setpoints sent.
        saturated: setpoints that needed a limit.
        nan_replaced: non-finite input values replaced by zero.
    """

    sent: int = 0
    saturated: int = 0
    nan_replaced: int = 0


def _clip(value: float, limit: float) -> tuple[float, bool]:
    if value > limit:
        return limit, True
    if value < -limit:
        return -limit, True
    return value, False


class SetpointWriter:
    """Sends SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, type_mask 0x05C7)."""

    def __init__(
        self,
        link: MessageLink,
        target: tuple[int, int] = (SYSTEM_ID, AUTOPILOT_COMPONENT_ID),
        limits: SetpointLimits | None = None,
    ) -> None:
        self._link = link
        self.target = target
        self.limits = limits if limits is not None else SetpointLimits()
        self._sent = 0
        self._saturated = 0
        self._nan_replaced = 0
        self.last: SentSetpoint | None = None

    @property
    def stats(self) -> SetpointStats:
        return SetpointStats(self._sent, self._saturated, self._nan_replaced)

    def send(
        self,
        vx_enu_mps: float,
        vy_enu_mps: float,
        omega_enu_rad_s: float,
        *,
        time_boot_ms: int,
        vz_enu_mps: float = 0.0,
    ) -> SentSetpoint:
        """Check, convert (ENU -> NED through ``frames``) and send one setpoint.

        ``time_boot_ms`` is that of the LOCAL_POSITION_NED this answers (uint32; ValueError
        otherwise, a caller bug).
        """
        if isinstance(time_boot_ms, bool) or not 0 <= int(time_boot_ms) <= _UINT32_MAX:
            raise ValueError(f"time_boot_ms: {time_boot_ms!r} is not a uint32")
        limits = self.limits
        replaced = 0
        vx, vy = float(vx_enu_mps), float(vy_enu_mps)
        if not (math.isfinite(vx) and math.isfinite(vy)):
            replaced += (not math.isfinite(vx)) + (not math.isfinite(vy))
            vx, vy = 0.0, 0.0
        vz = float(vz_enu_mps)
        if not math.isfinite(vz):
            replaced += 1
            vz = 0.0
        omega = float(omega_enu_rad_s)
        if not math.isfinite(omega):
            replaced += 1
            omega = 0.0
        saturated = False
        speed = math.hypot(vx, vy)
        if speed > limits.v_max_mps:
            scale = limits.v_max_mps / speed
            vx, vy = vx * scale, vy * scale
            saturated = True
        vz, clipped_z = _clip(vz, limits.vz_max_mps)
        omega, clipped_w = _clip(omega, limits.yaw_rate_max_rad_s)
        saturated = saturated or clipped_z or clipped_w
        vn, ve, vd = ned_from_enu(vx, vy, vz)
        yaw_rate = yawrate_ned_from_omega_enu(omega)
        self._transmit(int(time_boot_ms), vn, ve, vd, yaw_rate)
        self._sent += 1
        self._saturated += saturated
        self._nan_replaced += replaced
        self.last = SentSetpoint(int(time_boot_ms), vn, ve, vd, yaw_rate, saturated, replaced)
        return self.last

    def send_zero(self, *, time_boot_ms: int) -> SentSetpoint:
        """Stop: zero velocity and zero yaw rate (still an explicit yaw rate)."""
        return self.send(0.0, 0.0, 0.0, time_boot_ms=time_boot_ms, vz_enu_mps=0.0)

    def _transmit(
        self, time_boot_ms: int, vn: float, ve: float, vd: float, yaw_rate: float
    ) -> None:
        self._link.send(
            self._link.mav.set_position_target_local_ned_encode(
                time_boot_ms,
                self.target[0],
                self.target[1],
                mavlink.MAV_FRAME_LOCAL_NED,
                TYPE_MASK_VELOCITY_YAW_RATE,
                0.0, 0.0, 0.0,
                vn, ve, vd,
                0.0, 0.0, 0.0,
                0.0,
                yaw_rate,
            )
        )
