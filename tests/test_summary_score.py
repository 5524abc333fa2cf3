"""score_flight over hand-made truth records: distances, sides, attribution, flags, JSON keys."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from geoavoid_mav.guidance import Mode, Side
from geoavoid_mav.sim.kinematic import WorldObstacle
from geoavoid_mav.sim.record import EpisodeRecord, EpisodeTracker, FlightRecord, StopCause
from geoavoid_mav.sim.summary import score_flight
from tests.tools.contract import SPEC_KEYS


def straight_record(
    episodes: tuple[EpisodeRecord, ...], target: tuple[float, float] = (10.0, 0.1)
) -> FlightRecord:
    # East along y = 0 at 1 m/s for 10 s, stopped on the last sample; tracking from t = 1 s.
    t = np.round(np.arange(0.0, 10.0 + 1e-9, 0.01), 6)
    vx = np.ones_like(t)
    vx[-1] = 0.0
    return FlightRecord(
        t_s=t, x_m=t.copy(), y_m=np.zeros_like(t), vx_mps=vx, vy_mps=np.zeros_like(t),
        psi_rad=np.zeros_like(t), mode=np.zeros(t.size, dtype=np.int8), t_track_start_s=1.0,
        t_stop_s=10.0, target_xy_m=target, episodes=episodes, stop_cause=StopCause.ARRIVED,
    )


OBSTACLES = (
    WorldObstacle("A", 5.0, -1.5, 1.0),  # right of the track: passed on the left
    WorldObstacle("B", 5.0, 2.0, 0.5),  # left of the track: passed on the right
    WorldObstacle("C", 8.0, 1.3, 1.0),  # 1.3 < 1.0 + 0.35: a collision, no episode
    WorldObstacle("D", 5.0, -3.0, 0.2, 0.0, 0.5),  # moving north at 0.5 m/s
)


def score(record: FlightRecord, obstacles=OBSTACLES):
    return score_flight(
        record, obstacles, "hand", vehicle_radius_m=0.35, autopilot="none",
        wall_time_s=0.25, total_wall_time_s=1.5, time_limit_s=60.0,
    )


def test_distances_sides_attribution_and_flags() -> None:
    episodes = (
        EpisodeRecord((5.1, -1.45), Side.LEFT, 3.0, 4.5),  # nearest A
        EpisodeRecord((4.9, 2.1), Side.RIGHT, 4.0, 5.5),  # nearest B
        # D is at (5, -1.0) at t = 5 s: world time 4 s (it moves from tracking start, t = 1 s)
        EpisodeRecord((5.0, -1.05), Side.LEFT, 5.0, 5.2),
    )
    summary = score(straight_record(episodes))
    by_id = {o.id: o for o in summary.obstacles}
    assert [o.id for o in summary.obstacles] == ["A", "B", "C", "D"]  # world order
    assert by_id["A"].min_distance_m == pytest.approx(1.5)
    assert by_id["B"].min_distance_m == pytest.approx(2.0)
    assert by_id["C"].min_distance_m == pytest.approx(1.3)
    # D moves from tracking start (world time w = t - 1 s): the vehicle at x = w + 1, D at
    # y = 0.5 w - 3; the least of hypot(w - 4, 0.5 w - 3) is sqrt(0.8) at w = 4.4 s.
    assert by_id["D"].min_distance_m == pytest.approx(math.sqrt(0.8), abs=1e-4)
    assert (by_id["A"].side, by_id["B"].side, by_id["C"].side) == ("left", "right", "none")
    assert [(e.obstacle, e.side) for e in summary.avoidance_episodes] == [
        ("A", "left"), ("B", "right"), ("D", "left"),
    ]
    assert summary.avoidance_episodes[0].t_start_s == pytest.approx(2.0)  # from t_track_start
    assert summary.avoidance_episodes[0].t_end_s == pytest.approx(3.5)
    assert summary.collided  # C (and D) inside radius + vehicle radius
    assert summary.reached_target
    assert summary.arrival_error_m == pytest.approx(0.1)
    assert summary.flight_time_s == pytest.approx(9.0)
    assert summary.path_length_m == pytest.approx(9.0)
    assert not summary.success


def test_success_needs_no_collision_stop_near_t_and_the_time_limit() -> None:
    clear = (WorldObstacle("A", 5.0, -1.5, 1.0),)
    summary = score(straight_record(()), clear)
    assert summary.success
    assert not summary.collided
    assert summary.obstacles[0].side == "none"
    far = score(straight_record((), target=(10.0, 0.25)), clear)
    assert not far.reached_target  # 0.25 m > 0.2 m
    assert not far.success
    late = score_flight(
        straight_record(()), clear, "hand", vehicle_radius_m=0.35, autopilot="none",
        wall_time_s=0.0, total_wall_time_s=0.0, time_limit_s=8.0,
    )
    assert late.reached_target
    assert not late.success


def test_collision_is_decided_on_the_unrounded_distance() -> None:
    # Contact is R_ob + R_mc = 1.35 m. 1.2 um inside it is a collision, and the file shows the
    # distance below contact (1.3499, never rounded up to 1.3500); 1.35 exactly is touching.
    for offset, collided, shown in (
        (1.3499988, True, 1.3499),
        (1.3499, True, 1.3499),
        (1.35, False, 1.35),
        (1.35004, False, 1.35),  # outside contact: rounded as every distance is
    ):
        summary = score(straight_record(()), (WorldObstacle("A", 5.0, -offset, 1.0),))
        assert summary.collided is collided, offset
        assert summary.obstacles[0].min_distance_m == shown, offset
        assert (summary.obstacles[0].min_distance_m < 1.35) is collided  # self-consistent


def escape_record(episodes: tuple[EpisodeRecord, ...]) -> FlightRecord:
    """East along y = 0, but at the sample nearest the obstacle at (5, -1.5) the velocity
    points straight away from it (north, as ESCAPE flies): the old rule's tie."""
    record = straight_record(episodes)
    k = int(np.argmin(np.abs(record.x_m - 5.0)))
    vx, vy = record.vx_mps.copy(), record.vy_mps.copy()
    vx[k], vy[k] = 0.0, 1.0
    return dataclasses.replace(record, vx_mps=vx, vy_mps=vy)


