"""The service's log lines (journald priorities, rate limits) and its AUTO warning.

Unit: the formatter's ``<N>`` prefixes and the rate limit. Integration: a real ``geoavoid
serve`` under ``JOURNAL_STREAM`` (as systemd runs it) with a stand-in autopilot on real UDP
(pymavlink encoding, the ArduPilot and PX4 HEARTBEAT mode words of geoavoid_mav.mavlink.modes):
the bundled SITL refuses AUTO (it does not emulate missions), so the HEARTBEATs a flight
controller sends in AUTO come from the test. Engaging AUTO must bring one CRITICAL STATUSTEXT at
once (the uploaded mission is plain NAV_WAYPOINT items: AUTO flies it without avoidance), and
the journal lines must carry the priorities journald reads.
"""

from __future__ import annotations

import io
import logging
import os
import signal
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.logsetup import ProjectFormatter, RateLimit, configure, get_logger
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.mavlink.modes import FlightMode, mode_table
from tests.tools.net import LOOPBACK, free_udp_port
from tests.tools.processes import REPO_ROOT

AUTO_TEXT = "geoavoid: AUTO flies the mission WITHOUT avoidance"


def _record(level: int, msg: str, name: str = "geoavoid.serve") -> logging.LogRecord:
    return logging.LogRecord(name, level, __file__, 1, msg, None, None)


@pytest.mark.unit
@pytest.mark.parametrize(
    ("level", "prefix"),
    [(logging.CRITICAL, "<2>"), (logging.ERROR, "<3>"), (logging.WARNING, "<4>"),
     (logging.INFO, "<6>"), (logging.DEBUG, "<7>")],
)
def test_journal_lines_carry_the_syslog_priority(level: int, prefix: str) -> None:
    line = ProjectFormatter(journal=True).format(_record(level, "STOPPED (position stale)"))
    assert line == f"{prefix}geoavoid serve: STOPPED (position stale)"
    plain = ProjectFormatter(journal=False).format(_record(level, "x\ny"))
    assert plain.endswith(f"{logging.getLevelName(level)} geoavoid serve: x\ny")
    assert not plain.startswith("<")


@pytest.mark.unit
def test_repeating_warnings_are_rate_limited_and_counted() -> None:
    now = [0.0]
    limit = RateLimit(period_s=10.0, clock=lambda: now[0])
    passed = []
    for i in range(100):  # 100 identical warnings over 20 s
        now[0] = i * 0.2
        record = _record(logging.WARNING, "rx dropped %s")
        if limit.filter(record):
            passed.append(record.msg)
    assert passed == ["rx dropped %s", "rx dropped %s (49 similar suppressed)"]
    # INFO and CRITICAL are never held back, and another template has its own budget.
    assert all(limit.filter(_record(logging.INFO, "rx dropped %s")) for _ in range(5))
    assert all(limit.filter(_record(logging.CRITICAL, "heartbeat lost")) for _ in range(5))
    assert limit.filter(_record(logging.WARNING, "guidance params refused: %s"))
    # A line its caller paces already passes every time.
    paced = _record(logging.WARNING, "rx dropped %s")
    paced.geoavoid_paced = True
    assert limit.filter(paced)


@pytest.mark.unit
def test_configure_replaces_its_handler_and_honours_the_level() -> None:
    stream = io.StringIO()
    configure("warning", stream)
    configure("warning", stream)  # called again: still one handler, one line per record
    log = get_logger("serve")
    log.info("not shown")
    log.warning("shown")
    assert stream.getvalue().count("geoavoid serve: shown") == 1
    assert "not shown" not in stream.getvalue()
    configure("info")  # back to the default for the other tests


def _heartbeat(autopilot: int, mode: FlightMode, armed: bool) -> mavlink.MAVLink_message:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, autopilot, base, mode_table(autopilot).to_custom[mode],
        mavlink.MAV_STATE_ACTIVE, 3,
    )


def _texts(
    link: MavlinkLink, seconds: float, beat: mavlink.MAVLink_message
) -> list[tuple[int, str]]:
    out: list[tuple[int, str]] = []
    deadline = time.monotonic() + seconds
    next_beat = 0.0
    while time.monotonic() < deadline:
        if time.monotonic() >= next_beat:
            link.send(beat)  # the autopilot's 1 Hz HEARTBEAT (faster here: quicker test)
            next_beat = time.monotonic() + 0.2
        for msg in link.recv(0.05):
            if msg.get_type() == "STATUSTEXT":
                out.append((int(msg.severity), str(msg.text)))
    return out


@pytest.mark.integration
@pytest.mark.parametrize("autopilot", [mavlink.MAV_AUTOPILOT_PX4], ids=["px4"])
def test_auto_engaged_is_told_at_once_and_the_journal_has_priorities(autopilot: int) -> None:
    # PX4's AUTO.MISSION word here; ArduPilot's AUTO against the real ArduCopter:
    # tests/test_auto_warning_arducopter.py.
    port = free_udp_port()
    env = {k: v for k, v in os.environ.items() if k != "GEOAVOID_CONFIG"}
    env.update(PYTHONPATH=str(REPO_ROOT), JOURNAL_STREAM="8:12345", PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "geoavoid_mav", "serve", "--connect", f"udpin:{LOOPBACK}:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO_ROOT,
    )
    try:
        with MavlinkLink.open(f"udpout:{LOOPBACK}:{port}", source_system=1,
                              source_component=1) as autopilot_link:
            guided = _heartbeat(autopilot, FlightMode.GUIDED, armed=False)
            texts = []
            deadline = time.monotonic() + 60.0
            while not any("autopilot link up" in t for _, t in texts):
                assert time.monotonic() < deadline, texts
                assert proc.poll() is None
                texts += _texts(autopilot_link, 0.5, guided)
            assert not any("AUTO" in t for _, t in texts)  # GUIDED is not AUTO
            auto = _heartbeat(autopilot, FlightMode.MISSION, armed=True)
            seen = _texts(autopilot_link, 2.0, auto)  # ten AUTO heartbeats
            warnings = [(sev, t) for sev, t in seen if t == AUTO_TEXT]
            assert warnings == [(mavlink.MAV_SEVERITY_CRITICAL, AUTO_TEXT)]  # once, at once
            # Back to GUIDED and into AUTO again: told again.
            _texts(autopilot_link, 0.6, guided)
            again = _texts(autopilot_link, 0.6, auto)
            assert [t for _, t in again if t == AUTO_TEXT] == [AUTO_TEXT]
        time.sleep(4.5)  # no more messages: the link is declared lost after 2.5 s of silence
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    lines = err.splitlines()
    name = "ardupilot" if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA else "px4"
    assert f"<6>geoavoid serve: autopilot {name} found" in lines
    assert "<6>geoavoid serve: autopilot link up" in lines
    assert lines.count("<2>geoavoid serve: AUTO flies the mission WITHOUT avoidance") == 2
    assert any(ln.startswith("<2>geoavoid serve: autopilot link lost") for ln in lines), lines
    assert any(ln.startswith("<6>geoavoid serve: config ") for ln in lines)
    assert all(ln.startswith("<") for ln in lines), lines  # every line has its priority
    assert "geoavoid serve: stats " in out  # the exit line stays on stdout
