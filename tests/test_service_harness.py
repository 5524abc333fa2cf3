"""The service's own protocol tests on the rig of tests/tools/rig.py: parameters, commands,
sd_notify, a bad configuration and the telemetry rate it asks for.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.tools.configs import CONFIGS
from tests.tools.notify import NotifyListener
from tests.tools.processes import geoavoid
from tests.tools.rig import SERVICE


def test_service_comes_up_idle_and_serves_its_parameters(
    rig_factory, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """IDLE at start, never flies by itself; GA_* over the parameter protocol; commands ACKed;
    sd_notify READY=1 / WATCHDOG=1 / STOPPING=1 on a real unix datagram socket."""
    notify_path = tmp_path / "notify.sock"
    notify = NotifyListener(notify_path)  # read all along, as systemd does
    monkeypatch.setenv("NOTIFY_SOCKET", str(notify_path))
    monkeypatch.setenv("WATCHDOG_USEC", "1000000")  # ping every 0.5 s
    rig = rig_factory("px4", CONFIGS / "worlds" / "paper_example1.yaml")
    rig.start_up()
    # The whole list, each with the count and its index, through the autopilot's routing.
    rig.ground.send(mavlink.MAVLink_param_request_list_message(*SERVICE))
    values: dict[str, float] = {}
    deadline = time.monotonic() + 5.0
    count = None
    while time.monotonic() < deadline and (count is None or len(values) < count):
        for msg in rig.pump(0.1):
            if msg.get_type() == "PARAM_VALUE" and msg.get_srcComponent() == SERVICE[1]:
                values[msg.param_id] = msg.param_value
                count = msg.param_count
    assert count == len(values)
    assert values["GA_R_SAFE"] == pytest.approx(0.2)
    assert values["GA_K_AVOID"] == pytest.approx(10.0)
    # A set is answered with the value in force; an out-of-range one leaves it unchanged.
    assert rig.set_param("GA_K2", 0.8) == pytest.approx(0.8)
    assert rig.set_param("GA_K2", -3.0) == pytest.approx(0.8)
    # "Continue" is refused (the service never resumes a flight), pause (abort) is accepted.
    cont = rig.command(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, (1.0,))
    assert cont.result is not None
    assert cont.result.name == "DENIED"
    abort = rig.command(mavlink.MAV_CMD_DO_PAUSE_CONTINUE, (0.0,))
    assert abort.accepted
    unknown = rig.command(mavlink.MAV_CMD_NAV_LOITER_UNLIM)
    assert unknown.result is not None
    assert unknown.result.name == "UNSUPPORTED"
    # Still on the ground and disarmed two seconds later: nothing started by itself.
    time.sleep(0.5)
    heartbeat = rig.mode_heartbeat()
    assert not heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    # The loop pings every 0.5 s of wall time: wait for three (however slow the machine is)
    # rather than count what the test's own duration happened to allow.
    notify.wait_count("WATCHDOG=1", 3, timeout_s=30.0)
    rig.stop_service()
    assert rig.service_rc == 0
    assert rig.stats["phase"] == "IDLE"
    assert rig.stats["setpoints"] == 0
    lines = notify.close()
    assert "READY=1" in lines
    assert lines.count("WATCHDOG=1") >= 3
    assert lines[-1] == "STOPPING=1"
    assert any(line.startswith("STATUS=geoavoid: autopilot link up") for line in lines)


def test_bad_config_exits_2_naming_the_field(tmp_path: Path) -> None:
    path = tmp_path / "service.yaml"
    path.write_text("guidance_rate_hz: fast\n")
    proc = geoavoid("serve", "--config", str(path), "--connect", "udpin:127.0.0.1:0")
    rc = proc.proc.wait(timeout=60.0)
    proc.stop()
    assert rc == 2
    assert any(f"{path}:1: guidance_rate_hz" in line for line in proc.lines), proc.lines


def test_service_asks_for_its_rate_and_refuses_to_start_when_it_does_not_arrive(
    rig_factory,
) -> None:
    """MAV_CMD_SET_MESSAGE_INTERVAL at the guidance rate; a stream that falls short is reported
    and a start refused until it recovers."""
    rig = rig_factory(
        "ardupilot",
        CONFIGS / "worlds" / "paper_example1.yaml",
        config={"guidance_rate_hz": 25.0, "rate_check_s": 1.0},
    )
    rig.start_up()
    rig.wait_text(r"telemetry at 25 Hz", 20.0)
    # The SITL now streams LOCAL_POSITION_NED every 40 ms of its clock.
    stamps: list[int] = []
    deadline = time.monotonic() + 5.0
    while len(stamps) < 20 and time.monotonic() < deadline:
        stamps += [
            int(m.time_boot_ms) for m in rig.pump(0.1) if m.get_type() == "LOCAL_POSITION_NED"
        ]
    steps = np.diff(stamps)
    assert np.median(steps) == 40
    # Someone slows the position stream to 5 Hz: reported, and a start is refused.
    slow = rig.autopilot_command(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 2e5)
    )
    assert slow.accepted
    text = rig.wait_text(r"LOCAL_POS: [0-9.]+ Hz < 25 Hz", 20.0)
    assert float(text.split(": ")[2].split(" Hz")[0]) < 25.0 * 0.7
    refused = rig.command(mavlink.MAV_CMD_MISSION_START)
    assert refused.result is not None
    assert refused.result.name == "TEMPORARILY_REJECTED"
    rig.stop_service()
    assert rig.stats["phase"] == "IDLE"
