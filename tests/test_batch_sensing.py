"""The batch simulator's fast perception (geoavoid_mav/sim/batch_sensing.py) against the
service's tracker.

Both are fed the same noisy scans (the SITL's noise model, the wire's centimetres): the fast
mode's vectorised estimate must give the tracker's centre and radius errors, scan by scan and
after tracking; and each vehicle's randomness (noise, dropout, gusts) is its scenario's own,
whatever batch it flies in.
"""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from geoavoid_mav.files import load_mission, load_world
from geoavoid_mav.perception import Perception, PoseEnu, RangeScan
from geoavoid_mav.perception.detect import DetectionConfig, detect
from geoavoid_mav.sim.batch import BatchScenarios, run_batch
from geoavoid_mav.sim.batch_sensing import BatchTracks, estimate_scan, noisy_returns, owned_returns
from sitl.dynamics.wind import VehicleStreams
from sitl.sensors.range import RangeSensorConfig, cast_nearest_ranges
from tests.tools.configs import MISSION1 as MISSION
from tests.tools.configs import WORLD1 as WORLD

SENSOR = RangeSensorConfig()
BEARINGS = SENSOR.bearings_rad()
HALF_WIDTH = math.radians(SENSOR.increment_deg) / 2.0


def _wire(ranges_m: np.ndarray, t_s: float) -> RangeScan:
    """A scan as the service decodes it from OBSTACLE_DISTANCE."""
    scan = RangeScan(t_s=t_s, bearings_rad=BEARINGS, distances_m=ranges_m, frame=SENSOR.frame,
                     min_range_m=SENSOR.min_range_m, max_range_m=SENSOR.max_range_m,
                     sector_width_rad=2.0 * HALF_WIDTH)
    f = scan.to_obstacle_distance_fields()
    return RangeScan.from_obstacle_distance_fields(
        f.distances_cm, f.increment_deg, f.increment_f_deg, f.angle_offset_deg,
        f.min_distance_cm, f.max_distance_cm, f.frame, t_s)


def _scans(rng: np.random.Generator, n: int, radius_m: float, distance_m: float,
           noise_m: float, dropout: float = 0.0):
    psi = rng.uniform(-math.pi, math.pi, n)
    a = rng.uniform(-math.pi, math.pi, n)
    ox, oy = (distance_m * np.cos(a))[:, None], (distance_m * np.sin(a))[:, None]
    rad = np.full((n, 1), radius_m)
    x = y = np.zeros(n)
    full, owner = owned_returns(x, y, psi, ox, oy, rad, np.ones((n, 1), dtype=bool), BEARINGS,
                                HALF_WIDTH, SENSOR.max_range_m)
    readings = noisy_returns(full, np.full(n, noise_m), np.full(n, dropout),
                             rng.standard_normal(full.shape), rng.random(full.shape),
                             SENSOR.min_range_m, SENSOR.max_range_m)
    est = estimate_scan(x, y, psi, readings, owner, ox, oy, rad, 0.0,
                        math.radians(SENSOR.increment_deg), SENSOR.max_range_m)
    return psi, ox[:, 0], oy[:, 0], readings, est


@pytest.mark.parametrize("noise_m", [0.0, 0.02, 0.05])
def test_one_scan_estimate_is_the_trackers_on_the_same_noisy_scan(noise_m: float) -> None:
    rng = np.random.default_rng(11)
    err_fast, err_trk, rad_fast, rad_trk, apart = [], [], [], [], []
    for radius_m in (0.3, 1.0, 1.5):
        for distance_m in (2.0, 3.5):
            psi, ox, oy, readings, est = _scans(rng, 40, radius_m, distance_m, noise_m)
            for i in range(psi.size):
                dets = detect(_wire(readings[i], 0.0), PoseEnu(0.0, 0.0, 0.0, float(psi[i])),
                              DetectionConfig())
                assert est.seen[i, 0] == bool(dets)
                d = min(dets, key=lambda q: math.hypot(q.x_m - ox[i], q.y_m - oy[i]))
                err_trk.append(math.hypot(d.x_m - ox[i], d.y_m - oy[i]))
                err_fast.append(math.hypot(est.x_m[i, 0] - ox[i], est.y_m[i, 0] - oy[i]))
                rad_trk.append(d.radius_m - radius_m)
                rad_fast.append(est.radius_m[i, 0] - radius_m)
                apart.append(math.hypot(est.x_m[i, 0] - d.x_m, est.y_m[i, 0] - d.y_m))
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    # The same estimator on the same returns: errors of the same size, most scans identical.
    assert rms(err_fast) == pytest.approx(rms(err_trk), rel=0.05, abs=1e-4)
    assert rms(rad_fast) == pytest.approx(rms(rad_trk), rel=0.05, abs=1e-4)
    assert np.quantile(apart, 0.95) < 1e-3
    # And the noise is there: at 5 cm the centre errs by about 0.25 m RMS (0.03 m without).
    if noise_m == 0.0:
        assert rms(err_fast) < 0.05
    if noise_m == 0.05:
        assert rms(err_fast) > 0.15


