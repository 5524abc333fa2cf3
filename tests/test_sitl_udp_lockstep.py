"""Lockstep: a client answering every LOCAL_POSITION_NED drives the SITL's clock.

The client plays the service's part of the contract: each LOCAL_POSITION_NED stamped T is
answered with one SET_POSITION_TARGET_LOCAL_NED stamped T, and its commands are sent at fixed
simulated times, just before that answer. Two runs of the same sequence must write the same
truth, bit for bit; the simulated-seconds-per-wall-second figure is printed (run with -s).

As the companion (system 1, component 191) the client answers outside the setpoint stream with
NAMED_VALUE_FLOAT ``GA_PHASE`` stamped T (IDLE, arming, take-off), and sends its commands just
after that answer: the SITL holds them to the next LOCAL_POSITION_NED, so the arming lands on
the same step every run.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.truth import read_truth
from tests.tools.ground_client import GroundClient
from tests.tools.net import free_udp_port
from tests.tools.processes import geoavoid

END_MS = 10_000
TIMEOUT_S = 2.0
WORLD = (
    "home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}\n"
    "start: {x: 1.0, y: 2.0, yaw_deg: 35.54}\n"
    "obstacles:\n"
    "  - {id: O1, x: 6.5, y: 4.0, radius_m: 1.0}\n"
    "  - {id: M1, x: -3.0, y: 0.0, radius_m: 0.5, vx: 0.25, vy: 0.1}\n"
    "sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0, noise_std_m: 0.02}\n"
    "seed: 7\n"
)


def fly_lockstep(tmp_path: Path, name: str, autopilot: str = "ardupilot", *,
                 companion: bool = False, pipeline: bool = False) -> dict[str, float]:
    """One scripted lockstep flight; returns timing figures. Truth in tmp_path/name.

    ``companion``: the client is component 191, answers with GA_PHASE until the setpoints start
    at 5 s, and sends each command after its answer instead of before it. ``pipeline``: the
    SITL runs ``--lockstep-pipeline`` (each answer applied one period later)."""
    world = tmp_path / "world.yaml"
    world.write_text(WORLD)
    port = free_udp_port()
    client = GroundClient(port, system=1, component=191) if companion else GroundClient(port)

    def answer(t_ms: int, sp: tuple[float, ...]) -> None:
        if companion and t_ms < 5000:
            client.conn.mav.named_value_float_send(t_ms, b"GA_PHASE", 1.0)
        else:
            client.setpoint(t_ms, *sp)

    # a generous wall-clock timeout: on a loaded machine a client stall of 0.2 s would let the
    # SITL advance without the answer (by design), and this test wants the answer every time
    proc = geoavoid("sitl", "--lockstep", *(["--lockstep-pipeline"] if pipeline else []),
                    "--lockstep-timeout", str(TIMEOUT_S),
                    "--autopilot", autopilot, "--world", str(world),
                    "--out", f"udpout:127.0.0.1:{port}", "--truth", str(tmp_path / name))
    # the setpoint stamped 0 that starts the flight already answers LOCAL_POSITION_NED 0, so
    # the first period whose answer the SITL waits for is 20 ms
    script = {
        20: (mavlink.MAV_CMD_DO_SET_MODE, 1, 4),
        200: (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1),
        400: (mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0),
    }
    figures: dict[str, float] = {}
    try:
        client.wait("HEARTBEAT", timeout_s=30.0)
        # the first message starts the SITL clock; an answer stamped 0 starts the lockstep
        answer(0, (0.0, 0.0))
        wall_start: float | None = None
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            msg = client.recv(0.5)
            if msg is None or msg.get_type() != "LOCAL_POSITION_NED":
                continue
            t = int(msg.time_boot_ms)
            if t == 5000:
                wall_start = time.monotonic()
            if t >= END_MS:
                assert wall_start is not None
                figures["lockstep_sim_s_per_wall_s"] = 5.0 / (time.monotonic() - wall_start)
                break
            if t in script and not companion:
                client.send_command(*script.pop(t))
            if t < 5000:
                sp = (0.0, 0.0, 0.0, 0.0)
            elif t < 7500:
                sp = (1.0, 0.0, 0.0, 0.2)  # north, turning clockwise
            else:
                sp = (0.0, -0.8, -0.3, 0.0)  # west, climbing
            answer(t, sp)
            if t in script and companion:
                client.send_command(*script.pop(t))
        else:
            raise AssertionError("lockstep flight did not reach its end in 120 s wall")
        assert not script, f"commands never sent: {script}"
        acks = [m for m in client.seen if m.get_type() == "COMMAND_ACK"]
        assert [a.result for a in acks] == [0, 0, 0]
        assert not [t for t in client.texts() if t.startswith("Lockstep")]
        # the client falls silent: the SITL waits one timeout, then free-runs (no hang)
        t_silent = client.wait("LOCAL_POSITION_NED").time_boot_ms
        wall = time.monotonic()
        later = client.wait("LOCAL_POSITION_NED",
                            lambda m: m.time_boot_ms >= t_silent + 2000, timeout_s=10.0)
        figures["silent_wall_s_for_2_sim_s"] = time.monotonic() - wall
        assert later.time_boot_ms >= t_silent + 2000
        # (the pipeline finds the last answer, to END_MS, missing one period later)
        silent_ms = END_MS + (20 if pipeline else 0)
        assert [t for t in client.texts() if t.startswith("Lockstep")] == [
            f"Lockstep: no answer for {silent_ms} ms, free-running"]
    finally:
        rc = proc.stop()
        client.close()
    assert rc == 0, "\n".join(proc.lines[-20:])
    return figures


@pytest.mark.parametrize("pipeline", [False, True], ids=["plain", "pipeline"])
@pytest.mark.parametrize("companion", [False, True], ids=["setpoints", "companion"])
def test_lockstep_is_deterministic_and_paced_by_the_client(
    tmp_path: Path, companion: bool, pipeline: bool
) -> None:
    first = fly_lockstep(tmp_path, "a.csv", companion=companion, pipeline=pipeline)
    second = fly_lockstep(tmp_path, "b.csv", companion=companion, pipeline=pipeline)
    print(f"\nlockstep figures: {first} / {second}")
    a = read_truth(tmp_path / "a.csv")
    b = read_truth(tmp_path / "b.csv")
    n = int(np.count_nonzero(a.columns["t_s"] <= END_MS / 1000.0))
    assert n >= END_MS // 5 - 1  # a row every 5 ms
    assert n <= len(b)
    for column, values in a.columns.items():
        np.testing.assert_array_equal(values[:n], b.columns[column][:n], err_msg=column)
    for column, values in a.text.items():
        assert values[:n] == b.text[column][:n], column
    # and it flew the script: took off, went north while turning, then west while climbing
    t = a.columns["t_s"][:n]
    i5, i75, i10 = (int(np.searchsorted(t, s)) for s in (5.0, 7.5, 9.99))
    assert a.columns["z_m"][i5] == pytest.approx(3.0, abs=0.2)
    assert a.columns["y_m"][i75] - a.columns["y_m"][i5] == pytest.approx(2.1, abs=0.4)
    assert a.columns["x_m"][i10] < a.columns["x_m"][i75] - 1.0
    assert a.columns["z_m"][i10] > a.columns["z_m"][i75] + 0.3
    assert a.columns["psi_rad"][i75] < a.columns["psi_rad"][i5] - 0.3  # clockwise
    assert a.text["mode"][i10] == "GUIDED"
    # the arming sent at 200 ms lands on the step after 200 ms (before its answer) or, from
    # the companion after its answer, is held to the next LOCAL_POSITION_NED (220 ms); the
    # pipeline handles every answer, and what came with it, one period (20 ms) later
    armed_t = t[int(np.argmax(a.columns["armed"][:n] > 0))]
    delay_s = 0.02 if pipeline else 0.0
    assert armed_t == pytest.approx((0.225 if companion else 0.205) + delay_s, abs=1e-9)
    # the setpoint answering LOCAL_POSITION_NED T is in force from the step after T (plain)
    # or after T + 20 ms (pipeline) until the next one: its age at a row is 5..20 or 25..40 ms
    flying = (t >= 5.5) & (t <= 9.9)
    age_ms = np.round(t[flying] * 1000.0) - a.columns["sp_time_ms"][:n][flying]
    assert (age_ms.min(), age_ms.max()) == ((25, 40) if pipeline else (5, 20))
    # the moving obstacle waits at its t = 0 place: no companion said it started tracking
    # (world time, docs/sitl.md); the setpoint column is the ENU conversion
    assert a.obstacle_xy("M1")[i10] == pytest.approx((-3.0, 0.0))
    assert a.columns["sp_vy_mps"][i75 - 10] == pytest.approx(1.0)  # north is ENU +y
    assert a.columns["sp_omega_rad_s"][i75 - 10] == pytest.approx(-0.2)
    assert math.isclose(a.meta["control_rate_hz"], 200)
    assert [o["id"] for o in a.meta["obstacles"]] == ["O1", "M1"]
    # pacing: the lockstep did not crawl (a bench figure, not a target), and a silent
    # client cost one timeout, not one per period (then 2 s simulated free-run at 20x ~ 0.1 s)
    for figures in (first, second):
        assert figures["lockstep_sim_s_per_wall_s"] > 0.5
        assert figures["silent_wall_s_for_2_sim_s"] < TIMEOUT_S + 2.0

