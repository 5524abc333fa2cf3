"""The scalar N = 1 path of guidance_step against the vectorised batch path: the same numbers.

Thousands of random geometries (inside / at / outside the cone, at the tangent, inside the risk
circle, target blocked, clusters, NaN inputs, final approach, arrival, every carried mode), one
step each, and whole flights of the paper's two examples flown both ways.
"""

from __future__ import annotations

import dataclasses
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
from geoavoid_mav.guidance.scalar import step_one
from geoavoid_mav.guidance.strategy import guidance_step_batch
from geoavoid_mav.path import ReferencePath
from geoavoid_mav.sim import kinematic
from geoavoid_mav.sim.batch import BatchReference
from geoavoid_mav.sim.run import example_files, scenario_from_files

DT_S = 0.02
PATH = ReferencePath.from_waypoints([(0.0, 0.0), (10.0, 0.0), (14.0, 6.0)], [0.0, 1.5, 0.0])
TARGET = np.array(PATH.end_xy_m)
PARAMS = (
    GuidanceParams.defaults(),
    GuidanceParams.paper(),
    GuidanceParams.defaults(merge_gap_m=1.0, avoid_exit_angle_rad=math.inf),
)


def _row(results: tuple[object, ...], i: int) -> dict[str, object]:
    """Every field of (state, command, diagnostics), row i, by name."""
    out: dict[str, object] = {}
    for part in results:
        for f in dataclasses.fields(part):  # type: ignore[arg-type]
            out[f"{type(part).__name__}.{f.name}"] = getattr(part, f.name)[i]
    return out


def _assert_same(a: dict[str, object], b: dict[str, object], where: str) -> None:
    assert a.keys() == b.keys()
    for name, va in a.items():
        vb = b[name]
        if name == "GuidanceState.best_to_go_m" and math.isinf(va):
            assert va == vb, f"{where}: {name} {va!r} != {vb!r}"  # no step taken yet
        elif isinstance(va, np.floating):
            assert math.isfinite(va), f"{where}: {name} not finite"
            assert abs(float(va) - float(vb)) <= 1e-9, f"{where}: {name} {va!r} != {vb!r}"
        else:
            assert va == vb, f"{where}: {name} {va!r} != {vb!r}"


def _case(rng: np.random.Generator, m: int) -> tuple[GuidanceState, VehicleState, Obstacles]:
    """One random geometry with M obstacles (one vehicle)."""
    s = float(rng.choice([rng.uniform(0.0, PATH.length_m), PATH.length_m,
                          PATH.length_m - rng.uniform(0.0, 2.0)]))
    ref = PATH.sample(s)
    if rng.random() < 0.25:  # near the target: final approach, arrival, blocked target
        x, y = TARGET + rng.normal(0.0, 1.0, 2) * rng.choice([0.005, 0.5, 1.5])
    else:
        x, y = np.array([ref.x_m, ref.y_m]) + rng.normal(0.0, 1.0, 2)
    psi = float(rng.uniform(-math.pi, math.pi))
    speed = rng.uniform(0.0, 3.0)
    vx, vy = speed * math.cos(psi), speed * math.sin(psi)
    ox = np.empty(m)
    oy = np.empty(m)
    r = rng.uniform(0.1, 1.2, m)
    valid = rng.random(m) > 0.05
    for j in range(m):
        kind = rng.integers(7)
        d = rng.uniform(0.3, 6.0)
        risk = r[j] + 0.55
        if kind == 0:  # on the cone's edge (tangent direction), or just either side of it
            d = rng.uniform(risk + 0.05, 4.0)
            bearing = psi + rng.choice([-1.0, 1.0]) * (math.asin(risk / d) + rng.choice(
                [0.0, 1e-6, -1e-6, 0.05]))
        elif kind == 1:  # inside the risk circle (or at its centre)
            d = rng.uniform(0.0, risk) * rng.choice([0.0, 1.0, 1.0])
            bearing = rng.uniform(-math.pi, math.pi)
        elif kind == 2:  # dead ahead
            bearing = psi + rng.normal(0.0, 0.05)
        elif kind == 3 and j > 0:  # a cluster: close to the previous one
            bearing = rng.uniform(-math.pi, math.pi)
            gap = rng.uniform(0.0, 1.5)
            ox[j] = ox[j - 1] + (r[j - 1] + r[j] + 1.1 + gap) * math.cos(bearing)
            oy[j] = oy[j - 1] + (r[j - 1] + r[j] + 1.1 + gap) * math.sin(bearing)
            continue
        elif kind == 4:  # on the target
            ox[j], oy[j] = TARGET + rng.normal(0.0, 0.3, 2)
            continue
        else:
            bearing = rng.uniform(-math.pi, math.pi)
        ox[j] = x + d * math.cos(bearing)
        oy[j] = y + d * math.sin(bearing)
    if m and rng.random() < 0.05:
        ox[rng.integers(m)] = math.nan
    if m and rng.random() < 0.03:
        r[rng.integers(m)] = -0.5
    state_vals = {
        "mode": int(rng.choice(list(Mode))),
        "side": int(rng.choice([-1, 0, 1])),
        "governing": int(rng.integers(-1, m)) if m else -1,
        "episodes": int(rng.integers(0, 4)),
        "stop": int(rng.integers(0, 4)),
    }
    if rng.random() < 0.5:  # mostly a fresh flight state, as flights have
        state_vals.update(mode=int(Mode.TRACK), side=0, governing=-1, stop=0)
    sub = np.random.default_rng(int(s * 1e6))
    state = GuidanceState(
        mode=np.array([state_vals["mode"]], dtype=np.int8),
        side=np.array([state_vals["side"]], dtype=np.int8),
        governing=np.array([state_vals["governing"]], dtype=np.int64),
        s_m=np.array([s]),
        episodes=np.array([state_vals["episodes"]], dtype=np.int64),
        stop=np.array([state_vals["stop"]], dtype=np.int8),
        # A fresh flight, a progressing one, or one close to the approach / no-progress limits
        # (from their own stream, so the geometries above stay the ones they were).
        best_to_go_m=np.array([float(sub.choice([math.inf, sub.uniform(0.0, 30.0)]))]),
        stalled_s=np.array([float(sub.choice([0.0, sub.uniform(0.0, 20.0), 2.995, 14.995]))]),
    )
    if rng.random() < 0.04:
        x = math.nan
    if rng.random() < 0.02:
        psi = math.inf
    if rng.random() < 0.03:
        vx = math.nan
    vehicle = VehicleState.of(x, y, psi, vx, vy)
    return state, vehicle, Obstacles.of(ox[None, :], oy[None, :], r[None, :], valid[None, :])