def test_tracked_estimate_is_the_trackers_over_a_fly_past() -> None:
    """A vehicle flies past a cylinder for 2 s, 10 Hz scans with 3 cm noise and 5 % dropout;
    the fast tracks and the service's Perception take the same readings."""
    rng = np.random.default_rng(5)
    n = 30
    ox = np.full((n, 1), 3.0)
    oy = rng.uniform(1.2, 2.5, n)[:, None]
    rad = np.full((n, 1), 0.8)
    tracks = BatchTracks(n, 1)
    perceptions = [Perception() for _ in range(n)]
    for k in range(21):
        t = 0.1 * k
        x = np.full(n, 1.5 * t - 1.0)
        y = np.zeros(n)
        psi = np.zeros(n)
        full, owner = owned_returns(x, y, psi, ox, oy, rad, np.ones((n, 1), dtype=bool),
                                    BEARINGS, HALF_WIDTH, SENSOR.max_range_m)
        readings = noisy_returns(full, np.full(n, 0.03), np.full(n, 0.05),
                                 rng.standard_normal(full.shape), rng.random(full.shape),
                                 SENSOR.min_range_m, SENSOR.max_range_m)
        tracks.update(t, estimate_scan(x, y, psi, readings, owner, ox, oy, rad, 0.0,
                                       math.radians(SENSOR.increment_deg), SENSOR.max_range_m))
        for i, p in enumerate(perceptions):
            p.add_scan(_wire(readings[i], t), PoseEnu(t, float(x[i]), 0.0, 0.0))
    fx, fy, fr, valid = tracks.obstacles(2.0)
    assert valid.all()
    err_fast, err_trk, rad_fast, rad_trk = [], [], [], []
    for i, p in enumerate(perceptions):
        # The cylinder's track: the one seen most (a dropout can cut a stray one-beam
        # fragment that lives for one scan; the fast mode has no such ghost).
        ob = max(p.obstacles(2.0).obstacles, key=lambda o: o.n_hits)
        assert ob.n_hits >= 19
        err_trk.append(math.hypot(ob.x_m - ox[i, 0], ob.y_m - oy[i, 0]))
        err_fast.append(math.hypot(fx[i, 0] - ox[i, 0], fy[i, 0] - oy[i, 0]))
        rad_trk.append(ob.radius_m - 0.8)
        rad_fast.append(fr[i, 0] - 0.8)
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    assert rms(err_fast) == pytest.approx(rms(err_trk), rel=0.25)
    assert rms(rad_fast) == pytest.approx(rms(rad_trk), rel=0.25)
    assert 0.01 < rms(err_fast) < 0.3  # noise and dropout do move the estimate


def test_dropout_and_noise_follow_the_world() -> None:
    rng = np.random.default_rng(2)
    _, _, _, readings, est = _scans(rng, 200, 1.0, 2.5, 0.0, dropout=1.0)
    assert np.isnan(readings).all()
    assert not est.seen.any()  # unknown everywhere: nothing is seen (and nothing is free)
    _, _, _, readings, _ = _scans(rng, 200, 1.0, 2.5, 0.0, dropout=0.3)
    assert np.isnan(readings).mean() == pytest.approx(0.3, abs=0.01)
    _, _, _, quiet, _ = _scans(np.random.default_rng(4), 50, 1.0, 2.5, 0.0)
    _, _, _, noisy, _ = _scans(np.random.default_rng(4), 50, 1.0, 2.5, 0.04)
    hit = np.isfinite(quiet) & np.isfinite(noisy)
    assert np.std(noisy[hit] - quiet[hit]) == pytest.approx(0.04, rel=0.1)
    assert np.all(np.round(noisy[hit] * 100.0) == pytest.approx(noisy[hit] * 100.0))  # cm


def test_a_vehicles_streams_do_not_depend_on_its_neighbours() -> None:
    alone = VehicleStreams([7], 3, "normal", block=4)
    among = VehicleStreams([1, 7, 9], 3, "normal", block=5)
    a = np.array([alone.draw()[0].copy() for _ in range(12)])
    b = np.array([among.draw()[1].copy() for _ in range(12)])
    np.testing.assert_array_equal(a, b)
    among.select(np.array([1]))
    np.testing.assert_array_equal(among.draw()[0], alone.draw()[0])


def _noisy_gusty_batch(seeds: list[int]) -> BatchScenarios:
    mission, world = load_mission(MISSION), load_world(WORLD)
    batch = BatchScenarios.from_files([(mission, world)] * len(seeds))
    return BatchScenarios.build(
        list(batch.scenarios), batch.altitude_m, batch.wind_mean_enu_mps,
        gust_std_mps=[0.8] * len(seeds), sensor=batch.sensor,
        noise_std_m=[0.04] * len(seeds), dropout_prob=[0.05] * len(seeds), seeds=seeds)


