"""The batch simulator's fused RK4 (sitl/control/batch.py) against the shared model's step."""

from __future__ import annotations

import dataclasses

import numpy as np

from geoavoid_mav.files import load_mission, load_world
from geoavoid_mav.path import ReferencePath
from geoavoid_mav.sim.batch import BatchScenarios, run_batch
from sitl.control.batch import BatchVehicles, FusedRk4Dynamics, batch_target
from sitl.control.setpoints import PositionHold, VelocityYawRate
from sitl.dynamics.batch import BatchDynamics
from sitl.dynamics.params import AirframeParams
from sitl.vehicle import VehicleParams
from tests.tools.configs import MISSION1 as MISSION
from tests.tools.configs import WORLD1 as WORLD

AIR = AirframeParams()


def _states(rng: np.random.Generator, n: int) -> np.ndarray:
    s = np.zeros((n, 16))
    s[:, 0:2] = rng.uniform(-20, 20, (n, 2))
    s[:, 2] = rng.uniform(0.5, 10.0, n)
    s[:, 3:6] = rng.uniform(-4, 4, (n, 3))
    s[:, 6:8] = rng.uniform(-0.6, 0.6, (n, 2))
    s[:, 8] = rng.uniform(-12, 12, n)  # unwrapped headings
    s[:, 9:12] = rng.uniform(-6, 6, (n, 3))
    s[:, 12:16] = rng.uniform(200, 900, (n, 4))
    return s


def test_fused_step_is_the_shared_rk4_step() -> None:
    rng = np.random.default_rng(8)
    n = 64
    start = _states(rng, n)
    start[:4, 2] = 0.002  # some vehicles reach the ground within the run
    start[:4, 5] = -3.0
    shared = BatchDynamics(AIR, start)
    fused = FusedRk4Dynamics(AIR, start)
    wind = rng.uniform(-3, 3, (n, 3))
    shared.set_wind(wind)
    fused.set_wind(wind)
    worst = 0.0
    for k in range(400):
        if k % 2 == 0:
            w = tuple(rng.uniform(100, 1000, n) for _ in range(4))
        shared.step(w)
        fused.step(w)
        a, b = shared.state, fused.state
        worst = max(worst, float(np.max(np.abs(a - b) / (1.0 + np.abs(a)))))
    assert worst < 1e-11
    assert np.all(fused.state[:4, 2] == 0.0)  # the ground held those
    assert np.all(fused.state[4:, 2] != 0.0)


def test_fused_vehicles_fly_the_shared_vehicles_closed_loop() -> None:
    params = VehicleParams()
    n = 6
    w = AIR.hover_motor_rad_s
    states = np.zeros((n, 16))
    states[:, 2] = 5.0
    states[:, 12:] = w
    setpoints = [VelocityYawRate(2.0, 1.0, vz_mps=0.5, yaw_rate_rad_s=0.8),
                 PositionHold(3.0, -2.0, 6.0, 1.0)] * 3
    target = batch_target(setpoints, params.control)
    a = BatchVehicles(AIR, params.control, states, target, fused=False)
    b = BatchVehicles(AIR, params.control, states, target)
    a.advance(3.0)
    b.advance(3.0)
    np.testing.assert_allclose(b.state, a.state, rtol=1e-9, atol=1e-9)
    assert np.hypot(b.state[0, 3], b.state[0, 4]) > 2.0  # it did fly


def test_rk4_at_the_cascade_rate_flies_the_1khz_physics() -> None:
    """The batch simulator's 500 Hz RK4 (one step per cascade step) against the SITL's 1 kHz:
    within 1e-7 m and 1e-7 rad over 10 s of the hardest set-points (full yaw rate, 4 m/s,
    climbs and descents, a position step)."""
    params = VehicleParams()
    n = 6
    states = np.zeros((n, 16))
    states[:, 2] = 5.0
    states[:, 12:] = AIR.hover_motor_rad_s
    setpoints = [VelocityYawRate(4.0, 1.0, vz_mps=0.5, yaw_rate_rad_s=2.5),
                 PositionHold(6.0, -5.0, 8.0, 3.0),
                 VelocityYawRate(-3.0, 3.0, vz_mps=-1.0, yaw_rate_rad_s=-3.0)] * 2
    target = batch_target(setpoints, params.control)
    fine = BatchVehicles(AIR, params.control, states, target, 1000, 500)
    coarse = BatchVehicles(AIR, params.control, states, target, 500, 500)
    worst_pos = worst_att = 0.0
    for _ in range(100):
        fine.advance(0.1)
        coarse.advance(0.1)
        d = np.abs(fine.state - coarse.state)
        worst_pos = max(worst_pos, float(d[:, 0:3].max()))
        worst_att = max(worst_att, float(d[:, 6:9].max()))
    assert worst_pos < 1e-7
    assert worst_att < 1e-7
    assert float(np.abs(fine.state[0, 8])) > 20.0  # it did turn: 2.5 rad/s for 10 s


def test_finished_flights_leave_the_batch_without_changing_the_others() -> None:
    # Paper example 1 beside three short flights that arrive early: once they have settled
    # they leave the active set (the batch stops integrating them), and the long flight is
    # the one it flies beside a copy of itself.
    mission, world = load_mission(MISSION), load_world(WORLD)
    base = BatchScenarios.from_files([(mission, world)] * 2)
    sc = base.scenarios[0]
    short_t = (sc.start_xy_m[0] + 3.0, sc.start_xy_m[1])
    short = dataclasses.replace(
        sc, name="short", obstacles=(), target_xy_m=short_t,
        reference=ReferencePath.from_waypoints([sc.start_xy_m, short_t], [0.0, 0.0]))
    mixed = BatchScenarios.build([sc, short, short, short], [5.0] * 4, sensor=base.sensor)
    pair = BatchScenarios.build([sc, sc], [5.0] * 2, sensor=base.sensor)
    t_max = 12.0
    a = run_batch(mixed, t_max_s=t_max, settle_s=0.5)
    b = run_batch(pair, t_max_s=t_max, settle_s=0.5)
    np.testing.assert_allclose(a.records[0].x_m, b.records[0].x_m, atol=1e-6)
    np.testing.assert_allclose(a.records[0].y_m, b.records[0].y_m, atol=1e-6)
    assert a.summaries[1].success
    assert a.records[1].t_s[-1] < 6.0
    # The three short flights stopped being integrated after their records ended (the long
    # one and one kept row fly on): well under 4 x the steps of 12 s at 500 Hz.
    full = 4 * round(t_max * 500)
    assert a.physics_steps < 0.75 * full
    assert a.vehicle_steps == round(1000 * sum(r.t_s[-1] for r in a.records))
