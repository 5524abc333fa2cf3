"""``geoavoid serve`` answers every LOCAL_POSITION_NED, in every phase (issues 3 and 5).

A hand-driven autopilot (pymavlink over real UDP on 127.0.0.1, system 1 component 1) sends
HEARTBEAT, ATTITUDE and LOCAL_POSITION_NED stamped T to a real ``geoavoid serve`` process and
reads what comes back: on the ground in IDLE, where a setpoint would abort ArduPilot's GUIDED
take-off, each LOCAL_POSITION_NED gets exactly one NAMED_VALUE_FLOAT ``GA_PHASE`` stamped T
(value 0 = IDLE), and no SET_POSITION_TARGET_LOCAL_NED at all.
"""

from __future__ import annotations

import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.service.machine import Phase
from geoavoid_mav.service.telemetry import PHASE_NUMBERS
from tests.tools.net import free_udp_port
from tests.tools.processes import geoavoid

STAMPS_MS = tuple(range(1000, 3000, 20))  # 100 positions at the 50 Hz of the SITL


def test_every_position_in_idle_gets_one_ga_phase_with_its_stamp() -> None:
    port = free_udp_port()
    service = geoavoid("serve", "--connect", f"udpin:127.0.0.1:{port}")
    autopilot = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{port}", source_system=1, source_component=1, dialect="ardupilotmega"
    )
    answers: dict[int, list[float]] = {}
    setpoints = 0

    def drain(timeout_s: float) -> None:
        nonlocal setpoints
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = autopilot.recv_match(blocking=True, timeout=0.01)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "SET_POSITION_TARGET_LOCAL_NED":
                setpoints += 1
            elif kind == "NAMED_VALUE_FLOAT" and msg.name == "GA_PHASE":
                answers.setdefault(int(msg.time_boot_ms), []).append(float(msg.value))

    try:
        heartbeat = (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                     mavlink.MAV_STATE_STANDBY)
        # the service learns the autopilot from its heartbeat; wait until it is listening
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not answers:
            autopilot.mav.heartbeat_send(*heartbeat)
            autopilot.mav.attitude_send(980, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
            autopilot.mav.local_position_ned_send(980, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            drain(0.2)
        assert answers, "\n".join(service.lines[-20:])
        answers.clear()
        for t_ms in STAMPS_MS:
            if t_ms % 1000 == 0:
                autopilot.mav.heartbeat_send(*heartbeat)
            autopilot.mav.attitude_send(t_ms, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
            autopilot.mav.local_position_ned_send(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            drain(0.01)
        drain(0.5)
    finally:
        rc = service.stop()
        autopilot.close()
    assert rc == 0, "\n".join(service.lines[-20:])
    # one answer per position, stamped with it, the IDLE phase number; never a setpoint
    assert sorted(answers) == list(STAMPS_MS)
    idle = float(PHASE_NUMBERS[Phase.IDLE])
    assert all(values == [idle] for values in answers.values()), answers
    assert setpoints == 0
