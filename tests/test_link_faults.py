"""Whole flights over a faulty link: ``geoavoid sim --link-*`` as a real subprocess, which starts
the SITL and the service with the fault-injecting relay (sitl/netem.py) between them on
loopback UDP, and scores the SITL's truth.

- 20 % loss each way with 50 +/- 30 ms of delay: both paper examples still reach T with no
  collision (the SITL runs real-time, so the delay is a real latency the guidance flies with);
- the link cut for 6 s of simulated time, 5 s into tracking (longer than GA_RESUME_T, 3 s):
  the vehicle stops (the service's staleness failsafe holds it, the autopilot's offboard-loss
  hold stops it), nothing collides, the flight stays STOPPED when the link returns, and the
  summary says so (``stop_reason``, ``link_faults.cut_events``);
- a 2 s cut: held, then resumed from where the vehicle is, and T reached.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sitl.autopilot.truth import read_truth
from tests.tools.processes import REPO_ROOT, Process, geoavoid

CONFIGS = REPO_ROOT / "configs"
CLEARANCE_M = 1.0 + 0.35  # R_ob + R_mc: closer is a collision
FLIGHT_TIMEOUT_S = 240.0  # wall: interpreters, real-time take-off and flight on a loaded box


def _sim(out: Path, example: int, *flags: str) -> Process:
    return geoavoid(
        "sim", str(CONFIGS / "missions" / f"paper_example{example}.yaml"),
        "--world", str(CONFIGS / "worlds" / f"paper_example{example}.yaml"),
        "--no-rrd", "--out", str(out), *flags,
    )


def _finish(proc: Process, out: Path) -> tuple[int, dict[str, Any]]:
    rc = proc.proc.wait(timeout=FLIGHT_TIMEOUT_S)
    proc.stop()
    text = "\n".join(proc.lines)
    assert (out / "summary.json").is_file(), text
    return rc, json.loads((out / "summary.json").read_text(encoding="utf-8"))


def _assert_loss_rate(counters: dict[str, int], p: float) -> None:
    n = counters["received"]
    sigma = math.sqrt(n * p * (1.0 - p))
    assert abs(counters["dropped"] - n * p) <= 4.5 * sigma, counters
    assert counters["dropped"] + counters["forwarded"] == n


def test_both_paper_examples_succeed_with_20_percent_loss_and_50_ms_delay(tmp_path: Path) -> None:
    flags = ("--link-loss", "0.2", "--link-delay-ms", "50", "--link-jitter-ms", "30",
             "--seed", "1")
    outs = {example: tmp_path / f"example{example}" for example in (1, 2)}
    # Both at once: each is mostly waiting on the wall clock (real-time SITL).
    procs = {example: _sim(out, example, *flags) for example, out in outs.items()}
    results = {example: _finish(proc, outs[example]) for example, proc in procs.items()}
    for example, (rc, summary) in results.items():
        print(f"\nexample {example} over a lossy link: " + json.dumps(
            {k: summary[k] for k in ("success", "collided", "arrival_error_m", "flight_time_s",
                                      "wall_time_s", "total_wall_time_s", "stop_reason")}
            | {"min_distance_m": [o["min_distance_m"] for o in summary["obstacles"]]}
        ))
        assert rc == 0, summary
        assert summary["success"] is True
        assert summary["collided"] is False
        assert summary["arrival_error_m"] <= 0.2
        assert summary["stop_reason"] == "arrived"
        assert 0.0 < summary["wall_time_s"] < summary["total_wall_time_s"]
        for obstacle in summary["obstacles"]:
            assert obstacle["min_distance_m"] >= CLEARANCE_M, obstacle
        faults = summary["link_faults"]
        assert faults["loss"] == 0.2
        assert faults["delay_ms"] == 50.0
        for direction in ("to_service", "to_vehicle"):
            counters = faults[direction]
            assert counters["received"] > 500
            _assert_loss_rate(counters, 0.2)
            assert counters["delayed"] == counters["forwarded"]
            assert counters["overflow"] == 0
        # The spec's fields are all still there, in order, before the additive ones.
        keys = list(summary)
        assert keys[:13] == [
            "mission", "autopilot", "success", "collided", "reached_target", "arrival_error_m",
            "flight_time_s", "path_length_m", "vehicle_radius_m", "obstacles",
            "avoidance_episodes", "wall_time_s", "total_wall_time_s",
        ]


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_2_s_cut_mid_flight_is_held_then_resumed_to_t(tmp_path: Path, autopilot: str) -> None:
    # ArduPilot stays in GUIDED through the cut (GUID_TIMEOUT zeroes the velocity); the hold
    # request the service made as the cut began must not land after the resume.
    out = tmp_path / "cut2"
    rc, summary = _finish(
        _sim(out, 1, "--link-cut-at-s", "5", "--link-cut-s", "2", "--autopilot", autopilot), out
    )
    print("\ncut 2 s: " + json.dumps({k: summary[k] for k in (
        "success", "flight_time_s", "stop_reason", "final_phase")} | {"events": [
            e for e in summary["events"] if e["t_s"] is not None and e["t_s"] >= 0]}))
    assert rc == 0, summary
    assert summary["success"] is True
    assert summary["stop_reason"] == "arrived"
    for obstacle in summary["obstacles"]:
        assert obstacle["min_distance_m"] >= CLEARANCE_M, obstacle
    events = [(e["event"], e["t_s"]) for e in summary["events"]]
    names = [name for name, _ in events]
    held = names.index("HELD")
    assert names[held:held + 3] == ["HELD", "RESUMING", "FLYING"]
    assert any(name.startswith("resumed s ") for name in names)
    # Held from the pose last known before the cut (5 s), back within GA_RESUME_T of it.
    t_held, t_flying = events[held][1], events[held + 2][1]
    assert 4.4 <= t_held <= 7.1
    assert 7.0 <= t_flying <= 5.0 + 3.0 + 1.5  # the cut's end, plus the re-entry
    assert [(e["event"], e["t_s"]) for e in summary["link_faults"]["cut_events"]] == [
        ("cut on", 5.0), ("cut off", 7.0)
    ]


def test_a_6_s_cut_mid_flight_stops_the_vehicle(tmp_path: Path) -> None:
    out = tmp_path / "cut"
    rc, summary = _finish(
        _sim(out, 1, "--link-cut-at-s", "5", "--link-cut-s", "6", "--autopilot", "px4"), out
    )
    print("\ncut: " + json.dumps({k: summary[k] for k in (
        "success", "collided", "reached_target", "flight_time_s", "wall_time_s",
        "total_wall_time_s", "stop_reason", "final_phase")} | {"cut": summary["link_faults"]}))
    assert rc == 1  # not a success: it stopped short of T
    assert summary["success"] is False
    assert summary["reached_target"] is False
    assert summary["collided"] is False
    assert summary["final_phase"] == "STOPPED"
    # Which stream the service misses first is a race of wall time: both are the cut.
    assert summary["stop_reason"] in {"position stale", "attitude stale", "autopilot link lost"}
    faults = summary["link_faults"]
    assert [(e["event"], e["t_s"]) for e in faults["cut_events"]] == [
        ("cut on", 5.0), ("cut off", 11.0)
    ]
    # Both directions were cut: 6 s of the 50 Hz position stream at least, and setpoints.
    assert faults["to_service"]["cut"] >= 300
    assert faults["to_vehicle"]["cut"] > 0
    events = {e["event"]: e["t_s"] for e in summary["events"]}
    # In lockstep the service's clock is the autopilot's, which it reads from the messages: a cut
    # of autopilot time may pass in less wall time than its staleness limit, so it declares
    # the feeds stale either during the cut or on the first message after it; either way HELD
    # counts from the pose last known, and the first data back (11 s) is past GA_RESUME_T: the
    # flight stays STOPPED. What stopped the vehicle during the cut is the autopilot's own
    # offboard-loss hold (asserted on the truth below).
    assert 4.5 <= events["HELD"] <= 11.0 + 0.1
    assert events["HELD"] <= events["STOPPED"] <= 11.0 + 0.1
    assert "RESUMING" not in events
    assert "FLYING" in events
    # The truth: the autopilot went to its hold, and the vehicle came to rest near the cut.
    truth = read_truth(out / "truth.csv")
    speed = np.hypot(truth.columns["vx_mps"], truth.columns["vy_mps"])
    assert float(speed[-1]) < 0.2
    x, y = truth.columns["x_m"], truth.columns["y_m"]
    modes = np.array(truth.text["mode"])
    last_offboard = int(np.flatnonzero(modes == "OFFBOARD")[-1])
    assert modes[-1] == "AUTO.LOITER"
    # The autopilot left OFFBOARD within COM_OF_LOSS_T (0.5 s, set by the service's pre-flight
    # check) of the last setpoint it got, i.e. during the cut, not when the link came back.
    last_setpoint_s = float(truth.columns["sp_time_ms"][last_offboard]) / 1e3
    assert float(truth.columns["t_s"][last_offboard]) - last_setpoint_s <= 0.5 + 0.1
    # From leaving offboard to the end it moved only its braking distance (from 2 m/s).
    drift = math.hypot(float(x[-1] - x[last_offboard]), float(y[-1] - y[last_offboard]))
    assert drift < 1.5, drift
    for obstacle in summary["obstacles"]:
        assert obstacle["min_distance_m"] >= CLEARANCE_M, obstacle


def test_bad_link_flags_exit_2_naming_the_flag(tmp_path: Path) -> None:
    for flags, needle in (
        (("--link-loss", "1.5"), "--link-loss 1.5"),
        (("--link-delay-ms", "10", "--link-jitter-ms", "20"), "--link-jitter-ms"),
        (("--link-loss", "0.1", "--model", "kinematic"), "--model full"),
    ):
        proc = _sim(tmp_path / "bad", 1, *flags)
        rc = proc.proc.wait(timeout=60.0)
        proc.stop()
        text = "\n".join(proc.lines)
        assert rc == 2, text
        assert needle in text, text
        assert not (tmp_path / "bad" / "summary.json").exists()  # nothing flew
