"""Straight segments from one scan: the SITL's ray-cast of a wall at three ranges and three
angles, with and without range noise (direction and end-point errors as numbers), a box's two
faces meeting at its corner, a corridor's two walls with their far ends out of range."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geoavoid_mav.perception import PoseEnu, RangeScan, Segment, extract_segments
from sitl.sensors.range import RangeSensor, RangeSensorConfig
from sitl.world.shapes import Block, Slab

pytestmark = [pytest.mark.unit]

POSE = PoseEnu(t_s=0.0, x_m=0.0, y_m=0.0, psi_rad=0.3)


def scan_of(shapes: list[Slab | Block], noise_std_m: float = 0.0, seed: int = 1,
            pose: PoseEnu = POSE) -> RangeScan:
    sensor = RangeSensor(RangeSensorConfig(noise_std_m=noise_std_m),
                         np.random.default_rng(seed))
    return sensor.scan(pose.t_s, pose.x_m, pose.y_m, pose.psi_rad, [], [], [],
                       polygons_m=np.array([s.corners_m for s in shapes]))


def face_in_range(a: np.ndarray, b: np.ndarray, max_range_m: float = 5.0) -> np.ndarray:
    """The part of segment a-b within range of the sensor at the origin (2 x 2)."""
    u = np.linspace(0.0, 1.0, 20001)
    points = a + u[:, None] * (b - a)
    inside = points[np.hypot(points[:, 0], points[:, 1]) <= max_range_m]
    return np.array([inside[0], inside[-1]])


def end_error_m(segment: Segment, truth: np.ndarray) -> float:
    """The larger end-point error, ends matched the better way round."""
    ends = np.array([[segment.start_x_m, segment.start_y_m], [segment.end_x_m, segment.end_y_m]])
    straight = np.hypot(*(ends - truth).T).max()
    crossed = np.hypot(*(ends - truth[::-1]).T).max()
    return float(min(straight, crossed))


def angle_error_rad(direction_rad: float, truth: np.ndarray) -> float:
    true_rad = math.atan2(truth[1, 1] - truth[0, 1], truth[1, 0] - truth[0, 0])
    return abs((direction_rad - true_rad + math.pi / 2) % math.pi - math.pi / 2)


@pytest.mark.parametrize("noise_std_m", [0.0, 0.02])
def test_a_wall_at_three_ranges_and_three_angles(noise_std_m: float) -> None:
    """A 2.4 m wall, 0.1 m thick, its near face at 1.5 / 3 / 4 m along 20 degrees ENU, turned
    0 / 30 / 60 degrees from facing the sensor. Worst errors measured (no noise / 2 cm noise):
    direction 1.04 / 1.09 degrees, ends 0.30 / 0.28 m (turned walls: an end seen in a sector
    at a grazing angle), facing the sensor 0.09 / 0.09 m."""
    worst_angle = worst_end = worst_facing = 0.0
    normal = math.radians(20.0)
    n = np.array([math.cos(normal), math.sin(normal)])
    for range_m in (1.5, 3.0, 4.0):
        for turn_deg in (0.0, 30.0, 60.0):
            along = normal + math.pi / 2 + math.radians(turn_deg)
            u = np.array([math.cos(along), math.sin(along)])
            centre = range_m * n + 0.05 * n  # the centre line 0.05 m behind the near face
            wall = Slab("W", tuple(centre - 1.2 * u), tuple(centre + 1.2 * u), 0.1)
            segments = extract_segments(scan_of([wall], noise_std_m), POSE)
            assert len(segments) == 1, (range_m, turn_deg, segments)
            [segment] = segments
            corners = np.array(wall.corners_m)
            faces = [corners[[0, 1]], corners[[2, 3]]]
            near_face = min(faces, key=lambda f: float(np.hypot(*f.mean(axis=0))))
            truth = face_in_range(*near_face)
            worst_angle = max(worst_angle, angle_error_rad(segment.direction_rad, truth))
            error = end_error_m(segment, truth)
            worst_end = max(worst_end, error)
            if turn_deg == 0.0:
                worst_facing = max(worst_facing, error)
            a, b = near_face
            u_face = float(np.clip(-a @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0))
            near_m = float(np.hypot(*(a + u_face * (b - a))))  # the face's nearest point
            assert segment.range_m == pytest.approx(near_m, abs=0.05)
            out_of_range = bool(np.hypot(*near_face.T).max() > 5.0)
            assert (segment.start_truncated or segment.end_truncated) == out_of_range
    assert math.degrees(worst_angle) < 1.5
    assert worst_end < 0.35
    assert worst_facing < 0.1


def test_a_box_gives_two_faces_meeting_at_its_corner() -> None:
    box = Block("B", 3.0, 0.5, 2.0, 1.5, math.radians(40.0))
    pose = PoseEnu(0.0, 0.0, 0.0, 0.0)
    segments = sorted(extract_segments(scan_of([box], pose=pose), pose),
                      key=lambda s: s.direction_rad)
    assert len(segments) == 2
    directions = [math.degrees(s.direction_rad) for s in segments]
    assert directions == pytest.approx([-139.04, -50.0], abs=0.5)  # the two faces' directions
    corner = np.array(box.corners_m[3])  # (1.752, 0.432): the corner facing the sensor
    for s in segments:
        ends = np.array([[s.start_x_m, s.start_y_m], [s.end_x_m, s.end_y_m]])
        assert float(np.hypot(*(ends - corner).T).min()) < 0.05


def test_a_corridor_gives_two_walls_cut_by_the_range() -> None:
    walls = [Slab("S", (-2.0, -1.5), (8.0, -1.5), 0.2), Slab("N", (-2.0, 1.5), (8.0, 1.5), 0.2)]
    pose = PoseEnu(0.0, 0.0, 0.0, 0.0)
    segments = sorted(extract_segments(scan_of(walls, pose=pose), pose), key=lambda s: s.start_y_m)
    assert [round(s.range_m, 3) for s in segments] == [1.4, 1.4]
    for s in segments:
        xs = sorted((s.start_x_m, s.end_x_m))
        assert xs[0] == pytest.approx(-2.0, abs=0.05)  # the walls' west ends, 2.4 m away
        assert xs[1] == pytest.approx(4.44, abs=0.05)  # the last point seen before 5 m
        west_first = s.start_x_m < s.end_x_m
        # the east end runs out of range: truncated; the west end is seen
        assert (s.start_truncated, s.end_truncated) == ((False, True) if west_first
                                                        else (True, False))
    assert segments[0].n_points == segments[1].n_points == 26
