"""The world's motion and shapes, and the SITL's range sensor on them: a moving cylinder read at
two world times, a wall and a box at known geometry (centimetre fields of real OBSTACLE_DISTANCE
messages), the polygon cast against beams sampled every 0.25 degree, patrols and routes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.dynamics.state import VehicleState, hover_state
from sitl.sensors.obstacle import ObstacleSensor
from sitl.sensors.range import cast_polygon_ranges
from sitl.world import Cylinder, SimWorld
from sitl.world.motion import Motion, MotionKind, world_time_s
from sitl.world.shapes import Block, Slab, polygon_nearest

pytestmark = [pytest.mark.unit]

FREE_CM = 501  # max_distance + 1: nothing within the 5 m range


def scan_cm(world: SimWorld, t_world_s: float, x: float = 0.0, y: float = 0.0,
            psi: float = 0.0) -> list[int]:
    """One OBSTACLE_DISTANCE's distances (cm), the vehicle at (x, y) heading psi."""
    sensor = ObstacleSensor(world, np.random.default_rng(0))
    state = VehicleState.from_tuple(hover_state(x, y, 5.0, psi, 0.0))
    [msg] = sensor.messages(1_000_000, state, world.obstacle_positions(t_world_s))
    return list(msg.distances)


def test_a_moving_cylinder_is_read_where_it_is_at_each_scan() -> None:
    world = SimWorld(obstacles=(Cylinder("M", 4.0, 0.0, 0.5, vx_mps=0.0, vy_mps=1.0),))
    at0 = scan_cm(world, 0.0)
    assert at0[0] == 350  # dead ahead: 4 m to the centre, 0.5 m radius
    assert at0[67] == FREE_CM
    at2 = scan_cm(world, 2.0)  # now at (4, 2): 4.472 m, 26.57 degrees left of the nose
    assert at2[0] == FREE_CM  # it spans 20.1..33.0 degrees left: clear of the nose sector
    assert at2[67] == 397  # bearing -25 degrees holds the nearest point: 4.472 - 0.5 m
    assert at2[66] == 398  # its edge ray at -27.5 degrees passes 0.93 degrees off the centre
    assert at2[68] == 407  # its edge ray at -22.5 degrees, 4.07 degrees off
    assert at2[69] == FREE_CM


def test_a_wall_reads_as_the_slab_it_is() -> None:
    # A 0.2 m thick wall from (3, -2) to (3, 2): its near face is 2.9 m ahead.
    world = SimWorld(walls=(Slab("W", (3.0, -2.0), (3.0, 2.0), 0.2),))
    cm = scan_cm(world, 0.0)
    assert cm[0] == 290
    assert cm[6] == round(290 / math.cos(math.radians(27.5)))  # nearest at the sector's edge
    assert cm[7] == round(290 / math.cos(math.radians(32.5)))  # the wall's end is in sector 7
    assert cm[8] == FREE_CM  # 37.5..42.5 degrees right of the nose passes the end
    assert cm[65] == round(290 / math.cos(math.radians(32.5)))  # symmetric on the left
    assert cm[12:60] == [FREE_CM] * 48  # nothing behind
    # Turned to face north, the wall is on the right: bearing 90 degrees is sector 18.
    assert scan_cm(world, 0.0, psi=math.pi / 2)[18] == 290


def test_inside_a_box_every_sector_reads_zero_then_min_range() -> None:
    world = SimWorld(boxes=(Block("B", 0.5, 0.0, 2.0, 2.0),))
    assert set(scan_cm(world, 0.0)) == {20}  # 0 m, written as min_distance (0.2 m)


def beam_reference(x: float, y: float, psi: float, polygons: np.ndarray,
                   bearing: float, half_width: float, max_range: float) -> float:
    """Nearest hit over beams every 0.25 degree across the sector, marched in 2 mm steps."""
    steps = np.arange(0.0, max_range + 1e-9, 0.002)
    beams = np.linspace(bearing - half_width, bearing + half_width, 21)
    ang = psi - beams  # bearings clockwise from the nose -> ENU angles
    px = x + steps[None, :] * np.cos(ang)[:, None]
    py = y + steps[None, :] * np.sin(ang)[:, None]
    hit = np.zeros(px.shape, dtype=bool)
    for corners in polygons:
        hit |= polygon_nearest(px, py, tuple(map(tuple, corners)))[2]
    return float(np.where(hit, steps[None, :], math.inf).min())


