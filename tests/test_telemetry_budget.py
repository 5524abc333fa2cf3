"""The telemetry budget over real UDP: bench/bench_telemetry.py (SITL paced by the wall clock,
the service with the installed vehicle config, paper example 1 flown) must stay within 300 B/s
to the ground in flight, and send status at GA_TLM_HZ (2 Hz), not per position, in IDLE.

Rates are bytes per wall second of what reached the ground port; a loaded machine slows the
wall-paced SITL, which only lowers them (the 1 Hz heartbeats are the one wall-timed part), so
the upper bounds hold on a busy machine too.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.tools.processes import REPO_ROOT

pytestmark = [pytest.mark.flight, pytest.mark.slow]

NAMED_VALUE_FLOAT_GA_PHASE_BYTES = 28  # 12 header + CRC, 16 of payload (trailing zeros cut)


def test_bench_telemetry_idle_and_flight_within_budget() -> None:
    done = subprocess.run(
        [sys.executable, str(REPO_ROOT / "bench" / "bench_telemetry.py"), "--idle-s", "3"],
        capture_output=True, text=True, timeout=300, check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["bench"] == "telemetry"
    assert out["flight_completed"]
    assert 0 < out["flight_bps"] <= 300.0, out
    assert out["within_target"]
    # IDLE: GA_PHASE at 2 Hz (was one per LOCAL_POSITION_NED: 50 Hz, about 1 400 B/s).
    per_s = out["idle_by_message"].get("NAMED_VALUE_FLOAT", 0) / out["idle_s"]
    assert per_s <= 3 * NAMED_VALUE_FLOAT_GA_PHASE_BYTES, out
    assert out["idle_bps"] < 200.0, out
    # No setpoint reaches the ground: the SITL routes them (targeted) to the autopilot only.
    assert "SET_POSITION_TARGET_LOCAL_NED" not in out["flight_by_message"]
