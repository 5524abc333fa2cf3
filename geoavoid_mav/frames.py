"""Every frame and unit conversion of the project, in one place.

Frames:

- **NED** (on the MAVLink wire, LOCAL_POSITION_NED, SET_POSITION_TARGET_LOCAL_NED):
  x north, y east, z down; yaw clockwise from north; yaw rate positive clockwise.
- **ENU / paper frame** (inside guidance, paths, mission and world files with ``frame: enu``):
  x east, y north, z up; heading psi counter-clockwise from +x (east); omega positive CCW.
- **Body FRD** (OBSTACLE_DISTANCE in MAV_FRAME_BODY_FRD): forward, right, down; a bearing in
  it is measured clockwise from the nose, as the MAVLink spec defines for sensor sectors.

The relations (the project's frame convention, README.md)::

    x_enu = y_ned,  y_enu = x_ned,  z_enu = -z_ned
    psi_enu = pi/2 - yaw_ned,  omega_enu = -yawrate_ned

Geodetic <-> local uses a local tangent plane at the home point with the WGS-84 meridian
and prime-vertical radii of curvature; over the few hundred metres a mission spans its error
is well below a millimetre, far below the 1e-7 degree (about 1 cm) resolution of
MISSION_ITEM_INT.

Every function accepts floats or numpy arrays and broadcasts.
"""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

FloatOrArray = TypeVar("FloatOrArray", float, NDArray[np.float64])

TWO_PI = 2.0 * math.pi

# WGS-84
_WGS84_A_M = 6378137.0
_WGS84_E2 = 6.69437999014e-3


def wrap_pi(angle_rad: FloatOrArray) -> FloatOrArray:
    """Wrap an angle to (-pi, pi] (the interval the paper uses for e3, alpha and psi_mo)."""
    if isinstance(angle_rad, float | int):
        wrapped = math.pi - math.fmod(math.pi - angle_rad, TWO_PI)
        if wrapped > math.pi:
            wrapped -= TWO_PI
        elif wrapped <= -math.pi:
            wrapped += TWO_PI
        return wrapped
    return math.pi - np.mod(math.pi - np.asarray(angle_rad, dtype=np.float64), TWO_PI)


def enu_from_ned(
    x_ned_m: FloatOrArray, y_ned_m: FloatOrArray, z_ned_m: FloatOrArray
) -> tuple[FloatOrArray, FloatOrArray, FloatOrArray]:
    """(north, east, down) -> (east, north, up). Works for positions and velocities."""
    return y_ned_m, x_ned_m, -z_ned_m


def ned_from_enu(
    x_enu_m: FloatOrArray, y_enu_m: FloatOrArray, z_enu_m: FloatOrArray
) -> tuple[FloatOrArray, FloatOrArray, FloatOrArray]:
    """(east, north, up) -> (north, east, down). Works for positions and velocities."""
    return y_enu_m, x_enu_m, -z_enu_m


def psi_enu_from_yaw_ned(yaw_ned_rad: FloatOrArray) -> FloatOrArray:
    """Yaw clockwise from north -> heading psi counter-clockwise from east, in (-pi, pi]."""
    return wrap_pi(math.pi / 2.0 - yaw_ned_rad)


def yaw_ned_from_psi_enu(psi_enu_rad: FloatOrArray) -> FloatOrArray:
    """Heading psi counter-clockwise from east -> yaw clockwise from north, in (-pi, pi]."""
    return wrap_pi(math.pi / 2.0 - psi_enu_rad)


def omega_enu_from_yawrate_ned(yawrate_ned_rad_s: FloatOrArray) -> FloatOrArray:
    """Yaw rate (positive clockwise seen from above) -> omega (positive counter-clockwise)."""
    return -yawrate_ned_rad_s


def yawrate_ned_from_omega_enu(omega_enu_rad_s: FloatOrArray) -> FloatOrArray:
    """Omega (positive counter-clockwise) -> yaw rate (positive clockwise seen from above)."""
    return -omega_enu_rad_s


