"""The service's pre-flight check of the autopilot's offboard-loss timeout, and the NO_PROGRESS
stop, over real UDP against ``geoavoid sitl --lockstep`` (both personalities) and a real
``geoavoid serve`` (the rig of tests/test_service_harness.py).

- GA_LOSS_T_SET = 1 (default): the autopilot's COM_OF_LOSS_T (PX4, 1 s) / GUID_TIMEOUT
  (ArduPilot, 3 s) is above GA_LOSS_T_MAX (0.5 s), so the service sets it to 0.5 s in LOADING,
  confirmed by the PARAM_VALUE echo, says so, and flies; the autopilot reports 0.5 s after.
- GA_LOSS_T_SET = 0: the start is refused with a STATUSTEXT naming the parameter, the machine
  stops (``preflight refused``, GA_STOP 15) before arming, and the parameter is untouched; with
  the parameter lowered by hand, the next start passes the check without a set.
- NO_PROGRESS: with GA_PROG_STEP 5 m and GA_NOPROG_T 1 s no flight can progress fast enough,
  so the guidance stops it about 1 s into tracking; the service tells this apart from a
  blocked target in its STATUSTEXT, GA_STOP (14) and its stats' ``stop_reason``.
"""

from __future__ import annotations

import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.service.machine import StopReason
from geoavoid_mav.service.telemetry import STOP_NUMBERS
from tests.tools.configs import MISSION1, WORLD1
from tests.tools.rig import Rig, fly_until_tracking

LOSS_PARAM = {"px4": "COM_OF_LOSS_T", "ardupilot": "GUID_TIMEOUT"}
LOSS_DEFAULT_S = {"px4": 1.0, "ardupilot": 3.0}
LOSS_MAX_S = 0.5  # GA_LOSS_T_MAX's default


def autopilot_param(rig: Rig, name: str) -> float:
    """PARAM_REQUEST_READ to the autopilot (1/1) from the ground; the value it reports."""
    msg = mavlink.MAVLink_param_request_read_message(1, 1, name.encode(), -1)
    for _attempt in range(5):
        rig.ground.send(msg)
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            for reply in rig.pump(0.1):
                if (reply.get_type() == "PARAM_VALUE" and reply.get_srcComponent() == 1
                        and reply.param_id == name):
                    return float(reply.param_value)
    raise AssertionError(f"the autopilot did not answer PARAM_REQUEST_READ {name}")


def set_autopilot_param(rig: Rig, name: str, value: float) -> None:
    msg = mavlink.MAVLink_param_set_message(1, 1, name.encode(), value,
                                            mavlink.MAV_PARAM_TYPE_REAL32)
    for _attempt in range(5):
        rig.ground.send(msg)
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            for reply in rig.pump(0.1):
                if (reply.get_type() == "PARAM_VALUE" and reply.get_srcComponent() == 1
                        and reply.param_id == name):
                    assert reply.param_value == pytest.approx(value)
                    return
    raise AssertionError(f"the autopilot did not answer PARAM_SET {name}")


def ga_stop_values(rig: Rig) -> list[float]:
    return [float(m.value) for m in rig.named if m.name == "GA_STOP"]


def _abort(rig: Rig) -> dict[str, Any]:
    rig.command(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, (0.0,))
    rig.wait_text(r"geoavoid: STOPPED", 30.0)
    return rig.stop_service()


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_long_offboard_loss_timeout_is_set_to_the_bound_before_arming(
    rig_factory, autopilot: str
) -> None:
    rig = rig_factory(autopilot, WORLD1)
    name = LOSS_PARAM[autopilot]
    rig.start_up()
    assert autopilot_param(rig, name) == pytest.approx(LOSS_DEFAULT_S[autopilot])
    rig.upload(MISSION1)
    rig.start()
    text = rig.wait_text(rf"geoavoid: {name} set to", 30.0)
    assert text == f"geoavoid: {name} set to 0.5 s"
    rig.wait_text(r"geoavoid: TAKING_OFF", 60.0)  # the flight goes on after the check
    assert autopilot_param(rig, name) == pytest.approx(LOSS_MAX_S)
    stats = _abort(rig)
    rig.close()
    events = [e for _, e in stats["events"]]
    # The check ended before arming: its event comes before ARMING.
    assert events.index(f"preflight {name} 0.5") < events.index("ARMING")
    assert stats["reason"] == "aborted"


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_without_leave_to_set_it_the_start_is_refused_naming_the_parameter(
    rig_factory, autopilot: str
) -> None:
    rig = rig_factory(autopilot, WORLD1, config={"guidance": {"offboard_loss_set": 0}})
    name = LOSS_PARAM[autopilot]
    default = LOSS_DEFAULT_S[autopilot]
    rig.start_up()
    rig.upload(MISSION1)
    rig.start()
    refused = rig.wait_text(r"geoavoid: start refused", 30.0)
    assert refused == f"geoavoid: start refused: {name} {default:g} s > 0.5 s"
    rig.wait_text(r"geoavoid: STOPPED \(preflight refused\)", 10.0)
    deadline = time.monotonic() + 5.0
    # GA_STOP goes with every phase change (LOADING's says 0): wait for the one sent with
    # STOPPED, right behind its STATUSTEXT, which may still be unread when that text is seen.
    while (ga_stop_values(rig) or [0.0])[-1] == 0.0 and time.monotonic() < deadline:
        rig.pump(0.1)
    assert ga_stop_values(rig)[-1] == STOP_NUMBERS[StopReason.PREFLIGHT_REFUSED]
    assert autopilot_param(rig, name) == pytest.approx(default)  # untouched
    heartbeat = rig.mode_heartbeat()
    assert not heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    # Lowered by hand below the bound: the next start passes without a set.
    set_autopilot_param(rig, name, 0.4)
    rig.start()
    rig.wait_text(r"geoavoid: ARMING", 30.0)
    stats = _abort(rig)
    rig.close()
    events = [e for _, e in stats["events"]]
    assert f"preflight refused: {name} {default:g} s > 0.5 s" in events
    assert "preflight " + name + " 0.4" in events
    assert not [t for _, t in rig.texts if "set to" in t]
    assert events.index("ARMING") > events.index("preflight " + name + " 0.4")


def test_no_progress_stops_with_its_own_reason(rig_factory) -> None:
    rig = rig_factory("px4", WORLD1, config={
        "guidance": {"progress_step_m": 5.0, "no_progress_s": 1.0}})
    fly_until_tracking(rig, MISSION1)
    blocked = rig.wait_text(r"geoavoid: guidance BLOCKED", 30.0)
    assert blocked == "geoavoid: guidance BLOCKED (no progress)"
    rig.wait_text(r"geoavoid: STOPPED \(no progress\)", 10.0)
    deadline = time.monotonic() + 5.0
    while STOP_NUMBERS[StopReason.NO_PROGRESS] not in ga_stop_values(rig):
        assert time.monotonic() < deadline, ga_stop_values(rig)
        rig.pump(0.1)
    stats = rig.stop_service()
    rig.close()
    assert stats["reason"] == "no progress"
    assert stats["stop_reason"] == "NO_PROGRESS"
    t_track = float(stats["tracking_start_t_s"])
    t_stop = rig.event_time("STOPPED")
    # 1 s without a 5 m fall of the distance to go (at most 2 m/s x 1 s): stopped then.
    assert 0.9 <= t_stop - t_track <= 2.0, (t_track, t_stop)
    assert not [t for _, t in rig.texts if "target blocked" in t]
