"""The one frames module: NED (wire) <-> ENU (paper), headings, bearings, geodetic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geoavoid_mav import frames


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (0.0, 0.0),
        (math.pi, math.pi),  # the interval is (-pi, pi]: +pi stays
        (-math.pi, math.pi),  # and -pi maps to +pi
        (3.0 * math.pi, math.pi),
        (-3.0 * math.pi, math.pi),
        (math.pi + 0.1, -math.pi + 0.1),
        (-math.pi - 0.1, math.pi - 0.1),
        (2.0 * math.pi, 0.0),
        (7.0, 7.0 - 2.0 * math.pi),
        (-7.0, -7.0 + 2.0 * math.pi),
    ],
)
def test_wrap_pi_scalar_and_array_agree_on_the_half_open_interval(
    angle: float, expected: float
) -> None:
    scalar = frames.wrap_pi(angle)
    assert isinstance(scalar, float)
    assert scalar == pytest.approx(expected, abs=1e-12)
    array = frames.wrap_pi(np.array([angle, angle]))
    np.testing.assert_allclose(array, [expected, expected], atol=1e-12)
    assert -math.pi < scalar <= math.pi


def test_position_and_velocity_swap_axes_and_flip_z() -> None:
    # 3 m north, 4 m east, 5 m below home is x_enu = 4 (east), y_enu = 3 (north), z_enu = -5.
    assert frames.enu_from_ned(3.0, 4.0, 5.0) == (4.0, 3.0, -5.0)
    assert frames.ned_from_enu(4.0, 3.0, -5.0) == (3.0, 4.0, 5.0)
    xyz = np.array([[1.0, -2.0], [0.5, 7.0], [-3.0, 2.0]])
    back = frames.ned_from_enu(*frames.enu_from_ned(*xyz))
    np.testing.assert_array_equal(np.array(back), xyz)


@pytest.mark.parametrize(
    ("yaw_ned_deg", "psi_enu_deg"),
    [
        (0.0, 90.0),  # nose north: psi 90 deg CCW from east
        (90.0, 0.0),  # nose east
        (180.0, -90.0),  # nose south
        (-90.0, 180.0),  # nose west: psi = +180 (wrap keeps +pi)
        (54.46, 35.54),  # the paper's example-1 initial heading
    ],
)
def test_heading_conversion(yaw_ned_deg: float, psi_enu_deg: float) -> None:
    psi = frames.psi_enu_from_yaw_ned(math.radians(yaw_ned_deg))
    assert math.degrees(psi) == pytest.approx(psi_enu_deg, abs=1e-9)
    yaw = frames.yaw_ned_from_psi_enu(math.radians(psi_enu_deg))
    assert math.degrees(frames.wrap_pi(yaw - math.radians(yaw_ned_deg))) == pytest.approx(
        0.0, abs=1e-9
    )


def test_turn_left_is_negative_yaw_rate_on_the_wire() -> None:
    # A left turn seen from above is counter-clockwise: omega > 0 in the paper, yaw rate < 0 in NED.
    assert frames.yawrate_ned_from_omega_enu(0.5) == -0.5
    assert frames.omega_enu_from_yawrate_ned(-0.5) == 0.5


def test_body_bearing_rotates_with_yaw() -> None:
    # Vehicle nose east (yaw 90 deg): a return 30 deg right of the nose lies at bearing 120 deg.
    bearing = frames.bearing_ned_from_body_frd(math.radians(30.0), math.radians(90.0))
    assert math.degrees(bearing) == pytest.approx(120.0)
    back = frames.body_frd_from_bearing_ned(bearing, math.radians(90.0))
    assert math.degrees(back) == pytest.approx(30.0)


def test_geodetic_round_trip_and_scale_at_the_px4_home() -> None:
    home = (47.397742, 8.545594, 488.0)
    lat, lon, alt = frames.geodetic_from_local_ned(100.0, -50.0, -5.0, *home)
    # One degree of latitude is about 111.2 km here; of longitude about 75.3 km.
    assert (lat - home[0]) * 111_200.0 == pytest.approx(100.0, rel=2e-3)
    assert (lon - home[1]) * 75_300.0 == pytest.approx(-50.0, rel=3e-3)
    assert alt == pytest.approx(493.0)
    x, y, z = frames.local_ned_from_geodetic(lat, lon, alt, *home)
    assert (x, y, z) == pytest.approx((100.0, -50.0, -5.0), abs=1e-6)


def test_geodetic_arrays_broadcast() -> None:
    home = (-33.9, 151.2, 10.0)
    north = np.array([0.0, 10.0, -20.0])
    east = np.array([5.0, 0.0, 30.0])
    down = np.zeros(3)
    lat, lon, alt = frames.geodetic_from_local_ned(north, east, down, *home)
    x, y, _ = frames.local_ned_from_geodetic(lat, lon, alt, *home)
    np.testing.assert_allclose(x, north, atol=1e-6)
    np.testing.assert_allclose(y, east, atol=1e-6)
