"""What the service takes from the autopilot's own judgement of its estimate (PX4's
ESTIMATOR_STATUS): the arrival tolerance follows its horizontal accuracy, and a start waits
for a settled estimate. A real service on a loopback socket, fed real pymavlink messages."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.service.app import build_service
from geoavoid_mav.service.config import ServiceConfig
from geoavoid_mav.service.tuning import ARRIVE_TOL_MAX_M
from tests.tools.net import free_udp_port

pytestmark = [pytest.mark.integration]

ESTIMATOR_POS_HORIZ_ABS = mavlink.ESTIMATOR_POS_HORIZ_ABS


def _estimator_status(pos_horiz_accuracy_m: float) -> mavlink.MAVLink_message:
    """ESTIMATOR_STATUS as PX4 (system 1, component 1) sends it, encoded and parsed back."""
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = mavlink.MAVLink_estimator_status_message(
        0, 895, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, pos_horiz_accuracy_m, 0.1
    )
    return mavlink.MAVLink(None).parse_char(msg.pack(encoder))


def test_arrival_tolerance_follows_the_estimates_reported_accuracy() -> None:
    """PX4 rates its estimate at ~0.29 m: arrival is judged no tighter than that (GA_ARR_TOL
    0.1 m otherwise), at most ARRIVE_TOL_MAX_M; small changes leave the parameters alone."""
    port = free_udp_port()
    service = build_service(ServiceConfig(), url=f"udpin:127.0.0.1:{port}")
    try:
        service.flight.retune()
        gparams = service.flight.tuning.guidance
        assert gparams is not None
        base_m = service.params.value("GA_ARR_TOL")
        assert gparams.arrive_tol_m == pytest.approx(base_m)
        service.handle(_estimator_status(0.29), 0.0)
        assert service.flight.tuning.guidance.arrive_tol_m == pytest.approx(0.29)
        service.handle(_estimator_status(0.31), 0.0)  # under ARRIVE_TOL_STEP_M: kept
        assert service.flight.tuning.guidance.arrive_tol_m == pytest.approx(0.29)
        service.handle(_estimator_status(3.0), 0.0)  # too poor: capped
        assert service.flight.tuning.guidance.arrive_tol_m == pytest.approx(ARRIVE_TOL_MAX_M)
        service.flight.retune()  # a rebuild (a mission start) keeps the widened tolerance
        assert service.flight.tuning.guidance.arrive_tol_m == pytest.approx(ARRIVE_TOL_MAX_M)
        service.handle(_estimator_status(0.02), 0.0)  # better than GA_ARR_TOL: GA_ARR_TOL
        assert service.flight.tuning.guidance.arrive_tol_m == pytest.approx(base_m)
        service.handle(_estimator_status(math.nan), 0.0)
        assert service.flight.tuning.guidance.arrive_tol_m == pytest.approx(base_m)
    finally:
        service.link.close()


def _estimator_flags(flags: int, accuracy_m: float = 0.29) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_estimator_status_message(
        0, flags, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, accuracy_m, 0.1
    )


def _start_answer(service, autopilot) -> tuple[str, list[str]]:
    """MISSION_START to the service: (its COMMAND_ACK result name, its STATUSTEXTs)."""
    autopilot.send(
        mavlink.MAVLink_command_long_message(
            1, 191, mavlink.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )
    deadline = time.monotonic() + 3.0
    result, texts = "", []
    while not result and time.monotonic() < deadline:
        for msg in service.link.recv(0.05):
            service.handle(msg, time.monotonic())
        for msg in autopilot.recv(0.05):
            if msg.get_type() == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_MISSION_START:
                result = mavlink.enums["MAV_RESULT"][msg.result].name
            elif msg.get_type() == "STATUSTEXT":
                texts.append(msg.text)
    return result, texts


def _send_all(service, autopilot, *msgs: mavlink.MAVLink_message) -> None:
    for msg in msgs:
        autopilot.send(msg)
    got: list = []
    deadline = time.monotonic() + 3.0
    while len(got) < len(msgs) and time.monotonic() < deadline:
        got.extend(service.link.recv(0.05))
    assert len(got) == len(msgs), got
    for msg in got:
        service.handle(msg, time.monotonic())


def test_a_start_waits_for_a_settled_estimate_when_the_autopilot_reports_one() -> None:
    port = free_udp_port()
    service = build_service(ServiceConfig(), url=f"udpin:127.0.0.1:{port}")
    autopilot = MavlinkLink.open(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    heartbeat = mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_STANDBY, 3
    )
    settled = 0x37F  # what PX4 SIH reports once it flies on GPS
    try:
        # No ESTIMATOR_STATUS at all (ArduPilot, our personalities): not judged on it.
        _send_all(service, autopilot, heartbeat)
        result, texts = _start_answer(service, autopilot)
        assert not any("estimate" in t for t in texts), texts
        # No absolute horizontal position yet: refused, saying which flag is missing.
        _send_all(service, autopilot, _estimator_flags(settled & ~ESTIMATOR_POS_HORIZ_ABS))
        result, texts = _start_answer(service, autopilot)
        assert result == "MAV_RESULT_TEMPORARILY_REJECTED"
        assert any("estimate not settled" in t for t in texts), texts
        # A GPS glitch, or an accuracy beyond ESTIMATE_ACCURACY_MAX_M: refused too.
        for status in (_estimator_flags(settled | 1024), _estimator_flags(settled, 1.5)):
            _send_all(service, autopilot, status)
            result, texts = _start_answer(service, autopilot)
            assert result == "MAV_RESULT_TEMPORARILY_REJECTED"
            assert any("estimate not settled" in t for t in texts), texts
        # Settled: the estimate no longer stands in the way (the start is judged on the rest).
        _send_all(service, autopilot, _estimator_flags(settled, 0.29))
        result, texts = _start_answer(service, autopilot)
        assert result, "no COMMAND_ACK"
        assert not any("estimate" in t for t in texts), texts
    finally:
        service.link.close()
        autopilot.close()
