"""Process faults of the service mid-flight, over real UDP with ``geoavoid sitl --lockstep`` and
``geoavoid serve`` as real subprocesses (the rig of tests/test_service_harness.py).

- SIGKILL of the service while it flies: no goodbye, the setpoints just stop. The autopilot's
  own offboard-loss fallback stops the vehicle (PX4: COM_OF_LOSS_T = 1 s, then hold; ArduPilot:
  GUIDED zeroes the velocity after GUID_TIMEOUT): truth speed < 0.2 m/s within a few seconds,
  no collision. Both fly with the offboard-loss timeout at 0.5 s, set by the service itself
  in its pre-flight check (GA_LOSS_T_MAX, GA_LOSS_T_SET; nothing is set by hand here): with
  ArduPilot's default 3 s the vehicle coasts on the last velocity for 6 m at 2 m/s, and a
  kill 1 s into example 1 put it into O1 (measured: 0.52 m from its centre; see
  docs/reliability.md).
- A service restarted after that comes back IDLE and never resumes the flight by itself: no
  setpoint and no command reaches the autopilot until a new MISSION_START.
- SIGTERM while flying: hold, then exit 0 within 2 s (measured).
"""

from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from tests.tools.configs import MISSION1, WORLD1
from tests.tools.notify import NotifyListener
from tests.tools.processes import geoavoid
from tests.tools.rig import FlightTruth, Rig, fly_until_tracking, is_hold, wait_hold

R_OB_M = 1.0
R_MC_M = 0.35
#: Autopilot seconds from the last setpoint to rest: the fallback's delay (0.5 s as the
#: service's pre-flight check sets it on both) plus braking from 2 m/s (about 1.5 s) plus
#: margin (PX4 brakes in its hold mode after the timeout, ArduPilot zeroes the velocity).
STOP_WITHIN_S = {"px4": 3.0, "ardupilot": 3.0}
LOSS_PARAM = {"px4": "COM_OF_LOSS_T", "ardupilot": "GUID_TIMEOUT"}


def _min_clearance_m(flight: FlightTruth) -> float:
    cols = flight.truth.columns
    x, y = cols["x_m"], cols["y_m"]
    out = math.inf
    for name in ("O1", "O2"):
        d = np.hypot(x - cols[f"{name}_x_m"], y - cols[f"{name}_y_m"])
        out = min(out, float(d.min()))
    return out


