"""The paper's equations one by one, against values worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geoavoid_mav.guidance import laws

R_PAPER = 1.35  # R = R_ob + R_mc = 1 + 0.35 (Eq. 12-13, R_safe = R_mc)


def test_eq7_tracking_errors_rotate_into_the_heading_frame() -> None:
    # Vehicle at (1, 2) heading north (psi = pi/2); reference at (3, 5) heading west (pi).
    # (dx, dy) = (2, 3): e1 = 0*2 + 1*3 = 3 (ahead), e2 = 0*3 - 1*2 = -2 (right), e3 = pi/2.
    e1, e2, e3 = laws.tracking_errors(1.0, 2.0, math.pi / 2, 3.0, 5.0, math.pi)
    assert float(e1) == pytest.approx(3.0, abs=1e-12)
    assert float(e2) == pytest.approx(-2.0, abs=1e-12)
    assert float(e3) == pytest.approx(math.pi / 2, abs=1e-12)


@pytest.mark.parametrize(
    ("psi", "psi_r", "expected_e3"),
    [
        (3.0, -3.0, 2 * math.pi - 6.0),  # -6 rad wraps to +0.2832
        (-3.0, 3.0, 6.0 - 2 * math.pi),  # +6 rad wraps to -0.2832
        (0.0, math.pi, math.pi),  # +pi stays (interval (-pi, pi])
        (math.pi / 2, -math.pi / 2, math.pi),  # -pi maps to +pi
    ],
)
def test_eq7_e3_is_wrapped_at_plus_minus_pi(psi: float, psi_r: float, expected_e3: float) -> None:
    _, _, e3 = laws.tracking_errors(0.0, 0.0, psi, 0.0, 0.0, psi_r)
    assert float(e3) == pytest.approx(expected_e3, abs=1e-12)


def test_eq8_tracking_law_by_hand() -> None:
    # v = 2 cos 0.3 + 0.8 * 0.5 = 2.310673; omega = 0.1 + (2/1.2)(-0.2) + (1.8/1.2) sin 0.3
    # = 0.1 - 0.333333 + 0.443280 = 0.209947.
    v, omega = laws.tracking_law(0.5, -0.2, 0.3, 2.0, 0.1, 0.8, 1.2, 1.8)
    assert float(v) == pytest.approx(2.310673, abs=1e-6)
    assert float(omega) == pytest.approx(0.209947, abs=1e-6)


def test_theorem1_v0() -> None:
    # V0 = 0.5*0.25 + 0.5*0.04 + 1.2 (1 - cos 0.3) = 0.125 + 0.02 + 1.2*0.044664 = 0.198596
    assert float(laws.lyapunov_v0(0.5, -0.2, 0.3, 1.2)) == pytest.approx(0.198596, abs=1e-6)


def test_eq10_11_distance_and_rate() -> None:
    # Vehicle at the origin flying east at 2 m/s, obstacle at (2.5, 1): D = sqrt(7.25).
    d = laws.obstacle_distance(0.0, 0.0, 2.5, 1.0)
    assert float(d) == pytest.approx(2.692582, abs=1e-6)
    rate = laws.obstacle_distance_rate(2.0, 0.0, 2.5, 1.0, d)
    assert float(rate) == pytest.approx(-1.856953, abs=1e-6)  # -(2 * 2.5) / 2.692582
    assert float(laws.obstacle_distance_rate(2.0, 0.0, 0.0, 0.0, 0.0)) == 0.0  # no 0/0


def test_eq12_13_risk_radius() -> None:
    assert float(laws.risk_radius(1.0, 0.35, 0.0)) == pytest.approx(1.35)
    assert float(laws.risk_radius(1.0, 0.35, 0.2)) == pytest.approx(1.55)
    # R_safe >= R_mc: a negative margin is never used.
    assert float(laws.risk_radius(1.0, 0.35, -0.1)) == pytest.approx(1.35)


def test_eq15_17_18_geometry_by_hand() -> None:
    d = math.hypot(2.5, 1.0)
    beta = laws.tangent_angle(R_PAPER, d)
    assert float(beta) == pytest.approx(0.525190, abs=1e-6)  # asin(1.35 / 2.692582)
    psi_mo = laws.los_angle(0.0, 0.0, 2.5, 1.0)
    assert float(psi_mo) == pytest.approx(0.380506, abs=1e-6)  # atan2(1, 2.5)
    alpha = laws.detection_angle(0.0, psi_mo)
    assert float(alpha) == pytest.approx(-0.380506, abs=1e-6)
    # Inside the cone (|alpha| < beta), within D_active = 3: Eq. (22)-(23) hold, side RIGHT.
    assert bool(laws.in_collision_cone(alpha, beta))
    assert bool(laws.avoidance_active(alpha, beta, d, 3.0))
    assert not bool(laws.avoidance_active(alpha, beta, d, 2.5))
    assert int(laws.side_from_alpha(alpha)) == -1
    # The quadrant-correct atan2 of Eq. (18): an obstacle behind-left is at +153.4 deg.
    assert float(laws.los_angle(0.0, 0.0, -2.0, 1.0)) == pytest.approx(2.677945, abs=1e-6)


def test_eq17_alpha_wraps_at_plus_minus_pi() -> None:
    # Heading 3.0 rad, obstacle 2 m away in direction -3.0 rad: alpha = 6 rad -> -0.2832 rad,
    # inside the cone (beta = asin(1.35/2) = 0.7410): an unwrapped alpha of 6 would miss it.
    ox, oy = 2.0 * math.cos(-3.0), 2.0 * math.sin(-3.0)
    alpha = laws.detection_angle(3.0, laws.los_angle(0.0, 0.0, ox, oy))
    assert float(alpha) == pytest.approx(6.0 - 2 * math.pi, abs=1e-9)
    beta = laws.tangent_angle(R_PAPER, 2.0)
    assert float(beta) == pytest.approx(0.740965, abs=1e-6)
    assert bool(laws.avoidance_active(alpha, beta, 2.0, 3.0))
    assert int(laws.side_from_alpha(alpha)) == -1


def test_eq15_inside_the_circle_has_no_tangent() -> None:
    beta = laws.tangent_angle(R_PAPER, np.array([1.35, 1.0, 0.0]))
    np.testing.assert_array_equal(beta, [math.pi / 2] * 3)
    assert not laws.in_collision_cone(0.0, beta).any()


def test_eq16_22_cone_boundaries() -> None:
    beta = 0.5
    alphas = np.array([0.0, 0.4999, 0.5, -0.4999, -0.5, 0.6])
    np.testing.assert_array_equal(
        laws.in_collision_cone(alphas, beta), [True, True, False, True, False, False]
    )


def test_eq20_21_completion_and_remark1() -> None:
    np.testing.assert_array_equal(
        laws.avoidance_completed(np.array([2.0, 1.5, -2.0, -1.5, math.pi])),
        [True, False, True, False, True],
    )
    np.testing.assert_array_equal(
        laws.outside_cone(np.array([0.6, 0.4, -0.6, -0.4, 1.6]), 0.5),
        [True, False, True, False, False],
    )


def test_eq24_30_avoidance_law_by_hand() -> None:
    # The Eq. (15)-(18) geometry above, side RIGHT: e = beta- - alpha = -0.525190 + 0.380506
    # = -0.144684; sqrt(D^2 - R^2) = sqrt(7.25 - 1.8225) = 2.329700;
    # omega = (2 sin(-0.144684) + 10 (-0.144684)) / 2.329700 = -0.744815.
    e = laws.avoidance_error(-1, 0.525190, -0.380506)
    assert float(e) == pytest.approx(-0.144684, abs=1e-6)
    omega = laws.avoidance_law(2.0, e, math.hypot(2.5, 1.0), R_PAPER, 10.0, 1e-3)
    assert float(omega) == pytest.approx(-0.744815, abs=1e-5)


def test_eq30_denominator_is_bounded_at_the_tangent_point() -> None:
    d = np.array([R_PAPER, R_PAPER + 1e-12, R_PAPER + 1e-6, 3.0])
    den = laws.avoidance_denominator(d, R_PAPER, 10.0, 1e-3)
    np.testing.assert_allclose(den[:3], 0.01)  # k dt
    assert den[3] == pytest.approx(math.sqrt(9.0 - 1.8225))
    omega = laws.avoidance_law(2.0, 0.3, d, R_PAPER, 10.0, 1e-3)
    assert np.all(np.isfinite(omega))
    # Dead-beat bound: omega = (v sin e + k e) / (k dt) at worst, here 359.1 rad/s (the caller
    # saturates it).
    assert omega[0] == pytest.approx((2.0 * math.sin(0.3) + 3.0) / 0.01)


def test_segment_clear() -> None:
    # Segment (0,0)->(4,0); circle of R 1 at (2, 0.9) touches it, at (2, 1.1) does not.
    assert not bool(laws.segment_clear(0.0, 0.0, 4.0, 0.0, 2.0, 0.9, 1.0))
    assert bool(laws.segment_clear(0.0, 0.0, 4.0, 0.0, 2.0, 1.1, 1.0))
    # Beyond the segment's end the end point counts: centre (5.5, 0) is 1.5 from T.
    assert bool(laws.segment_clear(0.0, 0.0, 4.0, 0.0, 5.5, 0.0, 1.0))
    assert not bool(laws.segment_clear(0.0, 0.0, 4.0, 0.0, 4.5, 0.0, 1.0))


def test_laws_broadcast_vehicle_against_obstacles() -> None:
    x = np.array([0.0, 1.0])
    ox = np.array([[2.5, 3.0, 4.0], [2.5, 3.0, 4.0]])
    oy = np.array([[1.0, 0.0, -1.0], [1.0, 0.0, -1.0]])
    d = laws.obstacle_distance(x[:, None], 0.0, ox, oy)
    assert d.shape == (2, 3)
    assert d[1, 1] == pytest.approx(2.0)
    assert d[0, 0] == pytest.approx(math.hypot(2.5, 1.0))


def test_merge_circles_encloses_close_neighbours_only() -> None:
    # Circle (0, 0, 1) with neighbours (1.5, 0, 1) (overlapping), (0, 2.2, 1) (0.2 m gap) and
    # (-5, 0, 1) (3 m gap). One pass encloses the one reaching farthest out: (1.5, 0, 1) and
    # (0, 2.2, 1) reach 2.5 and 3.2 -> the latter first: R = (2.2 + 1 + 1)/2 = 2.1 at (0, 1.1).
    ox = np.array([[1.5, 0.0, -5.0]])
    oy = np.array([[0.0, 2.2, 0.0]])
    r = np.ones((1, 3))
    cand = np.ones((1, 3), dtype=bool)
    cx, cy, cr = laws.merge_circles(
        np.zeros(1), np.zeros(1), np.ones(1), ox, oy, r, cand, 0.3, 1
    )
    np.testing.assert_allclose([cx[0], cy[0], cr[0]], [0.0, 1.1, 2.1])
    # More passes also take (1.5, 0, 1) in but never the far one; the result holds both.
    cx, cy, cr = laws.merge_circles(
        np.zeros(1), np.zeros(1), np.ones(1), ox, oy, r, cand, 0.3, 4
    )
    for i in (0, 1):
        assert math.hypot(ox[0, i] - cx[0], oy[0, i] - cy[0]) + 1.0 <= cr[0] + 1e-9
    assert math.hypot(-5.0 - cx[0], 0.0 - cy[0]) - 1.0 > cr[0]
    # With a zero gap only overlapping circles merge: the first pass takes (1.5, 0) only.
    # (The grown circle may then overlap more: enclosing circles are conservative.)
    cx, cy, cr = laws.merge_circles(
        np.zeros(1), np.zeros(1), np.ones(1), ox, oy, r, cand, 0.0, 1
    )
    np.testing.assert_allclose([cx[0], cy[0], cr[0]], [0.75, 0.0, 1.75])