def test_a_scenario_flies_the_same_in_any_batch_and_its_seed_matters() -> None:
    # Scenario seed 21 in a batch of two and among others: the same flight (gusts, range noise
    # and dropout from its own streams); another seed flies another flight.
    first = run_batch(_noisy_gusty_batch([21, 5]), t_max_s=4.0)
    second = run_batch(_noisy_gusty_batch([3, 21, 8]), t_max_s=4.0)
    a, b = first.records[0], second.records[1]
    np.testing.assert_allclose(a.x_m, b.x_m, atol=1e-9)
    np.testing.assert_allclose(a.y_m, b.y_m, atol=1e-9)
    other = first.records[1]
    assert np.max(np.hypot(a.x_m - other.x_m, a.y_m - other.y_m)) > 0.01


def test_gusts_push_the_vehicle_off_the_calm_track() -> None:
    mission, world = load_mission(MISSION), load_world(WORLD)
    calm = BatchScenarios.from_files([(mission, world)] * 2)
    windy_world = msgspec.structs.replace(
        world, wind=msgspec.structs.replace(world.wind, gust_mps=1.5), seed=4)
    windy = BatchScenarios.from_files([(mission, windy_world)] * 2)
    np.testing.assert_array_equal(windy.gust_std_mps, [1.5, 1.5])
    np.testing.assert_array_equal(windy.seeds, [4, 4])
    a = run_batch(calm, t_max_s=1.5).records[0]
    b = run_batch(windy, t_max_s=1.5).records[0]
    off = np.hypot(a.x_m - b.x_m, a.y_m - b.y_m)
    assert 0.005 < off.max() < 0.5  # 1.5 m/s gusts move it centimetres, the loop holds it


def test_owned_returns_are_the_ray_casts() -> None:
    # Crowded scenes, vehicles inside and touching cylinders, padding: the windowed ranges
    # equal the SITL's ray-cast everywhere, and each return's owner is the nearest cylinder.
    rng = np.random.default_rng(9)
    n, m = 300, 5
    x, y = rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
    psi = rng.uniform(-math.pi, math.pi, n)
    ox, oy = rng.uniform(-5, 5, (n, m)), rng.uniform(-5, 5, (n, m))
    rad = rng.uniform(0.2, 2.0, (n, m))
    valid = rng.random((n, m)) < 0.8
    ox[:5, 0], oy[:5, 0], rad[:5, 0], valid[:5, 0] = x[:5], y[:5], 1.0, True  # inside
    full, owner = owned_returns(x, y, psi, ox, oy, rad, valid, BEARINGS, HALF_WIDTH,
                                SENSOR.max_range_m)
    want = cast_nearest_ranges(x, y, psi, ox, oy, rad, BEARINGS, HALF_WIDTH,
                               SENSOR.max_range_m, obstacles_valid=valid)
    np.testing.assert_array_equal(np.isfinite(full), np.isfinite(want))
    hit = np.isfinite(want)
    np.testing.assert_allclose(full[hit], want[hit], rtol=0, atol=1e-12)
    assert np.all(full[:5] == 0.0)
    assert np.all((owner >= 0) == hit)
    for j in range(m):
        one = np.zeros((n, m), dtype=bool)
        one[:, j] = valid[:, j]
        own = cast_nearest_ranges(x, y, psi, ox, oy, rad, BEARINGS, HALF_WIDTH,
                                  SENSOR.max_range_m, obstacles_valid=one)
        np.testing.assert_allclose(own[owner == j], full[owner == j], atol=1e-12)


def test_a_vehicles_scan_estimate_does_not_depend_on_its_batch() -> None:
    # The sector window is as wide as the batch's widest obstacle in view: a vehicle close to
    # a big cylinder widens every other vehicle's window with zeros; the fit's sums must not
    # round differently for that (a campaign's report would depend on its chunking).
    rng = np.random.default_rng(5)
    n = 40
    psi = rng.uniform(-math.pi, math.pi, 2 * n)
    a = rng.uniform(-math.pi, math.pi, 2 * n)
    dist = np.r_[np.full(n, 3.5), np.full(n, 1.7)]
    rad = np.r_[np.full(n, 0.4), np.full(n, 1.5)][:, None]
    ox, oy = (dist * np.cos(a))[:, None], (dist * np.sin(a))[:, None]
    x = y = np.zeros(2 * n)
    valid = np.ones((2 * n, 1), dtype=bool)
    full, owner = owned_returns(x, y, psi, ox, oy, rad, valid, BEARINGS, HALF_WIDTH,
                                SENSOR.max_range_m)
    readings = noisy_returns(full, np.full(2 * n, 0.03), np.zeros(2 * n),
                             rng.standard_normal(full.shape), None, SENSOR.min_range_m,
                             SENSOR.max_range_m)
    inc = math.radians(SENSOR.increment_deg)
    both = estimate_scan(x, y, psi, readings, owner, ox, oy, rad, 0.0, inc, SENSOR.max_range_m)
    k = slice(0, n)
    alone = estimate_scan(x[k], y[k], psi[k], readings[k], owner[k], ox[k], oy[k], rad[k], 0.0,
                          inc, SENSOR.max_range_m)
    assert alone.seen.all()
    for name in ("x_m", "y_m", "radius_m", "width_rad"):
        assert np.array_equal(getattr(alone, name), getattr(both, name)[k]), name