def _restart_service(rig: Rig) -> None:
    rig.service = geoavoid(
        "serve", "--config", str(rig.config_path),
        "--connect", f"udpin:127.0.0.1:{rig.service_port}",
    )
    rig.service_rc = None
    deadline = time.monotonic() + 40.0
    while time.monotonic() < deadline:
        if any(m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191
               for m in rig.pump(0.2)):
            return
    raise AssertionError("the restarted service was not heard:\n" + "\n".join(
        rig.service.drain()[-20:]))


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_sigkill_mid_flight_the_autopilot_stops_and_a_restart_stays_idle(
    rig_factory, autopilot: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The service's own word that it avoids, straight from it (its sd_notify STATUS, read by a
    # thread): heard over the ground link it came behind a queue of the SITL's telemetry, which
    # a loaded test process reads late while lockstep runs the flight several times faster
    # than real time, so the kill landed seconds further on, past O1.
    notify = NotifyListener(tmp_path / "notify.sock")
    monkeypatch.setenv("NOTIFY_SOCKET", str(notify.path))
    rig = rig_factory(autopilot, WORLD1)
    monkeypatch.delenv("NOTIFY_SOCKET")  # not for the restarted service
    fly_until_tracking(rig, MISSION1)
    # The killed service set the timeout before arming (it was 1 s / 3 s).
    rig.wait_text(rf"geoavoid: {LOSS_PARAM[autopilot]} set to 0.5 s", 1.0)
    # Killed while avoiding O1 (about 2.4 s into tracking): the worst moment to coast.
    notify.wait_count("STATUS=geoavoid: guidance AVOID", 1, timeout_s=60.0)
    rig.service.proc.send_signal(signal.SIGKILL)
    notify.close()
    assert rig.service.proc.wait(timeout=10.0) == -signal.SIGKILL
    rig.service.stop()
    heartbeat = wait_hold(rig) if autopilot == "px4" else rig.mode_heartbeat()
    # A new service on the same port: it must come back IDLE and stay silent.
    _restart_service(rig)
    restarted_wall = time.monotonic()
    while time.monotonic() - restarted_wall < 3.0:  # lockstep free-runs: many autopilot s
        rig.pump(0.1)
    after_restart = rig.mode_heartbeat()
    stats = rig.stop_service()
    flight = rig.close()
    cols = flight.truth.columns
    t = cols["t_s"]
    sp_ms = cols["sp_time_ms"]
    killed_sp_ms = float(np.nanmax(sp_ms))
    t_kill = killed_sp_ms / 1e3
    speed = np.hypot(cols["vx_mps"], cols["vy_mps"])
    # Killed mid-flight: under the service's control (offboard / GUIDED), and flying (it
    # slows while it swings round O1, so the speed at the very instant may be low).
    k_kill = min(int(np.searchsorted(t, t_kill)), t.size - 1)
    assert flight.truth.text["mode"][k_kill] in ("OFFBOARD", "GUIDED")
    assert float(speed[(t > t_kill - 2.0) & (t <= t_kill)].max()) > 1.0
    moving = np.flatnonzero((t >= t_kill) & (speed >= 0.2))
    at_rest_s = (float(t[moving[-1]]) if moving.size else t_kill) - t_kill
    x_kill = float(np.interp(t_kill, t, cols["x_m"]))
    print(f"\n{autopilot}: SIGKILL at t={t_kill:.2f} s, x={x_kill:.2f} m; at rest (< 0.2 m/s) "
          f"{at_rest_s:.2f} s later; min clearance {_min_clearance_m(flight):.2f} m; after restart "
          f"{stats['setpoints']} setpoints, phase {stats['phase']}")
    assert at_rest_s < STOP_WITHIN_S[autopilot]
    assert float(speed[-1]) < 0.2
    assert float(t[-1]) - t_kill > STOP_WITHIN_S[autopilot]  # the truth covers the stop
    assert _min_clearance_m(flight) >= R_OB_M + R_MC_M
    # The restarted service never flew: IDLE, no setpoint sent; the newest setpoint the
    # autopilot ever received is the killed service's.
    assert stats["phase"] == "IDLE"
    assert stats["setpoints"] == 0
    assert not math.isfinite(float(stats["tracking_start_t_s"] or math.nan))
    assert not [e for _, e in stats["events"] if e in ("LOADING", "ARMING", "FLYING")]
    modes = np.array(flight.truth.text["mode"])
    assert modes[-1] != "OFFBOARD"
    assert modes[-1] != "GUIDED" or autopilot == "ardupilot"
    if autopilot == "px4":
        assert is_hold(autopilot, heartbeat)
        assert is_hold(autopilot, after_restart)  # still in the autopilot's hold
    assert float(t[-1]) - t_kill > 3.0


def test_sigterm_mid_flight_holds_and_exits_within_2_s(rig_factory) -> None:
    rig = rig_factory("px4", WORLD1)
    fly_until_tracking(rig, MISSION1)
    began = time.monotonic()
    rig.service.proc.send_signal(signal.SIGTERM)
    rc = rig.service.proc.wait(timeout=10.0)
    took_s = time.monotonic() - began
    print(f"\nSIGTERM to exit: {took_s:.3f} s (rc {rc})")
    assert rc == 0
    assert took_s < 2.0 + 0.5  # the 2 s of the contract, plus interpreter exit on a busy box
    wait_hold(rig)
    stats = rig.stop_service()
    rig.close()
    assert stats["reason"] == "shutdown"
    assert stats["phase"] == "STOPPED"
