"""Every bench script runs at a tiny size and prints one JSON object with sane figures.

Timings on a shared machine vary by a large factor, so the checks here are on structure,
counts and ratios that only a broken script (or a lost vectorisation) would miss: the full
figures and their targets are in bench/README.md.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TIMEOUT_S = 300.0


def run_bench(name: str, *args: str) -> dict:
    proc = subprocess.run(
        [sys.executable, str(REPO / "bench" / name), *args],
        cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S, check=False,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, proc.stdout[-3000:]  # ONE JSON object, nothing else on stdout
    return json.loads(lines[0])


def _positive(value: float) -> bool:
    return math.isfinite(value) and value > 0.0


def test_bench_guidance_tiny() -> None:
    out = run_bench("bench_guidance.py", "--tiny")
    assert out["bench"] == "guidance"
    single = out["single_by_obstacles"]
    assert set(single) == {"1", "10", "100"}
    for figures in single.values():
        assert _positive(figures["perception_us"])
        assert _positive(figures["guidance_us"])
        # Each figure is rounded to 0.1 us on its own.
        total = figures["perception_us"] + figures["guidance_us"]
        assert abs(figures["total_us"] - total) <= 0.11
    batch = out["batch_m10_by_vehicles"]
    # Vectorised over vehicles: 1000 vehicles in one call cost far less than 1000 calls (N = 1
    # may take the core's scalar path, itself about 100 us on this machine). Judged on process
    # CPU time: on a loaded machine the wall figure of the long N = 1000 call includes the time
    # the process waited for a core (seen: 80-97 us wall against 9-13 us CPU per vehicle-step).
    assert batch["1000"]["per_vehicle_step_cpu_us"] < batch["1"]["per_vehicle_step_cpu_us"] / 3.0
    assert batch["1000"]["vehicle_steps_per_cpu_s"] > 3.0 * batch["1"]["vehicle_steps_per_cpu_s"]


def test_bench_batch_tiny() -> None:
    out = run_bench("bench_batch.py", "--tiny")
    assert out["bench"] == "batch"
    by_n = out["by_vehicles"]
    assert set(by_n) == {"1", "10", "100"}
    for figures in by_n.values():
        assert figures["sim_s"] == 0.2
        assert _positive(figures["vehicle_steps_per_s"])
    assert by_n["100"]["vehicle_steps_per_s"] > 10.0 * by_n["1"]["vehicle_steps_per_s"]


def test_bench_sitl_physics_tiny() -> None:
    out = run_bench("bench_sitl_physics.py", "--tiny")
    assert out["bench"] == "sitl_physics"
    assert _positive(out["scalar_rk4_step_us"])
    rates = out["batch_vehicle_steps_per_s"]
    assert rates["10000"] > 10.0 * rates["1"]


def test_bench_fullstack_tiny_sitl_alone() -> None:
    # The tiny `geoavoid sim` part costs ~25 s; test_batch_sim.py already flies the full stack.
    out = run_bench("bench_fullstack.py", "--tiny", "--skip-full", "--sitl-s", "2")
    assert out["bench"] == "fullstack"
    assert "sim_short" not in out
    alone = out["sitl_alone"]
    assert alone["sim_s"] == 2.0
    assert _positive(alone["realtime_factor"])


def test_bench_service_latency_two_seconds() -> None:
    out = run_bench("bench_service_latency.py", "--duration-s", "1.5", "--flood-hz", "2000")
    assert out["bench"] == "service_latency"
    for name in ("alone", "flooded"):
        window = out[name]
        # 50 Hz of setpoints for 1.5 s, each matched to its LOCAL_POSITION_NED.
        # (A starved service on a loaded machine answers fewer: 51 seen at load 5 in CI.)
        assert 20 <= window["samples"] <= 80, window
        assert 0.0 < window["latency_median_ms"] <= window["latency_p99_ms"]
        assert 15.0 < window["setpoint_period_median_ms"] < 25.0
    assert out["alone"]["flood_msgs_per_s"] == 0.0
    assert out["flooded"]["flood_msgs_per_s"] > 1000.0


def test_bench_links_tiny() -> None:
    # One lockstep flight over 30 % loss in bursts of 2 (about 25 s idle): the bench's
    # machinery (flags, summary, counts, the verdict) end to end.
    out = run_bench("bench_links.py", "--tiny")
    assert out["bench"] == "links"
    burst = out["scenarios"]["loss30_burst2"]
    assert burst["flags"] == "--link-loss 0.3 --link-burst 2"
    assert burst["flights"] == 1
    assert burst["collisions"] == 0
    (flight,) = out["flights"]
    assert flight["seed"] == 1
    assert flight["collided"] is False
    # Reached T, or stopped with its reason named: never a flight without an outcome.
    assert flight["success"] or (flight["final_phase"] == "STOPPED" and flight["stop_reason"]), (
        flight
    )
    assert burst["reached_T"] == int(flight["success"])
    assert burst["target_met"] is (burst["reached_T"] >= 0.95)  # one flight: it must arrive
