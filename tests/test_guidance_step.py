"""The movement strategy step: modes, saturation, NaN safety and batch == single calls."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.guidance import (
    GuidanceParams,
    GuidanceState,
    Mode,
    Obstacles,
    Side,
    StopReason,
    VehicleState,
    guidance_step,
)
from geoavoid_mav.path import ReferencePath

DT = 1e-3
LINE = ReferencePath.from_waypoints([(0.0, 0.0), (20.0, 0.0)], [0.0, 0.0])
T = (20.0, 0.0)


def step(
    vehicle: VehicleState,
    obstacles: Obstacles,
    params: GuidanceParams | None = None,
    state: GuidanceState | None = None,
    target: tuple[float, float] = T,
):
    n = vehicle.x_m.shape[0]
    return guidance_step(
        GuidanceState.initial(n) if state is None else state,
        vehicle,
        obstacles,
        LINE,
        np.asarray(target),
        GuidanceParams.paper() if params is None else params,
        DT,
    )


def assert_saturated_and_finite(cmd, params: GuidanceParams) -> None:
    for values in (cmd.vx_mps, cmd.vy_mps, cmd.speed_mps, cmd.omega_rad_s):
        assert np.all(np.isfinite(values))
    assert np.all(np.hypot(cmd.vx_mps, cmd.vy_mps) <= params.v_max_mps + 1e-12)
    assert np.all(np.abs(cmd.omega_rad_s) <= params.omega_max_rad_s + 1e-12)


def test_track_on_the_path_flies_the_reference() -> None:
    _, cmd, diag = step(VehicleState.of(0.0, 0.0, 0.0), Obstacles.none())
    assert cmd.mode[0] == Mode.TRACK
    assert cmd.vx_mps[0] == pytest.approx(2.0)  # v_r cos 0 + k1 * 0
    assert cmd.vy_mps[0] == pytest.approx(0.0)
    assert cmd.omega_rad_s[0] == pytest.approx(0.0)
    assert not diag.obstacle_valid[0]


def test_obstacle_in_cone_within_d_active_starts_an_episode_on_the_side_of_alpha() -> None:
    # Obstacle at (2.5, 1) ahead-left of a vehicle heading east: alpha = -0.3805 -> RIGHT.
    state, cmd, diag = step(VehicleState.of(0.0, 0.0, 0.0), Obstacles.of([2.5], [1.0], [1.0]))
    assert cmd.mode[0] == Mode.AVOID
    assert state.side[0] == Side.RIGHT
    assert state.episodes[0] == 1
    assert diag.avoid_law[0]
    assert cmd.omega_rad_s[0] == pytest.approx(-0.744815, abs=1e-5)  # Eq. (30) by hand
    assert diag.beta_rad[0] == pytest.approx(-0.525190, abs=1e-6)  # beta- of the latched side
    # Mirror image: alpha >= 0 -> LEFT, same magnitude.
    state, cmd, _ = step(VehicleState.of(0.0, 0.0, 0.0), Obstacles.of([2.5], [-1.0], [1.0]))
    assert state.side[0] == Side.LEFT
    assert cmd.omega_rad_s[0] == pytest.approx(0.744815, abs=1e-5)


def test_beyond_d_active_or_outside_cone_tracks() -> None:
    _, cmd, _ = step(VehicleState.of(0.0, 0.0, 0.0), Obstacles.of([3.5], [1.0], [1.0]))
    assert cmd.mode[0] == Mode.TRACK  # D = 3.64 > D_active
    _, cmd, _ = step(VehicleState.of(0.0, 0.0, 0.0), Obstacles.of([1.0], [2.5], [1.0]))
    assert cmd.mode[0] == Mode.TRACK  # alpha = -1.19 outside beta = 0.50


def test_side_is_latched_and_episode_continues_until_completion() -> None:
    params = GuidanceParams.paper()
    obstacles = Obstacles.of([2.5], [1.0], [1.0])
    state, _, _ = step(VehicleState.of(0.0, 0.0, 0.0), obstacles, params)
    # Heading turned so alpha > 0 now (the cone would say LEFT): the side stays RIGHT and no
    # new episode starts while the obstacle is ahead.
    state, cmd, _ = step(VehicleState.of(0.0, 0.0, 0.6), obstacles, params, state)
    assert cmd.mode[0] == Mode.AVOID
    assert state.side[0] == Side.RIGHT
    assert state.episodes[0] == 1
    # Obstacle abeam (alpha = pi/2 + 0.2 < pi/2 + 0.3 hysteresis): still the same episode.
    vehicle = VehicleState.of(2.5 + 2.0 * math.sin(0.2), 1.0 - 2.0 * math.cos(0.2), 0.0)
    state, cmd, _ = step(vehicle, obstacles, params, state)
    assert cmd.mode[0] == Mode.AVOID
    assert state.episodes[0] == 1
    # Obstacle well behind (alpha = pi/2 + 0.4): Definition 5 with hysteresis ends it.
    vehicle = VehicleState.of(2.5 + 2.0 * math.sin(0.4), 1.0 - 2.0 * math.cos(0.4), 0.0)
    state, cmd, _ = step(vehicle, obstacles, params, state)
    assert cmd.mode[0] == Mode.TRACK
    assert state.governing[0] == -1


def test_most_threatening_active_obstacle_governs_and_starts_a_new_episode() -> None:
    vehicle = VehicleState.of(0.0, 0.0, 0.0)
    # Two small obstacles (R = 0.3 + 0.35), both in the cone and within D_active, their risk
    # circles 0.16 m apart (no merge with the paper's zero gap); the second is nearer.
    obstacles = Obstacles.of([2.8, 1.4], [0.3, -0.1], [0.3, 0.3])
    state, _, diag = step(vehicle, obstacles)
    assert state.governing[0] == 1
    assert state.side[0] == Side.LEFT  # alpha = +0.0713 for (1.4, -0.1)
    assert diag.d_m[0] == pytest.approx(math.hypot(1.4, 0.1))
    assert diag.r_m[0] == pytest.approx(0.65)
    # Governing obstacle 0 in an ongoing episode: obstacle 1 is more threatening -> switch.
    prior = dataclasses.replace(
        state,
        governing=np.array([0]),
        side=np.array([Side.RIGHT], dtype=np.int8),
        mode=np.array([Mode.AVOID], dtype=np.int8),
    )
    state, _, _ = step(vehicle, obstacles, state=prior)
    assert state.governing[0] == 1
    assert state.episodes[0] == 2
    assert state.side[0] == Side.LEFT


def test_overlapping_obstacles_are_one_cluster_and_one_episode() -> None:
    vehicle = VehicleState.of(0.0, 0.0, 0.0)
    # Risk circles of R = 1.35 with centres 1.21 m apart: one cluster, enclosed by the circle
    # of radius (1.2083 + 2.7) / 2 = 1.9541 m centred between them.
    obstacles = Obstacles.of([2.8, 2.3], [0.5, -0.6], [1.0, 1.0])
    state, _, diag = step(vehicle, obstacles)
    assert state.governing[0] == 1  # least clearance
    assert diag.r_m[0] == pytest.approx((math.hypot(0.5, 1.1) + 2.7) / 2)
    # The side comes from the cluster's centre (2.55, -0.05): alpha = +0.0196 -> LEFT.
    assert state.side[0] == Side.LEFT
    assert state.episodes[0] == 1
    prior = dataclasses.replace(
        state,
        governing=np.array([0]),
        side=np.array([Side.RIGHT], dtype=np.int8),
        mode=np.array([Mode.AVOID], dtype=np.int8),
    )
    state, _, _ = step(vehicle, obstacles, state=prior)
    assert state.governing[0] == 0  # obstacle 1 belongs to the episode's cluster
    assert state.episodes[0] == 1  # so no new episode
    assert state.side[0] == Side.RIGHT  # and the latched side stays


def test_inside_the_risk_circle_escapes_straight_away() -> None:
    params = GuidanceParams.paper()
    # Vehicle 1.0 m from the centre of a circle of R = 1.35, heading at it.
    _, cmd, _ = step(VehicleState.of(0.0, 0.0, 0.0), Obstacles.of([0.6], [0.8], [1.0]), params)
    assert cmd.mode[0] == Mode.ESCAPE
    speed = math.hypot(cmd.vx_mps[0], cmd.vy_mps[0])
    assert speed == pytest.approx(params.escape_speed_mps)
    np.testing.assert_allclose([cmd.vx_mps[0] / speed, cmd.vy_mps[0] / speed], [-0.6, -0.8])
    # Exactly at the centre: no division, back out along the reverse heading.
    _, cmd, _ = step(VehicleState.of(0.0, 0.0, 0.0), Obstacles.of([0.0], [0.0], [1.0]), params)
    assert cmd.mode[0] == Mode.ESCAPE
    assert cmd.vx_mps[0] == pytest.approx(-params.escape_speed_mps)
    assert_saturated_and_finite(cmd, params)
    # On the circle itself (||D_t|| = R) counts as inside.
    _, cmd, _ = step(VehicleState.of(0.0, 0.0, 0.0), Obstacles.of([1.35], [0.0], [1.0]), params)
    assert cmd.mode[0] == Mode.ESCAPE


@pytest.mark.parametrize("gap_m", [1e-12, 1e-9, 1e-6, 1e-4])
def test_tangent_point_gives_a_finite_saturated_omega(gap_m: float) -> None:
    params = GuidanceParams.paper()
    # Just outside the circle, heading 0.1 rad inside the tangent: the largest omega there is.
    d = 1.35 + gap_m
    beta = math.asin(1.35 / d)
    psi = beta - 0.1
    _, cmd, diag = step(VehicleState.of(0.0, 0.0, psi), Obstacles.of([d], [0.0], [1.0]), params)
    assert cmd.mode[0] == Mode.AVOID
    assert abs(cmd.omega_rad_s[0]) == pytest.approx(params.omega_max_rad_s)
    assert diag.saturated[0]
    assert_saturated_and_finite(cmd, params)


def test_final_approach_is_a_saturated_p_controller_and_stops_at_t() -> None:
    params = GuidanceParams.paper()
    state = dataclasses.replace(GuidanceState.initial(1), s_m=np.array([LINE.length_m]))
    _, cmd, _ = step(VehicleState.of(18.5, 0.3, 0.0), Obstacles.none(), params, state)
    assert cmd.mode[0] == Mode.APPROACH
    np.testing.assert_allclose([cmd.vx_mps[0], cmd.vy_mps[0]], [1.5, -0.3])  # K_pos (T - M)
    fast = params.replace(k_pos_per_s=10.0)
    _, cmd, _ = step(VehicleState.of(18.5, 0.3, 0.0), Obstacles.none(), fast, state)
    # Saturated at v_r (not v_max: a long final approach must not outrun the path's speed).
    assert math.hypot(cmd.vx_mps[0], cmd.vy_mps[0]) == pytest.approx(fast.v_ref_mps)
    next_state, cmd, _ = step(VehicleState.of(19.99, 0.0, 0.0), Obstacles.none(), params, state)
    assert cmd.mode[0] == Mode.ARRIVED
    assert next_state.stop[0] == StopReason.ARRIVED
    assert cmd.vx_mps[0] == 0.0
    assert cmd.omega_rad_s[0] == 0.0
    # ARRIVED is latched even if the vehicle drifts.
    _, cmd, _ = step(VehicleState.of(19.5, 0.0, 0.0), Obstacles.none(), params, next_state)
    assert cmd.mode[0] == Mode.ARRIVED


def test_no_final_approach_while_the_segment_to_t_crosses_a_risk_circle() -> None:
    state = dataclasses.replace(GuidanceState.initial(1), s_m=np.array([LINE.length_m]))
    # A small obstacle (R = 0.1 + 0.35) between M(18.5, 0) and T(20, 0), off the cone.
    obstacles = Obstacles.of([19.2], [0.2], [0.1])
    _, cmd, _ = step(VehicleState.of(18.5, 0.0, math.pi / 2), obstacles, state=state)
    assert cmd.mode[0] != Mode.APPROACH
    _, cmd, _ = step(VehicleState.of(18.5, 0.0, math.pi / 2), Obstacles.none(), state=state)
    assert cmd.mode[0] == Mode.APPROACH


def test_target_inside_an_obstacle_blocks_within_d_active() -> None:
    obstacles = Obstacles.of([20.0], [0.5], [1.0])  # T(20, 0) lies inside R = 1.35
    _, cmd, _ = step(VehicleState.of(14.0, 0.0, 0.0), obstacles)
    assert cmd.mode[0] == Mode.TRACK  # D = 6.02 > D_detect: not sensed yet
    state, cmd, _ = step(VehicleState.of(17.2, 0.0, 0.0), obstacles)
    assert cmd.mode[0] == Mode.BLOCKED  # D = 2.84 <= D_active
    assert state.stop[0] == StopReason.TARGET_BLOCKED
    assert cmd.vx_mps[0] == 0.0
    assert cmd.vy_mps[0] == 0.0
    assert cmd.omega_rad_s[0] == 0.0
    _, cmd, _ = step(VehicleState.of(10.0, 0.0, 0.0), Obstacles.none(), state=state)
    assert cmd.mode[0] == Mode.BLOCKED  # latched


def test_reference_lead_is_bounded_with_a_floor_and_infinite_lead_is_the_paper() -> None:
    # A vehicle that does not move: the paper's reference runs away at v_r; the default one
    # stops growing the lead at full speed once it reaches lead_max and then creeps at
    # lead_min_rate * v_r.
    vehicle = VehicleState.of(0.0, 0.0, 0.0)
    for params, expected in ((GuidanceParams.paper(), 4.0), (GuidanceParams.defaults(), None)):
        state = GuidanceState.initial(1)
        for _ in range(2000):
            state, _, diag = step(vehicle, Obstacles.none(), params, state)
        if expected is not None:
            assert state.s_m[0] == pytest.approx(expected, abs=1e-9)
        else:
            # Full speed up to lead_max - lead_ramp = 1.5 m (0.75 s), ramp, then 0.5 m/s.
            assert 1.9 < state.s_m[0] < 2.0 + 0.5 * 1.25
            assert diag.v_r_mps[0] == pytest.approx(0.5)


def test_nan_and_inf_inputs_never_reach_the_command() -> None:
    params = GuidanceParams.defaults()
    rng = np.random.default_rng(7)
    n, m = 400, 4
    x = rng.uniform(-2, 22, n)
    y = rng.uniform(-3, 3, n)
    psi = rng.uniform(-4, 4, n)
    bad = rng.random(n) < 0.1
    x[bad] = rng.choice([np.nan, np.inf, -np.inf], bad.sum())
    ox = rng.uniform(-2, 22, (n, m))
    oy = rng.uniform(-3, 3, (n, m))
    radius = rng.uniform(0.0, 2.0, (n, m))
    poison = rng.random((n, m)) < 0.2
    ox[poison] = np.nan
    radius[rng.random((n, m)) < 0.1] = np.inf
    radius[rng.random((n, m)) < 0.05] = -1.0
    state = GuidanceState.initial(n)
    state = dataclasses.replace(state, s_m=rng.uniform(0, LINE.length_m, n))
    vehicle = VehicleState.of(x, y, psi, rng.normal(size=n), np.full(n, np.nan))
    obstacles = Obstacles(ox, oy, radius, rng.random((n, m)) < 0.9)
    for _ in range(3):
        state, cmd, diag = step(vehicle, obstacles, params, state)
        assert_saturated_and_finite(cmd, params)
        for field in dataclasses.fields(diag):
            assert np.all(np.isfinite(getattr(diag, field.name))), field.name
        assert np.all(np.isfinite(state.s_m))
    assert np.all(state.stop[bad] == StopReason.INVALID_STATE)
    assert np.all(cmd.vx_mps[bad] == 0.0)
    assert np.all(cmd.omega_rad_s[bad] == 0.0)
    assert len(set(cmd.mode.tolist())) >= 3  # the fuzz reached several modes


def test_nan_obstacle_is_ignored() -> None:
    vehicle = VehicleState.of(0.0, 0.0, 0.0)
    with_nan = Obstacles.of([np.nan, 2.5], [1.0, 1.0], [1.0, 1.0])
    _, cmd_nan, _ = step(vehicle, with_nan)
    _, cmd_one, _ = step(vehicle, Obstacles.of([2.5], [1.0], [1.0]))
    assert cmd_nan.omega_rad_s[0] == cmd_one.omega_rad_s[0]
    assert cmd_nan.mode[0] == Mode.AVOID


def test_batch_equals_single_calls() -> None:
    params = GuidanceParams.defaults()
    full = dataclasses.replace(GuidanceState.initial(1), s_m=np.array([LINE.length_m]))
    cases = [  # (x, y, psi, obstacles (x, y, r), state)
        (0.0, 0.3, 0.1, ([2.5, 9.0], [1.0, 0.0], [1.0, 0.5]), None),  # AVOID
        (5.0, -1.0, 2.0, ([5.2, 12.0], [-0.5, 3.0], [1.0, 1.0]), None),  # ESCAPE
        (18.7, 0.4, -0.3, ([30.0, 30.0], [0.0, 1.0], [1.0, 1.0]), full),  # APPROACH
        (7.0, 2.0, -1.0, ([np.nan, 8.0], [0.0, 1.0], [1.0, 0.7]), None),  # TRACK / AVOID
        (np.nan, 0.0, 0.0, ([3.0, 4.0], [0.0, 0.0], [1.0, 1.0]), None),  # invalid
        (3.0, 0.0, 3.1, ([1.0, 6.0], [-0.2, 0.0], [0.5, 1.0]), None),  # wrap near pi
    ]
    singles = []
    states = []
    for x, y, psi, (ox, oy, r), st in cases:
        state = GuidanceState.initial(1) if st is None else st
        states.append(state)
        vehicle = VehicleState.of(x, y, psi, 1.0, 0.5)
        singles.append(step(vehicle, Obstacles.of(ox, oy, r), params, state))
    batch_state = GuidanceState(
        *(np.concatenate([getattr(s, f.name) for s in states]) for f in
          dataclasses.fields(GuidanceState))
    )
    vehicle = VehicleState.of(
        [c[0] for c in cases], [c[1] for c in cases], [c[2] for c in cases], 1.0, 0.5
    )
    obstacles = Obstacles.of(
        [c[3][0] for c in cases], [c[3][1] for c in cases], [c[3][2] for c in cases]
    )
    out = step(vehicle, obstacles, params, batch_state)
    modes = set()
    for i, single in enumerate(singles):
        for batch_part, single_part in zip(out, single, strict=True):
            for f in dataclasses.fields(single_part):
                np.testing.assert_array_equal(
                    getattr(batch_part, f.name)[i], getattr(single_part, f.name)[0],
                    err_msg=f"vehicle {i} field {f.name}",
                )
        modes.add(int(single[1].mode[0]))
    assert {Mode.AVOID, Mode.ESCAPE, Mode.APPROACH, Mode.TRACK} <= modes


def test_params_validation_names_the_field() -> None:
    with pytest.raises(ConfigError, match="k1: must be > 0"):
        GuidanceParams(k1=0.0)
    with pytest.raises(ConfigError, match="d_active_m: must be <= d_detect_m"):
        GuidanceParams(d_active_m=6.0)
    with pytest.raises(ConfigError, match="omega_max_rad_s: must not be NaN"):
        GuidanceParams(omega_max_rad_s=math.nan)
    with pytest.raises(ConfigError, match="r_safe_margin_m: must be >= 0"):
        GuidanceParams(r_safe_margin_m=-0.1)
    assert GuidanceParams.paper().r_safe_m == pytest.approx(0.35)
    assert GuidanceParams.defaults().r_safe_m == pytest.approx(0.55)


@pytest.mark.parametrize("dt_s", [0.0, -1e-3, math.nan, math.inf])
def test_bad_control_period_is_refused(dt_s: float) -> None:
    with pytest.raises(ConfigError, match="dt_s"):
        guidance_step(
            GuidanceState.initial(1), VehicleState.of(0.0, 0.0, 0.0), Obstacles.none(), LINE,
            np.asarray(T), GuidanceParams.paper(), dt_s,
        )


def test_after_the_reference_ends_the_final_approach_flies_from_any_distance_if_clear() -> None:
    """The post-detour stall: e1 = e3 = 0 with e2 = 3.1 m is an equilibrium of Eq. (8)."""
    params = GuidanceParams.defaults()
    ended = dataclasses.replace(GuidanceState.initial(1), s_m=np.array([LINE.length_m]))
    beside = VehicleState.of(20.0, -3.1, 0.0)  # 3.1 m beside T, heading along the path
    _, cmd, _ = step(beside, Obstacles.none(), params, ended)
    assert cmd.mode[0] == Mode.APPROACH
    np.testing.assert_allclose([cmd.vx_mps[0], cmd.vy_mps[0]], [0.0, 2.0])  # K (T - M), at v_r
    # A risk circle across the segment M -> T: the tracking law keeps flying (not APPROACH).
    wall = Obstacles.of([20.0], [-1.5], [0.3])
    _, cmd, _ = step(beside, wall, params, ended)
    assert cmd.mode[0] in (Mode.TRACK, Mode.AVOID)
    # Mid-path, 5 m from T, with progress: the tracking law, as before.
    _, cmd, _ = step(VehicleState.of(15.0, 0.0, 0.0), Obstacles.none(), params)
    assert cmd.mode[0] == Mode.TRACK


def test_no_progress_for_no_progress_s_stops_blocked_with_its_own_reason() -> None:
    params = GuidanceParams.defaults(no_progress_s=2.0, approach_after_s=1.0)
    # A vehicle held still in front of a wall of two merged obstacles, mid-path.
    wall = Obstacles.of([6.0, 6.0], [-0.8, 0.8], [0.6, 0.6])
    vehicle = VehicleState.of(4.4, 0.0, 0.0)
    state = dataclasses.replace(GuidanceState.initial(1), s_m=np.array([4.4]))
    stalled: list[float] = []
    stop_at = None
    for k in range(int(8.0 / DT)):
        state, cmd, _ = step(vehicle, wall, params, state)
        stalled.append(float(state.stalled_s[0]))
        if cmd.mode[0] == Mode.BLOCKED:
            stop_at = k
            break
        assert cmd.mode[0] != Mode.APPROACH  # the segment to T crosses the wall
    assert stop_at is not None
    assert state.stop[0] == StopReason.NO_PROGRESS
    assert cmd.vx_mps[0] == 0.0
    assert cmd.vy_mps[0] == 0.0
    # The reference runs on (to_go = length left + ||ref - M|| stands still as it does), so
    # the stop comes no_progress_s after the first step, not before, not long after.
    assert stalled[-1] == pytest.approx(2.0, abs=2 * DT)
    assert stop_at * DT == pytest.approx(2.0, abs=2 * DT)
    # Latched: the next step stays BLOCKED with the same reason, whatever the vehicle does.
    state, cmd, _ = step(VehicleState.of(0.0, 0.0, 0.0), Obstacles.none(), params, state)
    assert cmd.mode[0] == Mode.BLOCKED
    assert state.stop[0] == StopReason.NO_PROGRESS
    # A vehicle that keeps moving toward T is never stopped.
    moving = GuidanceState.initial(1)
    for k in range(300):
        x = 2.0 * k * DT
        moving, cmd, _ = step(VehicleState.of(x, 0.0, 0.0, 2.0, 0.0), Obstacles.none(), params,
                              moving)
        assert cmd.mode[0] != Mode.BLOCKED
    assert moving.stalled_s[0] < 0.3


def test_escape_flies_out_of_the_circle_and_never_toward_a_near_neighbour() -> None:
    params = GuidanceParams.defaults()  # R = R_ob + 0.55 m
    # Inside A (clearance -0.03 m) with B's risk circle 0.22 m away, radially beyond A.
    a, b = (0.0, 0.0), (0.6, 2.1)
    obstacles = Obstacles.of([a[0], b[0]], [a[1], b[1]], [0.45, 0.45])
    x, y = 0.2, 0.95
    _, cmd, _ = step(VehicleState.of(x, y, 0.0), obstacles, params)
    assert cmd.mode[0] == Mode.ESCAPE
    v = np.array([cmd.vx_mps[0], cmd.vy_mps[0]])
    assert np.linalg.norm(v) == pytest.approx(params.escape_speed_mps)
    out_a = np.array([x - a[0], y - a[1]]) / math.hypot(x - a[0], y - a[1])
    to_b = np.array([b[0] - x, b[1] - y]) / math.hypot(b[0] - x, b[1] - y)
    # The old rule (straight away from A) would fly at 0.99 of its speed toward B.
    assert float(out_a @ to_b) > 0.98
    assert float(v @ to_b) <= 1e-9
    assert float(v @ out_a) >= 0.0
    # Alone, A is escaped straight outward.
    _, cmd, _ = step(VehicleState.of(x, y, 0.0), Obstacles.of([a[0]], [a[1]], [0.45]), params)
    np.testing.assert_allclose([cmd.vx_mps[0], cmd.vy_mps[0]], out_a * params.escape_speed_mps)


def test_escape_lasts_until_escape_exit_m_of_clearance() -> None:
    params = GuidanceParams.defaults()
    obstacles = Obstacles.of([10.0], [3.0], [0.45])  # R = 1.0, beside the path
    escaping = dataclasses.replace(GuidanceState.initial(1),
                                   mode=np.array([Mode.ESCAPE], dtype=np.int8))
    for clearance, state, expected in (
        (0.05, escaping, True),  # still within escape_exit_m = 0.1 m: keep escaping
        (0.15, escaping, False),
        (0.05, GuidanceState.initial(1), False),  # not escaping yet: only inside R
        (-0.01, GuidanceState.initial(1), True),
    ):
        vehicle = VehicleState.of(10.0, 3.0 - 1.0 - clearance, 0.0)
        _, cmd, _ = step(vehicle, obstacles, params, state)
        assert bool(cmd.mode[0] == Mode.ESCAPE) is expected, clearance


def test_avoid_keeps_a_minimum_speed_where_eq8_gives_zero() -> None:
    # Heading north at x = 5 with the reference still at S: e1 = 0 and e3 = -pi/2, so Eq. (8)
    # gives v_m = 0; an obstacle dead ahead puts the vehicle in AVOID.
    state = GuidanceState.initial(1)
    vehicle = VehicleState.of(5.0, 0.0, math.pi / 2)
    obstacles = Obstacles.of([5.0], [2.5], [0.3])
    _, cmd, _ = step(vehicle, obstacles, GuidanceParams.paper(), state)
    assert cmd.mode[0] == Mode.AVOID
    assert cmd.speed_mps[0] == 0.0  # the paper's law: standing (a deadlock in flight)
    params = GuidanceParams.defaults()
    _, cmd, _ = step(vehicle, obstacles, params, state)
    assert cmd.mode[0] == Mode.AVOID
    assert cmd.speed_mps[0] == pytest.approx(params.avoid_min_speed_mps)
    assert math.hypot(cmd.vx_mps[0], cmd.vy_mps[0]) == pytest.approx(0.5)


def test_a_large_obstacle_activates_avoidance_d_active_clear_m_out_from_its_risk_circle() -> None:
    params = GuidanceParams.defaults()  # R = R_ob + 0.55 m, D_active = 3 m
    ahead = VehicleState.of(5.0, 0.0, 0.0)
    big = Obstacles.of([8.3], [0.2], [1.5])  # R = 2.05 m: 3.3 m away, clearance 1.25 m
    small = Obstacles.of([8.3], [0.2], [0.3])  # R = 0.85 m: clearance 2.45 m
    _, cmd, _ = step(ahead, big, params)
    assert cmd.mode[0] == Mode.AVOID  # max(3, 2.05 + 1.5) = 3.55 m >= 3.3 m
    _, cmd, _ = step(ahead, small, params)
    assert cmd.mode[0] == Mode.TRACK  # max(3, 0.85 + 1.5) = 3 m < 3.3 m
    _, cmd, _ = step(ahead, big, params.replace(d_active_clear_m=0.0))
    assert cmd.mode[0] == Mode.TRACK  # the paper's D_active alone
    _, cmd, _ = step(VehicleState.of(5.0, 0.0, 0.0), Obstacles.of([8.6], [0.2], [1.5]), params)
    assert cmd.mode[0] == Mode.TRACK  # 3.6 m > 3.55 m