def _stack(parts: list[object]) -> object:
    """Rows of N = 1 dataclasses stacked into one N-row dataclass."""
    cls = type(parts[0])
    return cls(*(np.concatenate([getattr(p, f.name) for p in parts])
                 for f in dataclasses.fields(cls)))  # type: ignore[arg-type]


@pytest.mark.parametrize("m", [0, 1, 2, 4, 10])
def test_scalar_and_batch_paths_agree_on_random_geometries(m: int) -> None:
    rng = np.random.default_rng(100 + m)
    n = 300
    modes_seen: set[int] = set()
    for params in PARAMS:
        cases = [_case(rng, m) for _ in range(n)]
        scalar = [step_one(*c, PATH, TARGET, params, DT_S) for c in cases]
        # The batch path, once per case at N = 1 and once for all cases as one N-row call.
        single = [guidance_step_batch(*c, PATH, TARGET, params, DT_S) for c in cases]
        states, vehicles, obstacles = (_stack([c[k] for c in cases]) for k in range(3))
        batch = guidance_step_batch(states, vehicles, obstacles, PATH, TARGET, params, DT_S)
        for i in range(n):
            a = _row(scalar[i], 0)
            _assert_same(a, _row(single[i], 0), f"case {i} N=1")
            _assert_same(a, _row(batch, i), f"case {i} N={n}")
            modes_seen.add(int(scalar[i][1].mode[0]))
        # guidance_step at N = 1 is the scalar path.
        for c, s in zip(cases[:20], scalar[:20], strict=True):
            _assert_same(_row(guidance_step(*c, PATH, TARGET, params, DT_S), 0), _row(s, 0), "")
    # The random geometries reach every mode the strategy can give (a test that would catch
    # a generator that stopped covering them).
    expected = {int(mo) for mo in Mode} if m else {int(mo) for mo in Mode} - {int(Mode.AVOID),
                                                                              int(Mode.ESCAPE)}
    assert modes_seen >= expected - ({int(Mode.BLOCKED)} if m == 0 else set())


def _fly(example: int, params: GuidanceParams) -> kinematic.FlightRecord:
    mission_path, world_path = example_files(example)
    scenario = scenario_from_files(load_mission(mission_path), load_world(world_path), params)
    return kinematic.fly_kinematic(scenario, dt_s=0.01)


@pytest.mark.parametrize("example", [1, 2])
def test_paper_examples_fly_the_same_both_ways(
    example: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    params = GuidanceParams.paper()
    scalar = _fly(example, params)
    monkeypatch.setattr(kinematic, "guidance_step", guidance_step_batch)
    batch = _fly(example, params)
    assert scalar.stop_cause == batch.stop_cause == kinematic.StopCause.ARRIVED
    assert len(scalar.episodes) == len(batch.episodes) >= 1
    for ea, eb in zip(scalar.episodes, batch.episodes, strict=True):
        assert ea.side == eb.side
        np.testing.assert_allclose([*ea.sensed_xy_m, ea.t_start_s, ea.t_end_s],
                                   [*eb.sensed_xy_m, eb.t_start_s, eb.t_end_s], rtol=0.0, atol=1e-9)
    for f in dataclasses.fields(scalar):
        va, vb = getattr(scalar, f.name), getattr(batch, f.name)
        if isinstance(va, float):
            assert abs(va - vb) <= 1e-9, f.name
        elif isinstance(va, np.ndarray):
            assert va.shape == vb.shape, f.name
            if va.dtype.kind == "f":
                np.testing.assert_allclose(va, vb, rtol=0.0, atol=1e-9, err_msg=f.name)
            else:
                np.testing.assert_array_equal(va, vb, err_msg=f.name)
        elif isinstance(va, dict):
            for key in va:
                np.testing.assert_allclose(va[key], vb[key], rtol=0.0, atol=1e-9, err_msg=key)


def test_a_batch_reference_of_one_vehicle_takes_the_scalar_path() -> None:
    # sitl/batch.py's reference carries length_m as an (N,) array and samples arrays.
    rng = np.random.default_rng(9)
    reference = BatchReference([PATH])
    params = GuidanceParams.defaults()
    for _ in range(200):
        case = _case(rng, 4)
        a = _row(guidance_step(*case, reference, TARGET, params, DT_S), 0)
        _assert_same(a, _row(guidance_step_batch(*case, PATH, TARGET, params, DT_S), 0), "")
