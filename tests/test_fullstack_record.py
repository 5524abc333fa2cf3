"""How a full-stack flight becomes a FlightRecord: truth + the service's events and telemetry.

No processes: a truth table built here (a straight pass at 2 m/s east along y = 0 between two
obstacles), the service's ``events`` as its stats line gives them, and NAMED_VALUE_FLOAT
samples as the ground link receives them. Then the shared scorer on top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml

from geoavoid_mav.files import load_world
from geoavoid_mav.guidance import Side
from geoavoid_mav.sim.fullstack import GUIDANCE_PERIOD_S, build_record, seeded_world
from geoavoid_mav.sim.kinematic import WorldObstacle
from geoavoid_mav.sim.record import StopCause
from geoavoid_mav.sim.summary import score_flight
from tests.tools.processes import REPO_ROOT

OBSTACLES = (
    WorldObstacle("N", 10.0, 1.6, 1.0),  # north of the track: the vehicle passes it on its right
    WorldObstacle("S", 20.0, -1.6, 1.0),  # south: passed on the left
)
T0_S = 5.0  # tracking starts (autopilot time)


@dataclass
class FakeTruth:
    columns: dict[str, np.ndarray]


def truth() -> FakeTruth:
    t = np.round(np.arange(0.0, 25.0, 0.005), 3)
    moving = t >= T0_S
    x = np.where(moving, np.minimum(2.0 * (t - T0_S), 30.0), 0.0)
    vx = np.where(moving & (x < 30.0), 2.0, 0.0)
    zeros = np.zeros_like(t)
    return FakeTruth({
        "t_s": t, "x_m": x, "y_m": zeros, "vx_mps": vx, "vy_mps": zeros.copy(),
        "psi_rad": zeros.copy(), "omega_rad_s": zeros.copy(),
    })


def telemetry(t_s: float, d_m: float, alpha: float, beta: float) -> list[tuple[int, str, float]]:
    ms = round(t_s * 1e3)
    return [(ms, "D_t", d_m), (ms, "alpha", alpha), (ms, "beta", beta), (ms, "e", beta - alpha)]


def stats(events: list[tuple[float, str]]) -> dict:
    return {"tracking_start_t_s": T0_S, "events": [[t, e] for t, e in events]}


def test_episodes_from_events_and_telemetry() -> None:
    tr = truth()
    # Vehicle at x = 2 (t = 6) sees N 8 m ahead and 1.6 m left: alpha = psi - psi_mo < 0, so
    # the latched side is RIGHT (beta-); at x = 12 (t = 11) S is 8 m ahead, 1.6 m right: LEFT.
    psi_mo_n = math.atan2(1.6, 8.0)
    psi_mo_s = math.atan2(-1.6, 8.0)
    named = telemetry(5.9, 0.0, 0.0, 0.0)  # nothing governs yet: D_t 0 is skipped
    named += telemetry(6.04, math.hypot(8.0, 1.6), -psi_mo_n, -0.2)
    named += telemetry(11.0, math.hypot(8.0, 1.6), -psi_mo_s, 0.2)
    events = [
        (T0_S, "FLYING"),
        (6.0, "guidance AVOID"), (7.0, "guidance ESCAPE"), (7.5, "guidance TRACK"),
        (11.0, "guidance AVOID"), (12.0, "guidance TRACK"),
        (19.0, "guidance APPROACH"), (20.0, "guidance ARRIVED"), (20.0, "HOLDING"),
    ]
    record = build_record(tr, stats(events), named, (30.0, 0.0), OBSTACLES)
    assert record.t_track_start_s == T0_S
    assert record.t_stop_s == 20.0
    assert record.stop_cause is StopCause.ARRIVED
    first, second = record.episodes
    # AVOID then ESCAPE is one episode, ending one guidance period before TRACK.
    assert (first.t_start_s, first.t_end_s) == (6.0, pytest.approx(7.5 - GUIDANCE_PERIOD_S))
    assert first.side is Side.RIGHT
    assert first.sensed_xy_m == pytest.approx((10.08, 1.6), abs=1e-6)  # x(6.04) = 2.08
    assert second.side is Side.LEFT
    assert second.sensed_xy_m == pytest.approx((20.0, -1.6), abs=1e-6)
    # Mode per sample from the events; the telemetry held onto the truth's times.
    k = int(np.searchsorted(record.t_s, 6.5))
    assert record.mode[k] == 1  # AVOID
    assert record.mode[int(np.searchsorted(record.t_s, 7.2))] == 2  # ESCAPE
    assert record.mode[0] == -1  # before tracking
    assert record.series["beta_rad"][k] == pytest.approx(-0.2)
    assert record.series["speed_mps"][k] == pytest.approx(2.0)

    summary = score_flight(
        record, OBSTACLES, "pass", vehicle_radius_m=0.35, autopilot="px4", wall_time_s=1.0,
        total_wall_time_s=2.0,
    )
    assert [(e.obstacle, e.side) for e in summary.avoidance_episodes] == [
        ("N", "right"), ("S", "left"),
    ]
    assert summary.avoidance_episodes[0].t_start_s == pytest.approx(1.0)  # from tracking start
    assert [(o.id, o.side, o.min_distance_m) for o in summary.obstacles] == [
        ("N", "right", 1.6), ("S", "left", 1.6),
    ]
    assert summary.reached_target is True
    assert summary.flight_time_s == pytest.approx(15.0)


def test_episode_without_telemetry_goes_to_the_nearest_obstacle() -> None:
    events = [(T0_S, "FLYING"), (10.0, "guidance AVOID"), (10.5, "guidance TRACK")]
    record = build_record(truth(), stats(events), [], (30.0, 0.0), OBSTACLES)
    (episode,) = record.episodes
    # At t = 10 the vehicle is at x = 10, next to N (north, on its left): it passes on the right.
    assert episode.sensed_xy_m == (10.0, 0.0)
    assert episode.side is Side.RIGHT
    assert record.t_stop_s is None
    assert record.stop_cause is StopCause.TIMEOUT


def test_no_tracking_start_scores_the_whole_record() -> None:
    record = build_record(
        truth(), {"tracking_start_t_s": float("nan"), "events": []}, [], (30.0, 0.0), OBSTACLES
    )
    assert record.t_track_start_s == 0.0
    assert record.episodes == ()


def test_seed_replaces_the_worlds_seed_in_a_copy(tmp_path: Path) -> None:
    world = REPO_ROOT / "configs" / "worlds" / "paper_example1.yaml"
    assert seeded_world(world, None, tmp_path) == world
    copy = seeded_world(world, 42, tmp_path)
    assert copy.parent == tmp_path
    assert yaml.safe_load(copy.read_text(encoding="utf-8"))["seed"] == 42
    loaded, original = load_world(copy), load_world(world)
    assert loaded.seed == 42
    assert loaded.obstacles == original.obstacles
    assert loaded.home == original.home
