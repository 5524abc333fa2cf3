"""ReferencePath: the line-and-arc path of the paper's Eq. (6), checked against hand geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geoavoid_mav.errors import PathError
from geoavoid_mav.path import ReferencePath, SegmentKind, WaypointPathError, fillet_problems

# The paper's example 2 path (the paper's Table 3): S, A, B, C, T with 1.5 m fillets.
EX2_POINTS = [(-5.0, 1.0), (1.6, 1.0), (8.2, 16.0), (13.5, 16.0), (17.6, 14.6)]
R = 1.5

# Hand geometry of example 2.
L_SA = 6.6
L_AB = math.hypot(6.6, 15.0)  # 16.387800...
L_BC = 5.3
L_CT = math.hypot(4.1, 1.4)  # 4.332435...
TH_A = math.atan2(15.0, 6.6)  # left turn at A (66.25 deg)
TH_B = -TH_A  # right turn back to east at B
TH_C = math.atan2(-1.4, 4.1)  # right turn at C (-18.85 deg)
# tan(theta/2) = (1 - cos theta) / sin theta; at A: (L_AB - 6.6) / 15.
T_A = R * (L_AB - 6.6) / 15.0
T_C = R * math.tan(abs(TH_C) / 2.0)
EX2_LENGTH = (L_SA + L_AB + L_BC + L_CT) - 2.0 * (2.0 * T_A + T_C) + R * (2.0 * TH_A - TH_C)


@pytest.fixture(scope="module")
def ex2() -> ReferencePath:
    return ReferencePath.from_waypoints(EX2_POINTS, [R] * 5)


def test_example2_length_matches_hand_computation(ex2: ReferencePath) -> None:
    assert abs(T_A - 0.978780) < 1e-6
    assert abs(EX2_LENGTH - 32.169482) < 1e-6
    assert ex2.length_m == pytest.approx(EX2_LENGTH, abs=1e-9)
    assert ex2.start_xy_m == (-5.0, 1.0)
    assert ex2.end_xy_m == (17.6, 14.6)
    assert ex2.start_heading_rad == 0.0


def test_example2_segments_alternate_lines_and_arcs_with_exact_curvature(
    ex2: ReferencePath,
) -> None:
    kinds = [seg.kind for seg in ex2.segments]
    assert kinds == [SegmentKind.LINE, SegmentKind.ARC] * 3 + [SegmentKind.LINE]
    arcs = [seg for seg in ex2.segments if seg.kind is SegmentKind.ARC]
    assert [seg.curvature_1_m for seg in arcs] == [1.0 / R, -1.0 / R, -1.0 / R]
    assert [seg.corner_index for seg in arcs] == [1, 2, 3]
    assert [seg.length_m for seg in arcs] == pytest.approx([R * TH_A, R * TH_A, R * -TH_C])
    lines = [seg.length_m for seg in ex2.segments if seg.kind is SegmentKind.LINE]
    assert lines == pytest.approx(
        [L_SA - T_A, L_AB - 2 * T_A, L_BC - T_A - T_C, L_CT - T_C], abs=1e-12
    )
    # Segments tile [0, length] with no gap.
    ends = [seg.s0_m + seg.length_m for seg in ex2.segments]
    assert [seg.s0_m for seg in ex2.segments[1:]] == pytest.approx(ends[:-1], abs=1e-12)
    assert ends[-1] == pytest.approx(ex2.length_m, abs=1e-12)


def test_example2_position_and_heading_are_continuous(ex2: ReferencePath) -> None:
    s = np.linspace(0.0, ex2.length_m, 200_001)
    ds = s[1] - s[0]
    p = ex2.sample(s)
    step = np.hypot(np.diff(p.x_m), np.diff(p.y_m))
    # A chord is never longer than the arc; a jump anywhere would exceed ds.
    assert np.max(step) <= ds * (1.0 + 1e-9)
    chord_on_arc = 2.0 * R * math.sin(ds / R / 2.0)
    assert np.min(step) >= chord_on_arc * (1.0 - 1e-9)
    dpsi = np.abs(np.diff(np.unwrap(p.psi_rad)))
    assert np.max(dpsi) <= ds / R * (1.0 + 1e-9)
    # Curvature only ever takes the three designed values.
    assert set(np.unique(p.curvature_1_m)) == {-1.0 / R, 0.0, 1.0 / R}
    # Integrating Eq. (6) (midpoint rule on psi_r) reproduces the sampled positions.
    mid = ex2.sample(s[:-1] + 0.5 * ds)
    x_int = -5.0 + np.concatenate(([0.0], np.cumsum(np.cos(mid.psi_rad) * ds)))
    y_int = 1.0 + np.concatenate(([0.0], np.cumsum(np.sin(mid.psi_rad) * ds)))
    assert np.max(np.hypot(x_int - p.x_m, y_int - p.y_m)) < 1e-6


def test_example2_samples_at_known_arc_lengths(ex2: ReferencePath) -> None:
    p = ex2.sample(3.0)
    assert (p.x_m, p.y_m, p.psi_rad, p.curvature_1_m) == pytest.approx((-2.0, 1.0, 0.0, 0.0))
    # Middle of the fillet at A: centre (1.6 - T_A, 2.5), half the turn done.
    s_mid = (L_SA - T_A) + R * TH_A / 2.0
    p = ex2.sample(s_mid)
    cx, cy = 1.6 - T_A, 1.0 + R
    assert p.x_m == pytest.approx(cx + R * math.sin(TH_A / 2.0), abs=1e-12)
    assert p.y_m == pytest.approx(cy - R * math.cos(TH_A / 2.0), abs=1e-12)
    assert p.psi_rad == pytest.approx(TH_A / 2.0, abs=1e-12)
    assert p.curvature_1_m == 1.0 / R
    # On the long line, 5 m past the end of the first fillet.
    s_line = (L_SA - T_A) + R * TH_A + 5.0
    p = ex2.sample(s_line)
    ux, uy = 6.6 / L_AB, 15.0 / L_AB
    assert p.x_m == pytest.approx(1.6 + (T_A + 5.0) * ux, abs=1e-12)
    assert p.y_m == pytest.approx(1.0 + (T_A + 5.0) * uy, abs=1e-12)
    assert p.psi_rad == pytest.approx(TH_A, abs=1e-12)
    # The end is T with the last heading; beyond the end is clamped to it.
    for s_end in (ex2.length_m, ex2.length_m + 10.0):
        p = ex2.sample(s_end)
        assert (p.x_m, p.y_m) == pytest.approx((17.6, 14.6), abs=1e-12)
        assert p.psi_rad == pytest.approx(TH_C, abs=1e-12)
    p = ex2.sample(-4.0)
    assert (p.x_m, p.y_m, p.psi_rad) == (-5.0, 1.0, 0.0)


def test_arc_points_lie_on_the_fillet_circle(ex2: ReferencePath) -> None:
    # Fillet at B turns right: centre R below the line y = 16, T_A before B.
    arc = ex2.segments[3]
    s = np.linspace(arc.s0_m, arc.s0_m + arc.length_m, 101)
    p = ex2.sample(s)
    cx, cy = 8.2 + T_A, 16.0 - R
    assert np.hypot(p.x_m - cx, p.y_m - cy) == pytest.approx(np.full(101, R), abs=1e-12)


def test_sample_shapes_and_types(ex2: ReferencePath) -> None:
    p = ex2.sample(1.0)
    assert all(type(v) is float for v in (p.x_m, p.y_m, p.psi_rad, p.curvature_1_m))
    grid = np.linspace(0.0, 30.0, 12).reshape(3, 4)
    p = ex2.sample(grid)
    assert all(np.shape(v) == (3, 4) for v in (p.x_m, p.y_m, p.psi_rad, p.curvature_1_m))
    assert p.x_m[1, 2] == pytest.approx(ex2.sample(float(grid[1, 2])).x_m, abs=0)
    with pytest.raises(ValueError, match="finite"):
        ex2.sample(np.array([1.0, math.nan]))


def test_sample_time_is_arc_length_at_reference_speed(ex2: ReferencePath) -> None:
    p = ex2.sample_time(2.5, 2.0)
    assert (p.x_m, p.y_m) == pytest.approx((0.0, 1.0))
    p = ex2.sample_time(np.array([0.0, 2.5]), 2.0)
    assert p.x_m == pytest.approx([-5.0, 0.0])


def test_psi_is_wrapped_for_westward_paths() -> None:
    path = ReferencePath.from_waypoints([(0.0, 0.0), (-10.0, 0.0), (-10.0, -10.0)], [0, 2, 0])
    p = path.sample(np.linspace(0.0, path.length_m, 1001))
    assert np.all(p.psi_rad > -math.pi)
    assert np.all(p.psi_rad <= math.pi)
    assert path.start_heading_rad == pytest.approx(math.pi)
    assert p.psi_rad[-1] == pytest.approx(-math.pi / 2)
    # Heading along the left turn (west -> south) is continuous once unwrapped.
    assert np.max(np.abs(np.diff(np.unwrap(p.psi_rad)))) < 0.01


def test_straight_line_example1() -> None:
    path = ReferencePath.from_waypoints([(0.0, 0.0), (21.0, 15.0)], [5.0, 5.0])
    assert path.length_m == pytest.approx(math.hypot(21.0, 15.0), abs=1e-12)
    assert math.degrees(path.start_heading_rad) == pytest.approx(35.5377, abs=1e-4)
    p = path.sample(np.array([0.0, 10.0, path.length_m]))
    assert p.x_m == pytest.approx([0.0, 10 * 21 / math.hypot(21, 15), 21.0])
    assert np.all(p.curvature_1_m == 0.0)
    # A collinear middle waypoint with a fillet adds no arc and no length.
    path3 = ReferencePath.from_waypoints([(0.0, 0.0), (10.5, 7.5), (21.0, 15.0)], [0, 3.0, 0])
    assert [seg.kind for seg in path3.segments] == [SegmentKind.LINE, SegmentKind.LINE]
    assert path3.length_m == pytest.approx(path.length_m, abs=1e-12)


def test_sharp_corner_heading_jumps_and_length_is_polyline() -> None:
    path = ReferencePath.from_waypoints(EX2_POINTS, [0.0] * 5)
    assert path.length_m == pytest.approx(L_SA + L_AB + L_BC + L_CT, abs=1e-12)
    p = path.sample(np.array([L_SA - 1e-9, L_SA]))
    assert p.psi_rad == pytest.approx([0.0, TH_A])
    assert (float(p.x_m[1]), float(p.y_m[1])) == pytest.approx((1.6, 1.0))


def test_closest_s_recovers_arc_length_of_offset_points(ex2: ReferencePath) -> None:
    s = np.linspace(0.0, ex2.length_m, 2001)
    p = ex2.sample(s)
    # 0.3 m to the left of the path (inside every arc, whose radius is 1.5 m).
    nx, ny = -np.sin(p.psi_rad), np.cos(p.psi_rad)
    got = ex2.closest_s(p.x_m + 0.3 * nx, p.y_m + 0.3 * ny)
    assert np.max(np.abs(got - s)) < 1e-9
    assert type(ex2.closest_s(0.0, 0.0)) is float
    assert ex2.closest_s(-2.0, 5.0) == pytest.approx(3.0)
    assert ex2.closest_s(-9.0, 1.0) == 0.0
    assert ex2.closest_s(30.0, 10.0) == pytest.approx(ex2.length_m)


def test_closest_s_window_restricts_the_search() -> None:
    # Out along y = 0 and back along y = 1: a point at y = 0.4 is nearer the outbound leg.
    path = ReferencePath.from_waypoints([(0, 0), (10, 0), (10, 1), (0, 1)], [0, 0.5, 0.5, 0])
    assert path.closest_s(5.0, 0.4) == pytest.approx(5.0)
    s_back = path.closest_s(5.0, 0.4, s_min_m=12.0)
    p = path.sample(s_back)
    assert (p.x_m, p.y_m) == pytest.approx((5.0, 1.0), abs=1e-9)
    # Window ends inside an arc: the nearest allowed point is the window's end.
    arc = path.segments[1]
    s_end = arc.s0_m + 0.3
    got = path.closest_s(10.5, 0.5, s_max_m=s_end)
    assert got == pytest.approx(s_end, abs=1e-12)
    with pytest.raises(ValueError, match="window"):
        path.closest_s(0.0, 0.0, s_min_m=5.0, s_max_m=4.0)


def test_example2_obstacles_sit_just_right_and_left_of_the_path(ex2: ReferencePath) -> None:
    offsets = []
    for ox, oy in ((5.0, 8.0), (7.0, 14.0)):
        p = ex2.sample(ex2.closest_s(ox, oy))
        # Signed offset, + to the left of the direction of travel.
        offsets.append(math.cos(p.psi_rad) * (oy - p.y_m) - math.sin(p.psi_rad) * (ox - p.x_m))
    assert offsets[0] == pytest.approx(-0.293, abs=0.001)
    assert offsets[1] == pytest.approx(0.293, abs=0.001)


def test_fillet_too_large_names_the_waypoint() -> None:
    with pytest.raises(WaypointPathError, match=r"^waypoint 3: fillet radius 30 m") as info:
        # 30 tan(18.85 deg / 2) = 4.98 m of tangent, but C-T is 4.33 m long.
        ReferencePath.from_waypoints(EX2_POINTS, [0, 1.5, 1.5, 30.0, 0])
    assert info.value.waypoint_index == 3
    assert isinstance(info.value, PathError)
    # Each fillet alone fits in B-C (5.3 m: 4.57 m at B, 4.15 m at C) but not both together;
    # the larger one is named.
    with pytest.raises(WaypointPathError, match=r"waypoint 3's fillet takes 4\.15") as info:
        ReferencePath.from_waypoints(EX2_POINTS, [0, 1.5, 7.0, 25.0, 0])
    assert info.value.waypoint_index == 2


@pytest.mark.parametrize(
    ("points", "radii", "index", "fragment"),
    [
        ([(0, 0), (0, 0), (5, 5)], [0, 0, 0], 1, "is the same point as waypoint 0"),
        ([(0, 0), (5, 0), (0, 0)], [0, 0, 0], 1, "reverses by 180 degrees"),
        ([(0, 0), (5, 0), (5, 5)], [0, -1.0, 0], 1, "turn radius must be >= 0 m, got -1"),
        ([(0, 0), (5, math.nan), (5, 5)], [0, 0, 0], 1, "finite"),
    ],
)
def test_bad_waypoints_raise_path_error_naming_the_index(
    points: list[tuple[float, float]], radii: list[float], index: int, fragment: str
) -> None:
    with pytest.raises(WaypointPathError, match=fragment) as info:
        ReferencePath.from_waypoints(points, radii)
    assert info.value.waypoint_index == index
    assert str(info.value).startswith(f"waypoint {index}: ")


def test_too_few_points_and_radius_count() -> None:
    with pytest.raises(PathError, match="at least two waypoints, got 1"):
        ReferencePath.from_waypoints([(0.0, 0.0)], [0.0])
    with pytest.raises(PathError, match="2 turn radii given for 3 waypoints"):
        ReferencePath.from_waypoints([(0, 0), (1, 0), (1, 1)], [0.0, 0.0])


def test_one_sample_fast_path_matches_the_vectorised_path(ex2: ReferencePath) -> None:
    rng = np.random.default_rng(7)
    s = np.concatenate(
        (rng.uniform(-2.0, ex2.length_m + 2.0, 500), [seg.s0_m for seg in ex2.segments])
    )
    batch = ex2.sample(s)
    one = [ex2.sample(float(v)) for v in s]
    for name in ("x_m", "y_m", "psi_rad", "curvature_1_m"):
        got = np.array([getattr(p, name) for p in one])
        assert np.max(np.abs(got - getattr(batch, name))) < 1e-12, name
    # A one-element array takes the fast path but keeps its shape.
    p = ex2.sample(np.array([[3.0]]))
    assert np.shape(p.x_m) == (1, 1)
    assert float(p.x_m[0, 0]) == ex2.sample(3.0).x_m


def test_one_point_closest_s_matches_the_vectorised_path(ex2: ReferencePath) -> None:
    rng = np.random.default_rng(11)
    x = rng.uniform(-8.0, 20.0, 400)
    y = rng.uniform(-2.0, 19.0, 400)
    for window in ({}, {"s_min_m": 6.0, "s_max_m": 22.5}, {"s_min_m": 27.8}):
        batch = ex2.closest_s(x, y, **window)
        pairs = zip(x.tolist(), y.tolist(), strict=True)
        one = np.array([ex2.closest_s(a, b, **window) for a, b in pairs])
        assert np.max(np.abs(one - batch)) < 1e-9, window
        lo = window.get("s_min_m", 0.0)
        hi = window.get("s_max_m", ex2.length_m)
        assert np.all((batch >= lo) & (batch <= hi))
    with pytest.raises(ValueError, match="finite"):
        ex2.closest_s(math.nan, 0.0)


def test_closest_s_is_the_nearest_point_by_brute_force(ex2: ReferencePath) -> None:
    dense = np.linspace(0.0, ex2.length_m, 100_001)
    p = ex2.sample(dense)
    rng = np.random.default_rng(3)
    for x, y in rng.uniform([-8.0, -2.0], [20.0, 19.0], size=(50, 2)):
        brute = np.min(np.hypot(p.x_m - x, p.y_m - y))
        q = ex2.sample(ex2.closest_s(float(x), float(y)))
        assert math.hypot(q.x_m - x, q.y_m - y) <= brute + 1e-9


def test_absurd_coordinates_are_rejected() -> None:
    with pytest.raises(WaypointPathError, match=r"^waypoint 1: coordinates must be within 1e\+07"):
        ReferencePath.from_waypoints([(0.0, 0.0), (1e300, 0.0)], [0.0, 0.0])


def test_random_paths_are_continuous_and_their_arcs_tangent() -> None:
    rng = np.random.default_rng(5)
    built = 0
    for _ in range(300):
        n = int(rng.integers(3, 8))
        points = [tuple(p) for p in rng.uniform(-50.0, 50.0, (n, 2))]
        radii = list(rng.uniform(0.1, 8.0, n))
        problems = fillet_problems(points, radii)
        if problems:
            with pytest.raises(WaypointPathError) as info:
                ReferencePath.from_waypoints(points, radii)
            assert info.value.waypoint_index == problems[0][0]
            assert 1 <= info.value.waypoint_index <= n - 2
            continue
        path = ReferencePath.from_waypoints(points, radii)
        built += 1
        s = np.linspace(0.0, path.length_m, 5_001)
        p = path.sample(s)
        ds = s[1] - s[0]
        assert np.max(np.hypot(np.diff(p.x_m), np.diff(p.y_m))) <= ds * (1 + 1e-9)
        kappa_max = 1.0 / min(radii[1:-1])
        assert np.max(np.abs(np.diff(np.unwrap(p.psi_rad)))) <= kappa_max * ds * (1 + 1e-6)
        # Each arc's middle lies R (1 / cos(theta / 2) - 1) inside its corner.
        for seg in path.segments:
            if seg.kind is not SegmentKind.ARC:
                continue
            radius = 1.0 / abs(seg.curvature_1_m)
            theta = seg.length_m / radius
            mid = path.sample(seg.s0_m + 0.5 * seg.length_m)
            cx, cy = points[seg.corner_index]
            expected = radius * (1.0 / math.cos(theta / 2.0) - 1.0)
            assert math.hypot(mid.x_m - cx, mid.y_m - cy) == pytest.approx(expected, abs=1e-9)
        assert (float(p.x_m[-1]), float(p.y_m[-1])) == pytest.approx(points[-1], abs=1e-9)
    assert built > 50
