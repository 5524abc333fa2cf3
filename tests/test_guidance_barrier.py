"""The safety layer (the answer to re-entry): the bound of laws.barrier_approach_limit, that
every command respects it, and closed-loop flights through a first-order velocity lag (the
autopilot's, led by the service's omega tau) that never sag into a risk circle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geoavoid_mav.guidance import (
    GuidanceParams,
    GuidanceState,
    Mode,
    Obstacles,
    VehicleState,
    guidance_step,
    laws,
)
from geoavoid_mav.guidance.strategy import guidance_step_batch
from geoavoid_mav.path import ReferencePath

DT_S = 0.02
LAG_S = 0.3
LINE = ReferencePath.from_waypoints([(0.0, 0.0), (20.0, 0.0)], [0.0, 0.0])
T = np.array([20.0, 0.0])


def test_barrier_limit_numbers() -> None:
    rate, lag = 2.0, 0.3
    # At rest 0.5 m out: approach at up to rate h.
    cap = laws.barrier_approach_limit(0.0, 0.0, 2.0, 0.0, 2.0, 1.5, rate, lag,
                                      ops=laws.SCALAR_OPS)
    assert cap == pytest.approx(1.0)
    # Closing at 1 m/s: the lag will still close tau c = 0.3 m, h2 = 0.2 m.
    cap = laws.barrier_approach_limit(1.0, 0.0, 2.0, 0.0, 2.0, 1.5, rate, lag,
                                      ops=laws.SCALAR_OPS)
    assert cap == pytest.approx(0.4)
    # Riding the circle (h = 0) at 2 m/s tangentially: the centripetal credit tau v^2 / D,
    # exactly the inward lead v sin(omega tau) ~ v (v / D) tau of turning with the circle.
    cap = laws.barrier_approach_limit(0.0, 2.0, 1.5, 0.0, 1.5, 1.5, rate, lag,
                                      ops=laws.SCALAR_OPS)
    assert cap == pytest.approx(0.3 * 4.0 / 1.5)
    # Moving away at 1 m/s: the lag keeps opening for a while, more approach allowed.
    arr = laws.barrier_approach_limit(np.array([-1.0]), np.array([0.0]), np.array([2.0]),
                                      np.array([0.0]), np.array([2.0]), np.array([1.5]),
                                      rate, lag)
    assert arr[0] == pytest.approx(2.0 * (0.5 + 0.3))


def _random_cases(rng: np.random.Generator, n: int, m: int):
    """N vehicles near the line with M obstacles within 2 m of them, random headings."""
    x = rng.uniform(2.0, 16.0, n)
    y = rng.uniform(-1.5, 1.5, n)
    psi = rng.uniform(-math.pi, math.pi, n)
    speed = rng.uniform(0.0, 3.5, n)
    vel_dir = psi + rng.normal(0.0, 0.3, n)
    vehicle = VehicleState.of(x, y, psi, speed * np.cos(vel_dir), speed * np.sin(vel_dir))
    bearing = rng.uniform(-math.pi, math.pi, (n, m))
    radius = rng.uniform(0.3, 1.5, (n, m))
    dist = radius + 0.55 + rng.uniform(0.0, 2.0, (n, m))
    obstacles = Obstacles.of(x[:, None] + dist * np.cos(bearing),
                             y[:, None] + dist * np.sin(bearing), radius)
    state = GuidanceState.initial(n)
    state = GuidanceState(state.mode, state.side, state.governing, x.copy(), state.episodes,
                          state.stop, state.best_to_go_m, state.stalled_s)
    return state, vehicle, obstacles


def _worst_excess(params: GuidanceParams, vehicle, obstacles, cmd) -> np.ndarray:
    """Per vehicle, the most the service's velocity command closes on an outside risk circle
    beyond the layer's bound (<= 0: the bound holds everywhere). Where the bound is negative
    (h2 < 0: the lag will carry the vehicle in whatever it commands) a speed cut can only stop
    the closing, so the bound there is 0."""
    uni = cmd.mode <= Mode.AVOID
    direction = vehicle.psi_rad + cmd.omega_rad_s * params.barrier_lag_s
    cvx = np.where(uni, cmd.speed_mps * np.cos(direction), cmd.vx_mps)
    cvy = np.where(uni, cmd.speed_mps * np.sin(direction), cmd.vy_mps)
    dx = obstacles.x_m - vehicle.x_m[:, None]
    dy = obstacles.y_m - vehicle.y_m[:, None]
    d = np.hypot(dx, dy)
    r = laws.risk_radius(obstacles.radius_m, params.r_mc_m, params.r_safe_margin_m)
    closing = (cvx[:, None] * dx + cvy[:, None] * dy) / d
    cap = laws.barrier_approach_limit(vehicle.vx_mps[:, None], vehicle.vy_mps[:, None], dx, dy,
                                      d, r, 2.0, params.barrier_lag_s)
    return np.where(d > r, closing - np.maximum(cap, 0.0), -np.inf).max(axis=1)


def test_every_command_respects_the_bound_and_without_the_layer_many_do_not() -> None:
    rng = np.random.default_rng(7)
    state, vehicle, obstacles = _random_cases(rng, 2000, 3)
    on = GuidanceParams.defaults(barrier_rate_per_s=2.0)
    off = on.replace(barrier_rate_per_s=0.0)
    _, cmd_on, _ = guidance_step_batch(state, vehicle, obstacles, LINE, T, on, DT_S)
    _, cmd_off, _ = guidance_step_batch(state, vehicle, obstacles, LINE, T, off, DT_S)
    excess_on = _worst_excess(on, vehicle, obstacles, cmd_on)
    excess_off = _worst_excess(on, vehicle, obstacles, cmd_off)
    assert excess_on.max() <= 1e-9
    assert (excess_off > 0.05).sum() > 200  # the laws alone break it often
    # The layer only ever slows or turns: never faster than the laws, never reversed.
    speed_on = np.hypot(cmd_on.vx_mps, cmd_on.vy_mps)
    speed_off = np.hypot(cmd_off.vx_mps, cmd_off.vy_mps)
    assert np.all(speed_on <= speed_off + 1e-12)
    assert np.all(cmd_on.speed_mps >= 0.0)
    assert np.all(np.abs(cmd_on.omega_rad_s) <= on.omega_max_rad_s + 1e-12)
    # Most commands are untouched (the layer is not a brake everywhere).
    same = (np.abs(cmd_on.speed_mps - cmd_off.speed_mps) < 1e-12) & (
        np.abs(cmd_on.omega_rad_s - cmd_off.omega_rad_s) < 1e-12)
    assert same.mean() > 0.5


def _fly_lagged(params: GuidanceParams, v0: float, oy: float, r_ob: float, delay_ticks: int,
                t_max_s: float = 25.0) -> tuple[float, Mode, float]:
    """One vehicle along LINE past an obstacle at (9, oy) behind a first-order velocity lag
    (tau = LAG_S) and a transport delay of delay_ticks guidance periods (what the service's
    lead of omega tau does not cover: the real loop is not exactly first order), the command
    led by omega tau as the service does. Returns the least clearance to the risk circle, the
    final mode and the distance to T."""
    x, y = 0.0, 0.0
    vx, vy = v0, 0.0
    psi_cmd = 0.0
    state = GuidanceState.initial(1)
    obstacles = Obstacles.of([9.0], [oy], [r_ob])
    r = r_ob + params.r_safe_m
    least = math.inf
    mode = Mode.TRACK
    queue = [(0.0, 0.0)] * delay_ticks
    sub = 10
    for _ in range(round(t_max_s / DT_S)):
        speed = math.hypot(vx, vy)
        psi = math.atan2(vy, vx) if speed >= 0.5 else psi_cmd
        state, cmd, _ = guidance_step(state, VehicleState.of(x, y, psi, vx, vy), obstacles,
                                      LINE, T, params, DT_S)
        mode = Mode(int(cmd.mode[0]))
        if mode in (Mode.ARRIVED, Mode.BLOCKED):
            break
        omega = float(cmd.omega_rad_s[0])
        if mode <= Mode.AVOID:
            direction = psi + omega * LAG_S
            command = (float(cmd.speed_mps[0]) * math.cos(direction),
                       float(cmd.speed_mps[0]) * math.sin(direction))
        else:
            command = (float(cmd.vx_mps[0]), float(cmd.vy_mps[0]))
        psi_cmd = psi + omega * DT_S
        queue.append(command)
        cvx, cvy = queue.pop(0)
        h = DT_S / sub
        for _ in range(sub):
            vx += (cvx - vx) * h / LAG_S
            vy += (cvy - vy) * h / LAG_S
            x += vx * h
            y += vy * h
            least = min(least, math.hypot(x - 9.0, y - oy) - r)
    return least, mode, math.hypot(T[0] - x, T[1] - y)


def test_lagged_flights_past_an_obstacle_never_sag_into_its_circle_and_arrive() -> None:
    on = GuidanceParams.defaults()
    off = on.replace(barrier_rate_per_s=0.0)
    worst_off = math.inf
    for case in range(8):
        rng = np.random.default_rng(100 + case)
        oy = float(rng.uniform(-0.6, 0.6))
        r_ob = float(rng.uniform(0.4, 1.4))
        v0 = float(rng.uniform(1.0, 3.0))
        for delay_ticks in (0, 5):
            least_on, mode_on, to_t_on = _fly_lagged(on, v0, oy, r_ob, delay_ticks)
            least_off, _, _ = _fly_lagged(off, v0, oy, r_ob, delay_ticks)
            # With the layer the vehicle stays out of the risk circle (measured: >= +0.02 m)
            # and arrives.
            assert least_on >= 0.0, (case, delay_ticks, least_on)
            assert mode_on is Mode.ARRIVED, (case, delay_ticks)
            assert to_t_on < 0.05
            if delay_ticks == 0:
                # The lead makes the lagged track the unicycle: the laws alone ride R exactly.
                assert least_off >= -1e-3
            worst_off = min(worst_off, least_off)
    # 100 ms of delay (what the lead does not cover): the laws alone sag into the circle
    # (measured -0.032 m).
    assert worst_off < -0.02


def test_the_scalar_path_applies_the_same_layer() -> None:
    rng = np.random.default_rng(8)
    state, vehicle, obstacles = _random_cases(rng, 400, 3)
    params = GuidanceParams.defaults()
    _, batch, _ = guidance_step_batch(state, vehicle, obstacles, LINE, T, params, DT_S)
    _, off, _ = guidance_step_batch(state, vehicle, obstacles, LINE, T,
                                    params.replace(barrier_rate_per_s=0.0), DT_S)
    cut = 0
    for i in range(400):
        row = [type(part)(*(getattr(part, f)[i:i + 1] for f in part.__dataclass_fields__))
               for part in (state, vehicle, obstacles)]
        _, one, _ = guidance_step(*row, LINE, T, params, DT_S)  # N = 1: the scalar path
        for name in ("vx_mps", "vy_mps", "speed_mps", "omega_rad_s"):
            assert abs(getattr(one, name)[0] - getattr(batch, name)[i]) <= 1e-9, (i, name)
        cut += abs(batch.speed_mps[i] - off.speed_mps[i]) > 1e-9 or abs(
            batch.omega_rad_s[i] - off.omega_rad_s[i]) > 1e-9
    assert cut > 40  # the layer acted on many of them
