"""The pipeline's first stage: the autopilot's messages decoded once into typed values.

:class:`PositionSample` is a LOCAL_POSITION_NED as it came (NED, autopilot ms);
:func:`snapshot` turns it, with the newest ATTITUDE's yaw and home's height, into the
:class:`Snapshot` the later stages read: the paper's frame (ENU, psi CCW from east), altitude
above home, seconds. Every frame conversion goes through :mod:`geoavoid_mav.frames`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from geoavoid_mav.frames import enu_from_ned, psi_enu_from_yaw_ned
from geoavoid_mav.mavlink.typed import LocalPositionNed


@dataclass(frozen=True, slots=True)
class PositionSample:
    """A LOCAL_POSITION_NED's fields (same names, NED metres and m/s, ms of autopilot time);
    :meth:`extrapolated` dead-reckons it between samples for the guidance-rate timer tick."""

    time_boot_ms: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float

    @classmethod
    def of(cls, msg: LocalPositionNed) -> PositionSample:
        return cls(
            int(msg.time_boot_ms),
            float(msg.x),
            float(msg.y),
            float(msg.z),
            float(msg.vx),
            float(msg.vy),
            float(msg.vz),
        )

    def extrapolated(self, time_boot_ms: int) -> PositionSample:
        dt = (time_boot_ms - self.time_boot_ms) / 1000.0
        return replace(
            self,
            time_boot_ms=time_boot_ms,
            x=self.x + self.vx * dt,
            y=self.y + self.vy * dt,
            z=self.z + self.vz * dt,
        )


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The vehicle at one LOCAL_POSITION_NED, in the paper's frame.

    t_ms / t_s: autopilot time. x_m, y_m: position east, north. altitude_m: height above
    home (up). vx_mps, vy_mps: ground velocity east, north. psi_meas_rad: the nose's heading
    (ENU, CCW from east; NaN without an ATTITUDE).
    """

    t_ms: int
    t_s: float
    x_m: float
    y_m: float
    altitude_m: float
    vx_mps: float
    vy_mps: float
    psi_meas_rad: float


def snapshot(sample: PositionSample, yaw_ned_rad: float, home_z_ned_m: float) -> Snapshot:
    """Decode ``sample`` with the attitude's yaw (NED, NaN if none) and HOME_POSITION.z."""
    x, y, _ = enu_from_ned(sample.x, sample.y, sample.z)
    vx, vy, _ = enu_from_ned(sample.vx, sample.vy, sample.vz)
    psi = float(psi_enu_from_yaw_ned(yaw_ned_rad)) if math.isfinite(yaw_ned_rad) else math.nan
    return Snapshot(
        t_ms=sample.time_boot_ms,
        t_s=sample.time_boot_ms / 1000.0,
        x_m=float(x),
        y_m=float(y),
        # Above home, as the mission means h (PX4's local origin is not at home).
        altitude_m=home_z_ned_m - sample.z,
        vx_mps=float(vx),
        vy_mps=float(vy),
        psi_meas_rad=psi,
    )
