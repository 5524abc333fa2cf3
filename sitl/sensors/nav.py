"""Navigation messages from the vehicle's truth (a perfect estimator; noise-free by design).

The vehicle state is the physics engineer's ``VehicleState`` (paper frame: ENU, z up, psi CCW
from east, FLU body angles of Eq. 1). Every conversion to the wire (NED, FRD, yaw clockwise from
north, geodetic) goes through ``geoavoid_mav.frames``. ``t_us`` is the SITL's simulation clock
(microseconds since SITL boot); ``time_boot_ms`` and ``time_usec`` fields are stamped from it.
"""

from __future__ import annotations

import math
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav import frames
from geoavoid_mav.mavlink.messages import time_boot_ms
from sitl.world import SimWorld


class NavState(Protocol):
    """The fields of the vehicle state the navigation messages read (paper frame, SI units)."""

    x_m: float
    y_m: float
    z_m: float
    vx_mps: float
    vy_mps: float
    vz_mps: float
    phi_rad: float
    theta_rad: float
    psi_rad: float
    phi_dot_rad_s: float
    theta_dot_rad_s: float
    psi_dot_rad_s: float


def local_position_ned(t_us: int, s: NavState) -> mavlink.MAVLink_local_position_ned_message:
    """LOCAL_POSITION_NED: metres and m/s from home, NED."""
    x, y, z = frames.ned_from_enu(s.x_m, s.y_m, s.z_m)
    vx, vy, vz = frames.ned_from_enu(s.vx_mps, s.vy_mps, s.vz_mps)
    return mavlink.MAVLink_local_position_ned_message(time_boot_ms(t_us), x, y, z, vx, vy, vz)


def attitude(t_us: int, s: NavState) -> mavlink.MAVLink_attitude_message:
    """ATTITUDE: roll, pitch, yaw (FRD in NED, yaw in (-pi, pi]) and their rates."""
    roll, pitch, yaw = frames.attitude_ned_from_paper(s.phi_rad, s.theta_rad, s.psi_rad)
    # the same sign map as the angles (frames.attitude_ned_from_paper)
    return mavlink.MAVLink_attitude_message(
        time_boot_ms(t_us), roll, pitch, yaw,
        s.phi_dot_rad_s, -s.theta_dot_rad_s, frames.yawrate_ned_from_omega_enu(s.psi_dot_rad_s),
    )


def _geodetic(world: SimWorld, s: NavState) -> tuple[float, float, float]:
    x, y, z = frames.ned_from_enu(s.x_m, s.y_m, s.z_m)
    return frames.geodetic_from_local_ned(
        x, y, z, world.home_lat_deg, world.home_lon_deg, world.home_alt_m
    )


def _heading_cdeg(s: NavState) -> int:
    yaw_deg = math.degrees(frames.yaw_ned_from_psi_enu(s.psi_rad)) % 360.0
    return round(yaw_deg * 100.0) % 36000


def global_position_int(
    t_us: int, world: SimWorld, s: NavState
) -> mavlink.MAVLink_global_position_int_message:
    """GLOBAL_POSITION_INT: degE7, mm AMSL and above home, cm/s NED, heading cdeg."""
    lat, lon, alt = _geodetic(world, s)
    vx, vy, vz = frames.ned_from_enu(s.vx_mps, s.vy_mps, s.vz_mps)
    return mavlink.MAVLink_global_position_int_message(
        time_boot_ms(t_us), round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0),
        round(s.z_m * 1000.0), round(vx * 100.0), round(vy * 100.0), round(vz * 100.0),
        _heading_cdeg(s),
    )


def gps_raw_int(t_us: int, world: SimWorld, s: NavState) -> mavlink.MAVLink_gps_raw_int_message:
    """GPS_RAW_INT: a 3-D RTK-fixed receiver at the true position (eph/epv 0.3 m)."""
    lat, lon, alt = _geodetic(world, s)
    ground_speed = math.hypot(s.vx_mps, s.vy_mps)
    # course over ground: clockwise from north; undefined at rest (UINT16_MAX as the spec says)
    if ground_speed > 0.2:
        cog = round(math.degrees(math.atan2(s.vx_mps, s.vy_mps)) % 360.0 * 100.0) % 36000
    else:
        cog = 0xFFFF
    return mavlink.MAVLink_gps_raw_int_message(
        int(t_us), mavlink.GPS_FIX_TYPE_RTK_FIXED, round(lat * 1e7), round(lon * 1e7),
        round(alt * 1000.0), 30, 30, round(ground_speed * 100.0), cog, 16,
    )


def home_position(t_us: int, world: SimWorld) -> mavlink.MAVLink_home_position_message:
    """HOME_POSITION: the world's home, which is also the local origin (x = y = z = 0)."""
    return mavlink.MAVLink_home_position_message(
        round(world.home_lat_deg * 1e7), round(world.home_lon_deg * 1e7),
        round(world.home_alt_m * 1000.0), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
        0.0, 0.0, 0.0, int(t_us),
    )


def gps_global_origin(t_us: int, world: SimWorld) -> mavlink.MAVLink_gps_global_origin_message:
    """GPS_GLOBAL_ORIGIN: the geodetic point of LOCAL_POSITION_NED's origin (= home)."""
    return mavlink.MAVLink_gps_global_origin_message(
        round(world.home_lat_deg * 1e7), round(world.home_lon_deg * 1e7),
        round(world.home_alt_m * 1000.0), int(t_us),
    )


def vfr_hud(world: SimWorld, s: NavState, throttle_pct: int) -> mavlink.MAVLink_vfr_hud_message:
    """VFR_HUD: speeds (airspeed = ground speed: no wind estimate), heading deg, AMSL alt."""
    ground_speed = math.hypot(s.vx_mps, s.vy_mps)
    heading = round(math.degrees(frames.yaw_ned_from_psi_enu(s.psi_rad))) % 360
    return mavlink.MAVLink_vfr_hud_message(
        ground_speed, ground_speed, heading, max(0, min(100, throttle_pct)),
        world.home_alt_m + s.z_m, s.vz_mps,
    )
