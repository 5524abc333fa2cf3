"""The scorer on moving cylinders, walls and boxes: each obstacle measured where it was at the
same instant (world time from tracking start), a wall by its centre line with half its
thickness as radius, a box by itself with radius 0, summary order, attribution, and a
micrometre penetration of a wall's contact reported as a collision."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geoavoid_mav.files import Box, Wall
from geoavoid_mav.guidance.types import Side
from geoavoid_mav.sim.kinematic import WorldObstacle
from geoavoid_mav.sim.record import EpisodeRecord, FlightRecord, StopCause
from geoavoid_mav.sim.summary import score_flight

pytestmark = [pytest.mark.unit]


def east_record(episodes: tuple[EpisodeRecord, ...] = ()) -> FlightRecord:
    # East along y = 0 at 1 m/s, x = t, for 10 s; tracking starts at t = 2 s (world time 0).
    t = np.round(np.arange(0.0, 10.0 + 1e-9, 0.001), 6)
    vx = np.ones_like(t)
    vx[-1] = 0.0
    return FlightRecord(
        t_s=t, x_m=t.copy(), y_m=np.zeros_like(t), vx_mps=vx, vy_mps=np.zeros_like(t),
        psi_rad=np.zeros_like(t), mode=np.zeros(t.size, dtype=np.int8), t_track_start_s=2.0,
        t_stop_s=10.0, target_xy_m=(10.0, 0.0), episodes=episodes,
        stop_cause=StopCause.ARRIVED,
    )


def score(record: FlightRecord, obstacles: tuple[object, ...]):
    return score_flight(record, obstacles, "w", vehicle_radius_m=0.35, autopilot="none",
                        wall_time_s=0.1, total_wall_time_s=0.2)


def test_moving_cylinders_walls_and_boxes_in_order_at_the_same_instant() -> None:
    obstacles = (
        WorldObstacle("M", 6.0, -3.5, 0.3, 0.0, 1.0),  # north at 1 m/s from tracking start
        Wall(id="W", start=(3.0, 1.2), end=(8.0, 1.2), thickness_m=0.4),
        Box(id="B", x=9.0, y=-1.0, length_m=2.0, width_m=1.0),
    )
    episodes = (
        EpisodeRecord((5.0, 1.0), Side.RIGHT, 4.0, 5.0),  # 0.2 m from W's centre line
        EpisodeRecord((9.0, -0.6), Side.LEFT, 8.5, 9.0),  # 0.1 m from B's north face
    )
    summary = score(east_record(episodes), obstacles)
    got = [(o.id, o.radius_m, o.min_distance_m, o.side) for o in summary.obstacles]
    # M at world time w is at (6, w - 3.5), the vehicle at (w + 2, 0): the least distance is
    # sqrt((w - 4)^2 + (w - 3.5)^2) at w = 3.75 s, sqrt(0.125) = 0.3536 m. (Moving it from
    # t = 0 of the record instead would give sqrt(3.125) = 1.7678 m.)
    assert got == [
        ("M", 0.3, pytest.approx(math.sqrt(0.125), abs=1e-4), "none"),
        ("W", 0.2, 1.2, "right"),  # to the centre line, radius half the thickness
        ("B", 0.0, 0.5, "left"),  # to the box itself
    ]
    assert summary.collided  # M: 0.354 < 0.3 + 0.35
    assert [(e.obstacle, e.side, e.t_start_s) for e in summary.avoidance_episodes] == [
        ("W", "right", 2.0), ("B", "left", 6.5),
    ]


def test_a_micrometre_inside_a_walls_contact_is_a_collision() -> None:
    contact_m = 0.1 + 0.35  # half the 0.2 m thickness + R_mc
    wall = Wall(id="W", start=(2.0, contact_m - 1.2e-6), end=(8.0, contact_m - 1.2e-6),
                thickness_m=0.2)
    summary = score(east_record(), (wall,))
    [result] = summary.obstacles
    assert summary.collided
    assert result.min_distance_m == 0.4499  # never rounded up to the contact distance
    clear = Wall(id="W", start=(2.0, contact_m), end=(8.0, contact_m), thickness_m=0.2)
    assert not score(east_record(), (clear,)).collided
