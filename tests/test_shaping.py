"""Setpoint shaping (geoavoid_mav/shaping.py): the numbers of each rule, and the scalar and
numpy backends giving the same numbers for the same inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geoavoid_mav.guidance import Mode
from geoavoid_mav.shaping import (
    ShapingParams,
    altitude_hold_vz,
    grown_radius_m,
    heading_rad,
    hover,
    saturate,
    shape_guidance,
)
from geoavoid_mav.util.ops import NUMPY_OPS

pytestmark = [pytest.mark.unit]

P = ShapingParams()  # GA_YAW_KP 2, GA_LEAD_T 0.3, GA_LAG_MARG 0.15, GA_ALT_KP 1, limits 1/4/3


def test_heading_is_the_track_when_moving_else_the_command_else_the_nose() -> None:
    assert heading_rad(0.0, 1.0, 0.3, -1.0, P) == pytest.approx(math.pi / 2)  # moving north
    assert heading_rad(0.5, 0.0, 0.3, -1.0, P) == 0.0  # exactly 0.5 m/s: the track
    assert heading_rad(0.3, 0.3, 0.3, -1.0, P) == 0.3  # 0.42 m/s: the commanded heading
    assert heading_rad(0.3, 0.3, math.nan, -1.0, P) == -1.0  # no command yet: the nose
    assert heading_rad(math.nan, 0.0, 0.3, -1.0, P) == 0.3  # no velocity: not moving


def test_lag_margin_grows_the_radius() -> None:
    assert grown_radius_m(1.0, P) == pytest.approx(1.15)
    assert grown_radius_m(1.0, ShapingParams(lag_margin_m=0.0)) == 1.0


@pytest.mark.parametrize(
    ("altitude_up", "h", "expected"),
    [
        (5.0, 5.0, 0.0),  # at altitude
        (4.5, 5.0, 0.5),  # 0.5 m low: climb
        (5.2, 5.0, -0.2),  # 0.2 m high: descend
        (0.0, 5.0, 1.0),  # far below: saturated at vz_max
        (20.0, 5.0, -1.0),
        (math.nan, 5.0, 0.0),  # unknown: no vertical motion
        (5.0, math.inf, 0.0),
    ],
)
def test_altitude_hold_is_a_saturated_p_term(altitude_up: float, h: float, expected: float) -> None:
    assert altitude_hold_vz(altitude_up, h, P) == pytest.approx(expected)


def test_track_leads_along_omega_and_yaw_follows_the_led_direction() -> None:
    out = shape_guidance(0.0, 0.1, int(Mode.TRACK), 2.0, 0.5, 9.0, 9.0, 0.2, 0.02, P)
    direction = 0.5 * 0.3  # psi + omega * lead
    assert out.vx_enu_mps == pytest.approx(2.0 * math.cos(direction))
    assert out.vy_enu_mps == pytest.approx(2.0 * math.sin(direction))  # not the command's vx/vy
    assert out.yaw_rate_enu_rad_s == pytest.approx(0.5 + 2.0 * (direction - 0.1))
    assert out.psi_cmd_rad == pytest.approx(0.5 * 0.02)
    assert out.vz_enu_mps == 0.2


def test_approach_flies_the_commands_velocity() -> None:
    out = shape_guidance(1.0, 1.0, int(Mode.APPROACH), 2.0, 0.0, 0.6, -0.8, 0.0, 0.02, P)
    assert (out.vx_enu_mps, out.vy_enu_mps) == (0.6, -0.8)
    assert out.yaw_rate_enu_rad_s == 0.0
    assert out.psi_cmd_rad == 1.0


def test_no_yaw_p_term_without_a_measured_yaw() -> None:
    out = shape_guidance(0.0, math.nan, int(Mode.AVOID), 1.0, 0.4, 0.0, 0.0, 0.0, 0.02, P)
    assert out.yaw_rate_enu_rad_s == pytest.approx(0.4)


def test_yaw_error_is_wrapped() -> None:
    # direction 3.1, nose at -3.1: 0.083 rad to the left, not 6.2 to the right
    out = shape_guidance(3.1, -3.1, int(Mode.TRACK), 0.0, 0.0, 0.0, 0.0, 0.0, 0.02, P)
    assert out.yaw_rate_enu_rad_s == pytest.approx(2.0 * (6.2 - 2 * math.pi))


def test_saturation_scales_speed_clips_vz_and_yaw_and_zeroes_non_finite() -> None:
    out = saturate(6.0, 8.0, -3.0, 5.0, 0.0, P)
    assert (out.vx_enu_mps, out.vy_enu_mps) == pytest.approx((2.4, 3.2))  # |v| 10 -> 4
    assert out.vz_enu_mps == -1.0
    assert out.yaw_rate_enu_rad_s == 3.0
    out = saturate(math.nan, 1.0, math.inf, -math.inf, 0.0, P)
    assert (out.vx_enu_mps, out.vy_enu_mps, out.vz_enu_mps, out.yaw_rate_enu_rad_s) == (
        0.0, 0.0, 0.0, 0.0
    )
    held = hover(0.4, 1.2, P)
    assert (held.vx_enu_mps, held.vy_enu_mps, held.yaw_rate_enu_rad_s) == (0.0, 0.0, 0.0)
    assert (held.vz_enu_mps, held.psi_cmd_rad) == (0.4, 1.2)


def test_scalar_and_numpy_backends_agree() -> None:
    rng = np.random.default_rng(15)
    n = 2000
    psi_meas = rng.uniform(-4.0, 4.0, n)
    psi_meas[::17] = np.nan
    mode = rng.integers(0, 6, n)
    speed = rng.uniform(0.0, 6.0, n)
    omega = rng.uniform(-4.0, 4.0, n)
    vx, vy = rng.uniform(-5.0, 5.0, (2, n))
    vx[::23] = np.inf
    alt, h = rng.uniform(0.0, 10.0, (2, n))
    alt[::29] = np.nan
    psi_cmd = rng.uniform(-4.0, 4.0, n)
    psi_cmd[::13] = np.nan
    params = ShapingParams(yaw_kp_per_s=1.7, lead_s=0.25, v_max_mps=3.0, omega_max_rad_s=2.5)

    def batch_run() -> tuple[np.ndarray, ...]:
        o = NUMPY_OPS
        heading = heading_rad(vx, vy, psi_cmd, psi_meas, params, ops=o)
        vz = altitude_hold_vz(alt, h, params, ops=o)
        out = shape_guidance(heading, psi_meas, mode, speed, omega, vx, vy, vz, 0.02, params,
                             ops=o)
        return (heading, out.vx_enu_mps, out.vy_enu_mps, out.vz_enu_mps,
                out.yaw_rate_enu_rad_s, out.psi_cmd_rad)

    arrays = batch_run()
    for i in range(n):
        heading = heading_rad(float(vx[i]), float(vy[i]), float(psi_cmd[i]), float(psi_meas[i]),
                              params)
        vz = altitude_hold_vz(float(alt[i]), float(h[i]), params)
        out = shape_guidance(heading, float(psi_meas[i]), int(mode[i]), float(speed[i]),
                             float(omega[i]), float(vx[i]), float(vy[i]), vz, 0.02, params)
        scalars = (heading, out.vx_enu_mps, out.vy_enu_mps, out.vz_enu_mps,
                   out.yaw_rate_enu_rad_s, out.psi_cmd_rad)
        for got, want in zip(scalars, arrays, strict=True):
            assert got == pytest.approx(float(want[i]), abs=1e-12, nan_ok=True), i
    assert np.all(np.isfinite(arrays[1:5]))  # saturation left no NaN in the setpoint
    assert np.max(np.hypot(arrays[1], arrays[2])) <= 3.0 + 1e-12