def test_the_polygon_cast_matches_sampled_beams() -> None:
    shapes = [Slab("W", (3.0, -5.0), (2.0, 5.0), 0.3), Block("B", -2.0, 1.0, 2.0, 1.0, 0.5)]
    polygons = np.array([s.corners_m for s in shapes])
    bearings = np.radians(np.arange(0.0, 360.0, 20.0))
    bearings = (bearings + math.pi) % (2 * math.pi) - math.pi
    hw = math.radians(2.5)
    for x, y, psi in ((0.0, 0.3, 0.0), (-0.5, -1.0, 2.2)):
        cast = cast_polygon_ranges(x, y, psi, polygons, bearings, hw, 5.0)[0]
        reference = np.array([beam_reference(x, y, psi, polygons, b, hw, 5.0)
                              for b in bearings])
        assert np.array_equal(np.isfinite(cast), np.isfinite(reference))
        assert np.isfinite(cast).sum() >= 5
        finite = np.isfinite(cast)
        assert np.max(np.abs(cast[finite] - reference[finite])) <= 0.0021  # the 2 mm march


def test_patrol_goes_back_and_forth_and_a_route_stops_at_its_end() -> None:
    patrol = Motion(MotionKind.PATROL, 8.0, -4.0, waypoints=((8.0, 4.0),), speed_mps=1.0)
    assert patrol.position_at(0.0) == (8.0, -4.0)
    assert patrol.position_at(3.0) == pytest.approx((8.0, -1.0))
    assert patrol.position_at(8.0) == pytest.approx((8.0, 4.0))  # turns round
    assert patrol.position_at(11.0) == pytest.approx((8.0, 1.0))
    assert patrol.position_at(19.0) == pytest.approx((8.0, -1.0))  # 16 s a lap
    assert patrol.velocity_at(11.0) == pytest.approx((0.0, -1.0))
    route = Motion(MotionKind.ROUTE, 0.0, 0.0, waypoints=((3.0, 4.0), (3.0, 10.0)),
                   speed_mps=2.0)
    assert route.position_at(1.0) == pytest.approx((1.2, 1.6))
    assert route.position_at(4.0) == pytest.approx((3.0, 7.0))  # 5 m, then 3 m up the 2nd leg
    assert route.position_at(100.0) == pytest.approx((3.0, 10.0))  # hovers at its end
    xs, ys = route.positions(np.array([0.0, 2.5, 5.5]))
    assert xs.tolist() == pytest.approx([0.0, 3.0, 3.0])
    assert ys.tolist() == pytest.approx([0.0, 4.0, 10.0])
    with pytest.raises(ValueError, match="positive speed"):
        Motion(MotionKind.PATROL, 0.0, 0.0, waypoints=((1.0, 0.0),), speed_mps=0.0)


def test_world_time_counts_from_tracking_start_and_waits_before_it() -> None:
    assert world_time_s(np.array([0.0, 7.0, 7.8, 9.3]), 7.8).tolist() == pytest.approx(
        [0.0, 0.0, 0.0, 1.5])
    assert world_time_s(3.0, math.nan) == 3.0  # no tracking start known: the record's clock


def test_shapes_distances_for_the_scorer() -> None:
    wall = Slab("W", (0.0, 0.0), (4.0, 0.0), 0.4)
    assert wall.radius_m == 0.2
    assert wall.distance_m(np.array([2.0, 5.0, -3.0]), np.array([1.0, 4.0, 0.0])).tolist() == (
        pytest.approx([1.0, math.hypot(1.0, 4.0), 3.0]))
    box = Block("B", 0.0, 0.0, 4.0, 2.0, math.pi / 2)  # 4 m along north, 2 m across
    assert box.radius_m == 0.0
    assert box.distance_m(np.array([0.0, 3.0, 0.5, 2.0]), np.array([3.0, 0.0, 0.5, 3.0])).tolist() \
        == pytest.approx([1.0, 2.0, 0.0, math.hypot(1.0, 1.0)])
