"""``geoavoid sim --model full`` and ``geoavoid demo``: the whole stack as real processes.

Each flight is ``geoavoid sim`` run as a subprocess, which itself starts ``geoavoid sitl
--lockstep`` and ``geoavoid serve`` on free loopback UDP ports, uploads and starts the mission
over MAVLink and scores the SITL's truth. Checked on the paper's two examples with both
autopilot personalities: success, O1 passed on the left and O2 on the right (the paper's
Figure 7/8), no centre closer than R_ob + R_mc + margin, the avoidance episodes attributed to
the obstacles in order, report.png and flight.rrd written. A world with an obstacle on T gives
exit 1 with reached_target false and no collision. The demo runs example 1 on the full stack
and its summary matches the sim's of the same flight (same world, seed and personality).

Determinism (issues 3 and 5): the SITL is lockstepped in every phase (the service answers each
LOCAL_POSITION_NED, with GA_PHASE outside the setpoint stream) and the start is aligned to a
whole second of autopilot time, so the same mission, world and seed give the same summary.json
in every field but the two wall times, exactly, and the same truth from the tracking start on.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from geoavoid_mav.sim.fullstack import settled_truth
from sitl.autopilot.truth import read_truth
from tests.tools.configs import CONFIGS
from tests.tools.processes import finish
from tests.tools.processes import popen_geoavoid as geoavoid
from tests.tools.rrd import entity_rows

R_OB_M = 1.0
R_MC_M = 0.35
MARGIN_M = 0.2  # the service's default GA_R_SAFE
CLEARANCE_M = R_OB_M + R_MC_M + MARGIN_M
PAPER_T2_S = {1: 2.4, 2: 5.6}
TARGET = {1: (21.0, 15.0), 2: (17.6, 14.6)}
#: The summary fields that may differ between two runs of the same flight: wall clock only.
WALL_FIELDS = ("wall_time_s", "total_wall_time_s")

FLIGHTS: dict[tuple[int, str], dict[str, Any]] = {}
OUTS: dict[tuple[int, str], Path] = {}


def run_sim(tmp_path: Path, *args: str) -> tuple[int, str, str, Path]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    out = tmp_path / "out"
    code, stdout, stderr = finish(geoavoid("sim", *args, "--out", str(out), cwd=tmp_path))
    return code, stdout, stderr, out


def without_wall(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k not in WALL_FIELDS}


def serve_stats(out: Path) -> dict[str, Any]:
    line = next(
        line for line in (out / "serve.log").read_text(encoding="utf-8").splitlines()
        if line.startswith("geoavoid serve: stats ")
    )
    return json.loads(line.split("stats ", 1)[1])


def tracked_truth(out: Path) -> tuple[float, dict[str, np.ndarray], dict[str, tuple[str, ...]]]:
    """The truth rows from tracking start to the scored end (the summary's rows), with the
    absolute-time columns made relative to tracking start, in whole microseconds."""
    stats = serve_stats(out)
    truth = settled_truth(read_truth(out / "truth.csv"), stats)
    t0 = float(stats["tracking_start_t_s"])
    keep = truth.columns["t_s"] >= t0 - 1e-9
    columns = {k: v[keep] for k, v in truth.columns.items()}
    columns["t_s"] = np.round((columns["t_s"] - t0) * 1e6)
    sp = columns["sp_time_ms"]
    columns["sp_time_ms"] = np.where(sp >= 0, sp - round(t0 * 1e3), sp)
    text = {k: tuple(x for x, ok in zip(v, keep, strict=True) if ok)
            for k, v in truth.text.items()}
    return t0, columns, text


def first_episode(summary: dict[str, Any], obstacle: str) -> dict[str, Any]:
    return next(e for e in summary["avoidance_episodes"] if e["obstacle"] == obstacle)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
@pytest.mark.parametrize("example", [1, 2])
def test_paper_example_on_the_full_stack(tmp_path: Path, example: int, autopilot: str) -> None:
    mission = CONFIGS / "missions" / f"paper_example{example}.yaml"
    world = CONFIGS / "worlds" / f"paper_example{example}.yaml"
    rrd = example == 1 and autopilot == "ardupilot"  # one flight checks the recording
    extra = [] if rrd else ["--no-rrd"]
    code, stdout, stderr, out = run_sim(
        tmp_path, str(mission), "--world", str(world), "--model", "full",
        "--autopilot", autopilot, *extra,
    )
    assert code == 0, stderr + stdout
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert json.loads(stdout) == summary
    FLIGHTS[(example, autopilot)] = summary
    OUTS[(example, autopilot)] = out
    print(f"\nexample {example} {autopilot}: {json.dumps(summary)}")

    assert summary["autopilot"] == autopilot
    assert summary["success"] is True
    assert summary["reached_target"] is True
    assert summary["collided"] is False
    assert summary["arrival_error_m"] <= 0.2
    sides = {o["id"]: o["side"] for o in summary["obstacles"]}
    assert sides == {"O1": "left", "O2": "right"}
    for obstacle in summary["obstacles"]:
        assert obstacle["min_distance_m"] >= CLEARANCE_M - 0.01, obstacle
        assert obstacle["min_distance_m"] <= CLEARANCE_M + 0.3, obstacle  # avoided, not fled
    episodes = summary["avoidance_episodes"]
    assert episodes[0]["obstacle"] == "O1"
    assert [e["side"] for e in episodes if e["obstacle"] == "O1"] == ["left"] * sum(
        e["obstacle"] == "O1" for e in episodes
    )
    assert {e["side"] for e in episodes if e["obstacle"] == "O2"} == {"right"}
    o1, o2 = first_episode(summary, "O1"), first_episode(summary, "O2")
    assert abs(o1["t_start_s"] - PAPER_T2_S[example]) <= 1.0
    assert o1["t_start_s"] < o2["t_start_s"]
    assert all(e["t_start_s"] <= e["t_end_s"] for e in episodes)
    # Flight time near the path's run time at v_r (27 m / 32 m at 2 m/s) plus the detours.
    assert 10.0 <= summary["flight_time_s"] <= 30.0
    assert summary["wall_time_s"] > 0.0
    assert summary["total_wall_time_s"] > summary["wall_time_s"]

    png = out / "report.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 50_000  # eight panels of lines, not an empty canvas
    if rrd:
        rows = entity_rows(out / "flight.rrd")
        # Every frame the service says it drew is in the file, and it drew the whole flight
        # (at least 10 frames per simulated second).
        stats_line = next(
            line for line in (out / "serve.log").read_text(encoding="utf-8").splitlines()
            if line.startswith("geoavoid serve: stats ")
        )
        frames = json.loads(stats_line.split("stats ", 1)[1])["frames_logged"]
        assert rows["/world/vehicle"] == frames
        assert frames >= 10.0 * summary["flight_time_s"]
        assert 0 < rows["/series/alpha"] < frames  # only while an obstacle governs
    else:
        assert not (out / "flight.rrd").exists()


def test_obstacle_on_the_target_is_not_reached_and_not_hit(tmp_path: Path) -> None:
    world = tmp_path / "blocked.yaml"
    world.write_text(
        "home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}\n"
        "start: {x: 0.0, y: 0.0, yaw_deg: 35.54}\n"
        "obstacles:\n  - {id: OT, x: 21.0, y: 15.0, radius_m: 1.0}\n"
        "sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.0}\n",
        encoding="utf-8",
    )
    mission = CONFIGS / "missions" / "paper_example1.yaml"
    code, stdout, stderr, out = run_sim(
        tmp_path, str(mission), "--world", str(world), "--model", "full", "--no-rrd",
    )
    assert code == 1, stderr + stdout
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["success"] is False
    assert summary["reached_target"] is False
    assert summary["collided"] is False
    (obstacle,) = summary["obstacles"]
    # Stopped (BLOCKED) outside the risk circle, within D_active (3 m) of the obstacle.
    assert CLEARANCE_M <= obstacle["min_distance_m"] <= 3.0 + 0.3
    assert summary["arrival_error_m"] >= CLEARANCE_M


def test_bad_input_exits_2_before_anything_starts(tmp_path: Path) -> None:
    world = CONFIGS / "worlds" / "paper_example1.yaml"
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nframe: enu\naltitude_m: -5.0\nspeed_mps: 2.0\n"
                   "waypoints:\n  - [0.0, 0.0]\n  - [1.0, 1.0]\n", encoding="utf-8")
    code, _, stderr, out = run_sim(tmp_path, str(bad), "--world", str(world), "--model", "full")
    assert code == 2
    assert "altitude_m" in stderr
    assert not out.exists()  # nothing was started, nothing written


def test_demo_runs_example_1_on_the_full_stack(tmp_path: Path) -> None:
    code, stdout, stderr = finish(geoavoid("demo", "--example", "1", cwd=tmp_path))
    assert code == 0, stderr + stdout
    demo_dir = tmp_path / "geoavoid-demo"
    summary = json.loads((demo_dir / "summary.json").read_text(encoding="utf-8"))
    assert summary["autopilot"] == "px4"
    assert summary["success"] is True
    assert (demo_dir / "report.png").is_file()
    assert (demo_dir / "flight.rrd").is_file()
    assert "first avoidance activation t2 [s]" in stdout
    assert "2.4" in stdout  # the paper's t2 next to ours
    # The same flight as ``geoavoid sim`` of example 1 on px4 (same world, seed, commands):
    # the same summary but for the wall times.
    sim = FLIGHTS.get((1, "px4"))
    if sim is None:  # this test alone: fly the sim of the same example for the comparison
        sim, _ = fly_example(tmp_path / "sim", 1, "px4")
    assert without_wall(summary) == without_wall(sim)


def fly_example(tmp_path: Path, example: int, autopilot: str) -> tuple[dict[str, Any], Path]:
    mission = CONFIGS / "missions" / f"paper_example{example}.yaml"
    world = CONFIGS / "worlds" / f"paper_example{example}.yaml"
    code, _, stderr, out = run_sim(
        tmp_path, str(mission), "--world", str(world), "--model", "full",
        "--autopilot", autopilot, "--no-rrd",
    )
    assert code == 0, stderr
    return json.loads((out / "summary.json").read_text(encoding="utf-8")), out


@pytest.mark.parametrize(("example", "autopilot"), [(1, "px4"), (2, "ardupilot")])
def test_same_seed_gives_the_same_flight_exactly(
    tmp_path: Path, example: int, autopilot: str
) -> None:
    """Two runs of ``geoavoid sim``: summary.json equal in every field but the wall times
    (exact equality), the truth equal row for row from the tracking start to the scored end."""
    first = FLIGHTS.get((example, autopilot)), OUTS.get((example, autopilot))
    if first[0] is None or first[1] is None:  # this test alone: fly the first run here
        first = fly_example(tmp_path / "first", example, autopilot)
    summary_a, out_a = first
    summary_b, out_b = fly_example(tmp_path / "second", example, autopilot)
    assert without_wall(summary_a) == without_wall(summary_b)
    assert summary_a["success"] is True
    t0_a, columns_a, text_a = tracked_truth(out_a)
    t0_b, columns_b, text_b = tracked_truth(out_b)
    # the mission began on a whole second of autopilot time (start_align_ms 1000), so tracking
    # starts on the same timeline: a whole number of seconds apart
    for out in (out_a, out_b):
        (t_load,) = [t for t, event in serve_stats(out)["events"] if event == "LOADING"]
        assert round(t_load * 1e3) % 1000 == 0, t_load
    assert round((t0_a - t0_b) * 1e3) % 1000 == 0
    n = len(columns_a["t_s"])
    assert n >= 200 * summary_a["flight_time_s"]  # a row every 5 ms of the flight
    assert len(columns_b["t_s"]) == n
    for name, values in columns_a.items():
        np.testing.assert_array_equal(values, columns_b[name], err_msg=name)
    assert text_a == text_b
