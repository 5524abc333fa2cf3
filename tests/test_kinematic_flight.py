"""Kinematic flights (unicycle of Eq. 5 + guidance core): Theorems 1-2 and the paper's examples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geoavoid_mav.files import load_mission, load_world
from geoavoid_mav.guidance import (
    GuidanceParams,
    GuidanceState,
    Mode,
    Obstacles,
    VehicleState,
    guidance_step,
)
from geoavoid_mav.guidance.laws import lyapunov_v0
from geoavoid_mav.path import ReferencePath
from geoavoid_mav.sim.kinematic import (
    KinematicScenario,
    WorldObstacle,
    fly_kinematic,
    unicycle_step,
)
from geoavoid_mav.sim.record import FlightRecord, StopCause
from geoavoid_mav.sim.run import example_files, scenario_from_files
from geoavoid_mav.sim.summary import Summary, score_flight


def fly_example(example: int, base: GuidanceParams) -> tuple[FlightRecord, Summary]:
    mission_path, world_path = example_files(example)
    scenario = scenario_from_files(load_mission(mission_path), load_world(world_path), base)
    record = fly_kinematic(scenario)
    summary = score_flight(
        record, scenario.obstacles, scenario.name, vehicle_radius_m=0.35, autopilot="none",
        wall_time_s=0.0, total_wall_time_s=0.0,
    )
    return record, summary


@pytest.fixture(scope="module")
def example1_paper() -> tuple[FlightRecord, Summary]:
    return fly_example(1, GuidanceParams.paper())


@pytest.fixture(scope="module")
def example2_paper() -> tuple[FlightRecord, Summary]:
    return fly_example(2, GuidanceParams.paper())


def test_unicycle_step_is_exact_on_a_circle() -> None:
    # v = 2 m/s, omega = 1 rad/s from the origin heading east: a circle of radius 2 centred at
    # (0, 2); after pi/2 s the vehicle is at (2, 2) heading north, whatever the step.
    for dt in (1e-3, 0.05):
        x, y, psi = np.zeros(1), np.zeros(1), np.zeros(1)
        steps = round((math.pi / 2) / dt)
        for _ in range(steps):
            x, y, psi = unicycle_step(x, y, psi, np.array([2.0]), np.array([1.0]), dt)
        t = steps * dt
        assert x[0] == pytest.approx(2.0 * math.sin(t), abs=1e-9)
        assert y[0] == pytest.approx(2.0 - 2.0 * math.cos(t), abs=1e-9)
        assert psi[0] == pytest.approx(t, abs=1e-9)


@pytest.mark.parametrize("params", [GuidanceParams.paper(), GuidanceParams.defaults()],
                         ids=["paper", "defaults"])
def test_theorem1_v0_decreases_from_an_offset_start(params: GuidanceParams) -> None:
    reference = ReferencePath.from_waypoints([(0.0, 0.0), (12.0, 0.0)], [0.0, 0.0])
    scenario = KinematicScenario(
        "offset", reference, (-0.3, 0.8), 0.4, reference.end_xy_m, (), params
    )
    record = fly_kinematic(scenario, t_max_s=3.0)  # the tracking phase; T is 12 m away
    assert record.stop_cause is StopCause.TIMEOUT
    track = record.mode == Mode.TRACK
    assert track.all()
    s = record.series
    v0 = lyapunov_v0(s["e1_m"], s["e2_m"], s["e3_rad"], params.k2)[track]
    assert v0[0] == pytest.approx(0.5 * (0.3**2 + 0.8**2), rel=0.4)  # about 0.36 at the start
    assert np.all(np.diff(v0) <= 1e-12), float(np.diff(v0).max())
    assert v0[-1] < 0.05 * v0[0]


def test_theorem2_v1_decreases_while_the_avoidance_law_flies(example1_paper) -> None:
    record, _ = example1_paper
    s = record.series
    law = s["avoid_law"] > 0.5
    first = int(np.argmax(law))
    stretch_end = first + int(np.argmin(law[first:]))  # the first run of avoid-law samples
    e = s["e_rad"][first:stretch_end]
    assert stretch_end - first > 100  # the law flew for a while (over 0.1 s)
    assert e[0] > 0.05  # alpha started well inside beta+ (side LEFT)
    v1 = 0.5 * e**2
    # Strictly decreasing down to a numerical floor (|e| ~ 1e-6 rad, where the discrete steps
    # next to the tangent point jitter), then staying below 1e-3 rad.
    above = np.abs(e) > 1e-6
    decaying = above[: int(np.argmin(above))] if not above.all() else above
    assert decaying.size > 100
    assert np.all(np.diff(v1[: decaying.size]) < 0.0)
    assert np.abs(e[decaying.size:]).max(initial=0.0) < 1e-3


def check_example(summary: Summary, record: FlightRecord, t2_s: float, r_m: float) -> None:
    sides = {o.id: o.side for o in summary.obstacles}
    assert sides == {"O1": "left", "O2": "right"}
    for o in summary.obstacles:
        assert o.min_distance_m >= r_m - 1e-3, o
        assert o.min_distance_m <= r_m + 0.05, o  # it does ride the circle (docs/guidance.md)
    episodes = summary.avoidance_episodes
    assert [(e.obstacle, e.side) for e in episodes] == [("O1", "left"), ("O2", "right")]
    assert abs(episodes[0].t_start_s - t2_s) <= 0.5
    assert summary.arrival_error_m <= 0.05
    assert summary.reached_target
    assert not summary.collided
    assert record.stop_cause is StopCause.ARRIVED


def test_paper_example1(example1_paper) -> None:
    record, summary = example1_paper
    check_example(summary, record, 2.4, 1.35)
    # reference yardstick: activations 2.33 s and 5.56 s, T after 17.2 s, path 26.3 m.
    assert summary.avoidance_episodes[0].t_start_s == pytest.approx(2.33, abs=0.02)
    assert summary.avoidance_episodes[1].t_start_s == pytest.approx(5.56, abs=0.05)
    assert summary.path_length_m == pytest.approx(26.3, abs=0.3)
    assert 15.0 < summary.flight_time_s < 19.0


def test_escape_on_the_paper_settings_keeps_the_episodes_side_and_counts_the_graze() -> None:
    """Without the exit angle the paper's settings graze R in ESCAPE (velocity radial at the
    closest sample): O1 is still passed on the LEFT its episodes latched, and the 1.2 um dip
    inside contact is a collision, shown below 1.35 m."""
    _, summary = fly_example(1, GuidanceParams.paper(avoid_exit_angle_rad=0.0))
    assert {e.side for e in summary.avoidance_episodes if e.obstacle == "O1"} == {"left"}
    assert [o.side for o in summary.obstacles] == ["left", "right"]
    assert summary.collided
    assert min(o.min_distance_m for o in summary.obstacles) == pytest.approx(1.3499)


def test_paper_example2(example2_paper) -> None:
    record, summary = example2_paper
    check_example(summary, record, 5.6, 1.35)
    # reference yardstick: activations 5.58 s and 8.88 s, path 32.2 m.
    assert summary.avoidance_episodes[0].t_start_s == pytest.approx(5.58, abs=0.05)
    assert summary.avoidance_episodes[1].t_start_s == pytest.approx(8.88, abs=0.05)
    assert summary.path_length_m == pytest.approx(32.2, abs=0.3)


def test_moving_obstacle_is_avoided() -> None:
    # An obstacle crossing the path from the right at 0.5 m/s; its risk circle is never entered.
    reference = ReferencePath.from_waypoints([(0.0, 0.0), (7.0, 0.0)], [0.0, 0.0])
    obstacle = WorldObstacle("M1", 4.0, -1.5, 0.5, 0.0, 0.5)
    params = GuidanceParams.defaults()
    scenario = KinematicScenario(
        "moving", reference, (0.0, 0.0), 0.0, reference.end_xy_m, (obstacle,), params
    )
    record = fly_kinematic(scenario)
    summary = score_flight(
        record, (obstacle,), "moving", vehicle_radius_m=0.35, autopilot="none",
        wall_time_s=0.0, total_wall_time_s=0.0,
    )
    assert summary.reached_target
    assert summary.obstacles[0].min_distance_m >= 0.5 + params.r_safe_m - 0.02
    assert len(summary.avoidance_episodes) >= 1


def test_batch_study_gives_one_episode_per_obstacle() -> None:
    # The batch flight behind the defaults (docs/guidance.md), small: 8 vehicles for 4.5 s,
    # which covers the first obstacle of every run.
    from geoavoid_mav.sim.study import run_study  # noqa: PLC0415

    result = run_study(GuidanceParams.defaults(), n=8, seed=3, t_max_s=4.5)
    assert result["episodes_max"] == 1
    assert result["episodes_mean"] > 0.3  # most first obstacles needed an avoidance
    assert result["min_clearance_m"] >= -1e-6
    assert result["v_peak_mps"] <= GuidanceParams.defaults().v_max_mps


def test_clusters_are_passed_around_not_threaded() -> None:
    # docs/guidance.md. Two vehicles at once: a pair of overlapping risk circles straddling the
    # path (a saddle between them trapped the plain method: ESCAPE/AVOID thousands of times)
    # and a wall of three overlapping ones across it.
    params = GuidanceParams.defaults()
    reference = ReferencePath.from_waypoints([(0.0, 0.0), (11.0, 0.0)], [0.0, 0.0])
    ox = np.array([[5.0, 5.0, 5.0], [5.0, 5.0, 5.0]])
    oy = np.array([[1.0, -1.0, 0.0], [0.0, 1.5, -1.5]])
    radius = np.array([[0.6, 0.6, 0.6], [0.7, 0.7, 0.7]])
    valid = np.array([[True, True, False], [True, True, True]])
    obstacles = Obstacles(ox, oy, radius, valid)
    n = 2
    x, y, psi, vx, vy = (np.zeros(n) for _ in range(5))
    state = GuidanceState.initial(n)
    least = np.full((n, 3), np.inf)
    escapes = np.zeros(n, dtype=int)
    dt = 1e-3
    for _ in range(20000):
        state, cmd, _ = guidance_step(
            state, VehicleState(x, y, psi, vx, vy), obstacles, reference,
            np.array(reference.end_xy_m), params, dt,
        )
        escapes += cmd.mode == Mode.ESCAPE
        unicycle = cmd.mode <= Mode.AVOID
        xu, yu, pu = unicycle_step(x, y, psi, cmd.speed_mps, cmd.omega_rad_s, dt)
        vx = np.where(unicycle, cmd.speed_mps * np.cos(psi), cmd.vx_mps)
        vy = np.where(unicycle, cmd.speed_mps * np.sin(psi), cmd.vy_mps)
        x = np.where(unicycle, xu, x + cmd.vx_mps * dt)
        y = np.where(unicycle, yu, y + cmd.vy_mps * dt)
        psi = np.where(unicycle, pu, psi + cmd.omega_rad_s * dt)
        least = np.minimum(least, np.hypot(ox - x[:, None], oy - y[:, None]))
        if np.all(state.mode == Mode.ARRIVED):
            break
    assert np.all(state.mode == Mode.ARRIVED)
    clearance = np.where(valid, least - (radius + params.r_safe_m), np.inf)
    assert clearance.min() >= -1e-3
    assert state.episodes.max() <= 2
    assert escapes.max() < 500  # at most a brief step out of a freshly merged circle