def bearing_ned_from_body_frd(
    bearing_frd_rad: FloatOrArray, yaw_ned_rad: FloatOrArray
) -> FloatOrArray:
    """A bearing clockwise from the nose (body FRD, level flight) -> clockwise from north."""
    return wrap_pi(bearing_frd_rad + yaw_ned_rad)


def body_frd_from_bearing_ned(
    bearing_ned_rad: FloatOrArray, yaw_ned_rad: FloatOrArray
) -> FloatOrArray:
    """A bearing clockwise from north -> clockwise from the nose (body FRD, level flight)."""
    return wrap_pi(bearing_ned_rad - yaw_ned_rad)


def attitude_ned_from_paper(
    phi_rad: FloatOrArray, theta_rad: FloatOrArray, psi_rad: FloatOrArray
) -> tuple[FloatOrArray, FloatOrArray, FloatOrArray]:
    """Paper Euler angles (body FLU in ENU, Eq. 1) -> MAVLink ATTITUDE (body FRD in NED).

    The paper's roll phi is positive right side down and its pitch theta positive nose down
    (it accelerates forward, Eq. 1); MAVLink roll is positive right wing down and pitch
    positive nose up. So roll = phi, pitch = -theta, yaw = pi/2 - psi. The same signs map the
    Euler-angle rates: rollspeed = phi_dot, pitchspeed = -theta_dot, yawspeed = -psi_dot.
    """
    return phi_rad, -theta_rad, yaw_ned_from_psi_enu(psi_rad)


def _radii_m(lat_rad: float) -> tuple[float, float]:
    """WGS-84 meridian (north) and prime-vertical (east) radii of curvature at a latitude."""
    s = math.sin(lat_rad)
    w = math.sqrt(1.0 - _WGS84_E2 * s * s)
    r_meridian = _WGS84_A_M * (1.0 - _WGS84_E2) / (w * w * w)
    r_prime = _WGS84_A_M / w
    return r_meridian, r_prime * math.cos(lat_rad)


def local_ned_from_geodetic(
    lat_deg: FloatOrArray,
    lon_deg: FloatOrArray,
    alt_m: FloatOrArray,
    home_lat_deg: float,
    home_lon_deg: float,
    home_alt_m: float,
) -> tuple[FloatOrArray, FloatOrArray, FloatOrArray]:
    """Geodetic (degrees, metres AMSL) -> local NED metres from home (tangent plane)."""
    r_north, r_east = _radii_m(math.radians(home_lat_deg))
    x_ned = np.radians(np.asarray(lat_deg) - home_lat_deg) * r_north
    dlon_deg = (np.asarray(lon_deg) - home_lon_deg + 180.0) % 360.0 - 180.0
    y_ned = np.radians(dlon_deg) * r_east
    z_ned = home_alt_m - np.asarray(alt_m)
    # mypy checks the body once per constraint of FloatOrArray, and each return is right for
    # one of them only (np.ndim says which at run time): hence one ignore per return.
    if np.ndim(x_ned) == 0:
        return float(x_ned), float(y_ned), float(z_ned)  # type: ignore[return-value]
    return x_ned, y_ned, z_ned  # type: ignore[return-value]


def geodetic_from_local_ned(
    x_ned_m: FloatOrArray,
    y_ned_m: FloatOrArray,
    z_ned_m: FloatOrArray,
    home_lat_deg: float,
    home_lon_deg: float,
    home_alt_m: float,
) -> tuple[FloatOrArray, FloatOrArray, FloatOrArray]:
    """Local NED metres from home -> geodetic (degrees, metres AMSL) (tangent plane)."""
    r_north, r_east = _radii_m(math.radians(home_lat_deg))
    lat = home_lat_deg + np.degrees(np.asarray(x_ned_m) / r_north)
    lon = home_lon_deg + np.degrees(np.asarray(y_ned_m) / r_east)
    lon = (lon + 180.0) % 360.0 - 180.0
    alt = home_alt_m - np.asarray(z_ned_m)
    # As in local_ned_from_geodetic: each return fits one constraint of FloatOrArray.
    if np.ndim(lat) == 0:
        return float(lat), float(lon), float(alt)  # type: ignore[return-value]
    return lat, lon, alt  # type: ignore[return-value]