def test_side_comes_from_the_episodes_not_the_velocity_at_the_closest_sample() -> None:
    obstacle = (WorldObstacle("A", 5.0, -1.5, 1.0),)
    left = (EpisodeRecord((5.0, -1.5), Side.LEFT, 3.0, 4.0),)
    assert score(escape_record(left), obstacle).obstacles[0].side == "left"
    right = (EpisodeRecord((5.0, -1.5), Side.RIGHT, 3.0, 4.0),)
    assert score(escape_record(right), obstacle).obstacles[0].side == "right"


def test_episodes_that_disagree_leave_the_side_to_the_angle_swept() -> None:
    # The track passes A (below it) on the left and B (above it) on the right: A's episodes
    # latched both sides, B's none; the bearing obstacle -> vehicle turns clockwise past A.
    flip = (
        EpisodeRecord((5.0, -1.5), Side.LEFT, 3.0, 3.5),
        EpisodeRecord((5.0, -1.5), Side.RIGHT, 3.5, 4.5),
        EpisodeRecord((4.9, 2.0), Side.NONE, 4.0, 5.0),  # no side latched at all
    )
    obstacles = OBSTACLES[:2]
    sides = [o.side for o in score(escape_record(flip), obstacles).obstacles]
    assert sides == ["left", "right"]


def test_json_has_the_contract_keys_in_order() -> None:
    summary = score(straight_record((EpisodeRecord((5.0, -1.5), Side.LEFT, 3.0, 4.0),)))
    data = json.loads(summary.to_json())
    assert list(data) == SPEC_KEYS
    assert list(data["obstacles"][0]) == ["id", "radius_m", "min_distance_m", "side"]
    assert list(data["avoidance_episodes"][0]) == ["obstacle", "side", "t_start_s", "t_end_s"]
    assert data["wall_time_s"] == 0.25
    assert data["total_wall_time_s"] == 1.5
    assert summary.with_total_wall_time(2.0).total_wall_time_s == 2.0


def test_episode_tracker_splits_on_governing_change_and_keeps_escape() -> None:
    tracker = EpisodeTracker()
    steps = [  # (t, mode, governing, side)
        (0.0, Mode.TRACK, -1, 0),
        (0.1, Mode.AVOID, 0, 1),
        (0.2, Mode.ESCAPE, 0, 1),  # grazing R inside the same episode
        (0.3, Mode.AVOID, 0, 1),
        (0.4, Mode.AVOID, 1, -1),  # a more threatening obstacle takes over
        (0.5, Mode.TRACK, -1, 0),
        (0.6, Mode.AVOID, 1, -1),
    ]
    for t, mode, governing, side in steps:
        tracker.update(t, int(mode), governing, side, (float(governing), 0.0))
    episodes = tracker.finish()
    assert [(e.sensed_xy_m[0], e.side, e.t_start_s, e.t_end_s) for e in episodes] == [
        (0.0, Side.LEFT, 0.1, 0.3),
        (1.0, Side.RIGHT, 0.4, 0.4),
        (1.0, Side.RIGHT, 0.6, 0.6),
    ]
