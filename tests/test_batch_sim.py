"""The batch simulator (geoavoid_mav/sim/batch.py) against the real full stack, and its
padded inputs.

The agreement test flies paper example 1 twice: ``geoavoid sim --model full`` (SITL and
service as subprocesses over UDP, lockstep) and the batch simulator, in one batch with a copy
of the scenario that has no obstacles (so the padding of the obstacle arrays is exercised).
Both are scored by the shared scorer; the summaries must agree: the same sides, both arrivals
within 0.2 m, and for both obstacles the least centre distance within 3 cm and the start of
each avoidance within 0.1 s for O1 and 0.2 s for O2 (measured on 2026-12-12 with the
guidance's safety layer: 7 mm and 0.00 s for O1, 12 mm and 0.00 s for O2; before it 3 mm /
0.02 s and 10 mm / 0.06 s). O2's tolerance was 5 cm and 0.4 s while the batch sensed obstacles
at their true centres: both flights graze O1's risk circle and ESCAPE for
about 0.3 s (a discontinuity of the movement strategy), and the millimetres between the
service tracker's estimate of O1's centre and the true centre then shifted the rest of the
flight by tens of centimetres. The batch now estimates the centres from the returns with the
tracker's own arithmetic (geoavoid_mav/sim/batch_sensing.py), so the two see the same estimates.
The full stack runs in its own process while the batch flies, so the test costs about one
flight of the slower of the two.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import msgspec
import numpy as np
import pytest

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.files import load_mission, load_world
from geoavoid_mav.path import ReferencePath
from geoavoid_mav.sim.batch import BatchReference, BatchScenarios, run_batch
from geoavoid_mav.sim.summary import Summary
from tests.tools.configs import MISSION1 as MISSION
from tests.tools.configs import WORLD1 as WORLD

REPO = Path(__file__).resolve().parents[1]


def _first_episodes(summary: dict) -> dict[str, tuple[float, str]]:
    first: dict[str, tuple[float, str]] = {}
    for e in summary["avoidance_episodes"]:
        first.setdefault(e["obstacle"], (e["t_start_s"], e["side"]))
    return first


def test_batch_flight_agrees_with_the_full_stack(tmp_path: Path) -> None:
    out = tmp_path / "full"
    full = subprocess.Popen(
        [sys.executable, "-m", "geoavoid_mav", "sim", str(MISSION), "--world", str(WORLD),
         "--model", "full", "--no-rrd", "--out", str(out)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        mission, world = load_mission(MISSION), load_world(WORLD)
        batch = BatchScenarios.from_files([(mission, world), (mission, world)])
        empty = dataclasses.replace(batch.scenarios[1], obstacles=())
        batch = BatchScenarios.build(
            [batch.scenarios[0], empty], batch.altitude_m, batch.wind_mean_enu_mps,
            sensor=batch.sensor,
        )
        result = run_batch(batch, settle_s=1.5)
    finally:
        log, _ = full.communicate(timeout=600)
    assert full.returncode == 0, log[-3000:]
    ref = json.loads((out / "summary.json").read_text())
    got = result.summaries[0].to_dict()

    assert got["success"]
    assert ref["success"]
    assert got["arrival_error_m"] < 0.2
    assert ref["arrival_error_m"] < 0.2
    # Not a contract figure: the arrival's last centimetres fly at the P controller's crawl.
    assert abs(got["flight_time_s"] - ref["flight_time_s"]) < 0.5, (got, ref)
    for mine, theirs in zip(got["obstacles"], ref["obstacles"], strict=True):
        assert mine["id"] == theirs["id"]
        assert mine["side"] == theirs["side"] != "none"
        assert abs(mine["min_distance_m"] - theirs["min_distance_m"]) < 0.03, (mine, theirs)
    first_mine, first_ref = _first_episodes(got), _first_episodes(ref)
    assert set(first_mine) == set(first_ref) == {"O1", "O2"}
    for name, (t_ref, side_ref) in first_ref.items():
        t_mine, side_mine = first_mine[name]
        tolerance_s = 0.1 if name == "O1" else 0.2
        assert abs(t_mine - t_ref) <= tolerance_s + 1e-9, (name, t_mine, t_ref)
        assert side_mine == side_ref

    # The obstacle-free copy in the same batch flies the straight line: no episode, arrives.
    free: Summary = result.summaries[1]
    assert free.success
    assert not free.avoidance_episodes
    assert free.obstacles == ()
    straight = math.hypot(21.0, 15.0)
    assert abs(free.path_length_m - straight) < 0.3
    # The detour is longer; not slower: the vehicle catches up with the reference after it
    # (13.74 s against 13.82 s once the guidance's safety layer ended the O2 re-entry).
    assert free.path_length_m < got["path_length_m"] - 0.5


def test_batch_reference_samples_each_path_like_its_own() -> None:
    paths = [
        ReferencePath.from_waypoints([(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 12.0)],
                                     [0.0, 2.0, 3.0, 0.0]),
        ReferencePath.from_waypoints([(1.0, 2.0), (-4.0, 6.0)], [0.0, 0.0]),
        ReferencePath.from_waypoints([(0.0, 0.0), (5.0, 5.0), (10.0, 0.0)], [0.0, 0.0, 0.0]),
    ]
    ref = BatchReference(paths)
    rng = np.random.default_rng(3)
    for _ in range(20):
        s = np.array([rng.uniform(-1.0, p.length_m + 1.0) for p in paths])
        got = ref.sample(s)
        for i, p in enumerate(paths):
            want = p.sample(float(s[i]))
            assert got.x_m[i] == pytest.approx(want.x_m, abs=1e-12)
            assert got.y_m[i] == pytest.approx(want.y_m, abs=1e-12)
            assert got.psi_rad[i] == pytest.approx(want.psi_rad, abs=1e-12)
            assert got.curvature_1_m[i] == pytest.approx(want.curvature_1_m, abs=1e-15)
    np.testing.assert_array_equal(ref.length_m, [p.length_m for p in paths])
    with pytest.raises(ValueError, match="finite"):
        ref.sample(np.array([0.0, math.nan, 1.0]))


def test_batch_inputs_name_the_wrong_field() -> None:
    mission, world = load_mission(MISSION), load_world(WORLD)
    batch = BatchScenarios.from_files([(mission, world)])
    sc = batch.scenarios[0]
    assert batch.obstacle_x_m.shape == (1, 2)
    assert batch.obstacle_valid.all()
    with pytest.raises(ConfigError, match=r"altitude_m"):
        BatchScenarios.build([sc, sc], [5.0, math.nan])
    other = dataclasses.replace(sc, params=sc.params.replace(k1=0.5), name="other")
    with pytest.raises(ConfigError, match=r"scenarios\[1\] \(other\): guidance parameters"):
        BatchScenarios.build([sc, other], [5.0, 5.0])
    with pytest.raises(ConfigError, match=r"wind_mean_enu_mps"):
        BatchScenarios.build([sc], [5.0], [(0.0, 0.0), (1.0, 1.0)])
    with pytest.raises(ConfigError, match=r"settle_s"):
        run_batch(batch, settle_s=-1.0)


def test_short_batch_holds_altitude_and_reports_its_steps() -> None:
    mission, world = load_mission(MISSION), load_world(WORLD)
    batch = BatchScenarios.from_files([(mission, world)] * 3)
    result = run_batch(batch, t_max_s=0.5)
    assert result.sim_time_s == pytest.approx(0.5)
    assert result.vehicle_steps == 3 * 500
    for record in result.records:
        assert record.t_s[-1] == pytest.approx(0.5)
        assert record.stop_cause.value == "timeout"
        # Tracking from S along the path at up to v_r: 0.5 s covers at most 1 m.
        moved = math.hypot(record.x_m[-1] - record.x_m[0], record.y_m[-1] - record.y_m[0])
        assert 0.0 < moved < 1.0
        assert np.all(np.isfinite(record.x_m))


def test_tracker_mode_flies_the_same_first_half_second() -> None:
    # The service's own perception per vehicle (tracker=True) against the ray-cast visibility:
    # nothing is active yet in the first 0.5 s, so the tracks must agree to a millimetre.
    mission, world = load_mission(MISSION), load_world(WORLD)
    batch = BatchScenarios.from_files([(mission, world)] * 2)
    fast = run_batch(batch, t_max_s=0.5)
    tracked = run_batch(batch, t_max_s=0.5, tracker=True)
    for a, b in zip(fast.records, tracked.records, strict=True):
        np.testing.assert_allclose(a.x_m, b.x_m, atol=1e-3)
        np.testing.assert_allclose(a.y_m, b.y_m, atol=1e-3)
        assert a.x_m[-1] > a.x_m[0] + 0.2  # and it did fly along the path (east-north-east)


def test_the_commanded_heading_starts_along_the_path_whatever_the_nose() -> None:
    # The service's rule on entering FLYING: a hovering vehicle has no ground track, so the
    # shaping's stand-in heading is the path's at S, not the nose. With the nose 90 deg left
    # of the path or 120 deg right of it, the vehicle still sets off along the path (the nose
    # as stand-in flew off towards the nose at first, or barely moved in 0.5 s).
    mission, world = load_mission(MISSION), load_world(WORLD)
    path_deg = math.degrees(math.atan2(15.0, 21.0))
    worlds = [
        msgspec.structs.replace(world, start=msgspec.structs.replace(
            world.start, yaw_deg=path_deg + offset_deg))
        for offset_deg in (90.0, -120.0)
    ]
    result = run_batch(BatchScenarios.from_files([(mission, w) for w in worlds]), t_max_s=0.5)
    for record in result.records:
        track_deg = math.degrees(math.atan2(record.y_m[-1] - record.y_m[0],
                                            record.x_m[-1] - record.x_m[0]))
        assert abs(track_deg - path_deg) < 6.0, track_deg
        assert math.hypot(record.vx_mps[-1], record.vy_mps[-1]) > 1.5
