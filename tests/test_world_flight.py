"""A head-on world flown: configs/worlds/headon_1.5.yaml (a cylinder of radius 1 m coming down
the path at 1.5 m/s, 0.3 m off it) on configs/missions/straight_20m.yaml, on the kinematic
model and on the full stack. Today's guidance treats what it sees as static circles, so this
holds the world, not the avoidance: the obstacle moves from tracking start on, the SITL moves
it exactly as the scorer does, and summary.json records the least distance at the same
instant. The kinematic number is issue 16's measurement of today's code (1.425 m)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from geoavoid_mav.sim.run import run_kinematic
from sitl.autopilot.truth import read_truth
from tests.tools.configs import CONFIGS
from tests.tools.processes import finish
from tests.tools.processes import popen_geoavoid as geoavoid

pytestmark = [pytest.mark.flight]

MISSION = CONFIGS / "missions" / "straight_20m.yaml"
WORLD = CONFIGS / "worlds" / "headon_1.5.yaml"
X0_M, Y0_M, VX_MPS = 16.0, 0.3, -1.5  # the world file's O1


def least_distance_m(t_world_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray) -> float:
    """The least centre distance to O1 where it was at each sample, from the file's numbers."""
    return float(np.hypot(x_m - (X0_M + VX_MPS * t_world_s), y_m - Y0_M).min())


def test_headon_on_the_kinematic_model(tmp_path: Path) -> None:
    result = run_kinematic(MISSION, WORLD, tmp_path / "out")
    [o1] = result.summary.obstacles
    record = result.record
    assert o1.id == "O1"
    assert o1.min_distance_m == pytest.approx(1.4253, abs=5e-4)  # issue 16: 1.425 m
    assert o1.min_distance_m == pytest.approx(
        least_distance_m(record.t_s, record.x_m, record.y_m), abs=1e-4)
    # Standing still at (16, 0.3) it would have been met at x = 16 m; it came to meet the
    # vehicle (9.1 m on a straight line at 2 m/s; the vehicle slowed to avoid it).
    k = int(np.argmin(np.hypot(record.x_m - (X0_M + VX_MPS * record.t_s), record.y_m - Y0_M)))
    assert 7.0 < record.x_m[k] < 10.0
    assert not result.summary.collided


def test_headon_on_the_full_stack(tmp_path: Path) -> None:
    out = tmp_path / "out"
    code, stdout, stderr = finish(geoavoid(
        "sim", str(MISSION), "--world", str(WORLD), "--model", "full", "--no-rrd",
        "--out", str(out), cwd=tmp_path))
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert code == (0 if summary["success"] else 1), stderr + stdout
    stats_line = next(line for line in (out / "serve.log").read_text().splitlines()
                      if line.startswith("geoavoid serve: stats "))
    t0 = float(json.loads(stats_line.split("stats ", 1)[1])["tracking_start_t_s"])
    truth = read_truth(out / "truth.csv").columns
    t = truth["t_s"]
    assert t0 > 2.0  # arming and take-off came first
    # The SITL's obstacle waits at its t = 0 place until tracking starts, then moves on the
    # world file's line from there: its truth columns are that motion (4 decimals). The SITL
    # hears of the start with the answer to the start's LOCAL_POSITION_NED, one 50 Hz period
    # later (the pipelined lockstep): until then it still waits, at most 1.5 x 0.02 m behind.
    world_t = np.maximum(t - t0, 0.0)
    error = np.abs(truth["O1_x_m"] - (X0_M + VX_MPS * world_t))
    assert error[t >= t0 + 0.025].max() <= 1e-4
    assert error.max() <= abs(VX_MPS) * 0.02 + 1e-4
    assert np.all(truth["O1_y_m"] == Y0_M)
    assert truth["O1_x_m"][t <= t0].tolist() == [X0_M] * int((t <= t0).sum())
    # summary.json's least distance: at the same instant, over the scored truth.
    [o1] = summary["obstacles"]
    scored = t <= t0 + summary["flight_time_s"] + 3.0  # the settle after the stop, at most
    expected = least_distance_m(world_t[scored], truth["x_m"][scored], truth["y_m"][scored])
    assert o1["min_distance_m"] == pytest.approx(expected, abs=2e-4)
    assert summary["collided"] == (o1["min_distance_m"] < 1.0 + summary["vehicle_radius_m"])
    assert summary["avoidance_episodes"]  # it was seen and avoided (as a static circle)
    print(f"\nheadon_1.5 full stack: {json.dumps(summary)}")
