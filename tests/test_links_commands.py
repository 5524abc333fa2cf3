"""Operator commands over a lossy link: resends with backoff until a deadline (COMMAND_LONG and
PARAM_SET), and a service that takes a repeated START or abort as the first (one flight).

Real UDP on 127.0.0.1 throughout; the stand-in peers (tests/test_mavlink_link.py) drop the first
requests on purpose, as a lossy radio would.
"""

from __future__ import annotations

import itertools
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ProtocolError
from geoavoid_mav.ground.transfer import set_service_param
from geoavoid_mav.mavlink.commands import (
    OPERATOR_POLICY,
    CommandResult,
    CommandSender,
    RetryPolicy,
)
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.service.app import build_service
from geoavoid_mav.service.config import ServiceConfig
from geoavoid_mav.service.machine import Phase
from tests.tools.net import free_udp_port
from tests.tools.standin import StandInAutopilot

pytestmark = [pytest.mark.integration]

Message = mavlink.MAVLink_message


def test_operator_policy_backs_off_and_gives_up_at_its_deadline(
    pair: tuple[MavlinkLink, StandInAutopilot],
) -> None:
    """On the sender's own clock: resends at 0.3, 0.75, 1.425 s, ... (x1.5, at most 1 s
    apart); TIMEOUT at the deadline even with retries left; confirmation counts up."""
    link, peer = pair
    peer.serve(lambda _msg: [])  # a radio that loses everything
    now = [0.0]
    policy = OPERATOR_POLICY.operator(timeout_s=4.0, retries=50)
    sender = CommandSender(link, policy=policy, clock=lambda: now[0])
    pending = sender.start(mavlink.MAV_CMD_MISSION_START, (0.0, 0.0), (1, 191))
    sends = [0.0]
    for step in range(1, 500):
        now[0] = step * 0.01
        before = pending.attempts
        sender.tick()
        if pending.attempts > before:
            sends.append(round(now[0], 2))
        if pending.done:
            break
    assert sends == [0.0, 0.3, 0.75, 1.43, 2.43, 3.43]
    assert pending.result is CommandResult.TIMEOUT
    assert now[0] == pytest.approx(4.0)  # the deadline, not the 50 retries
    deadline = time.monotonic() + 5.0
    while len(peer.received("COMMAND_LONG")) < 6 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert [m.confirmation for m in peer.received("COMMAND_LONG")] == [0, 1, 2, 3, 4, 5]


def test_param_set_resent_until_confirmed_then_refused_at_the_deadline() -> None:
    service = StandInAutopilot(component=191)
    link = MavlinkLink.open("udpin:127.0.0.1:0", source_system=255, source_component=190)
    service.dest = link.local_address
    seen: list[float] = []
    answering = [True]

    def lose_first_three(msg: Message) -> list[Message]:
        if msg.get_type() != "PARAM_SET":
            return []
        seen.append(time.monotonic())
        if len(seen) <= 3 or not answering[0]:
            return []
        return [service.mav.param_value_encode(
            msg.param_id.encode(), msg.param_value, mavlink.MAV_PARAM_TYPE_REAL32, 40, 3)]

    try:
        service.serve(lose_first_three)
        service.send(service.heartbeat())
        assert set_service_param(link, "GA_K3", 1.8) == pytest.approx(1.8)
        assert len(seen) == 4
        gaps = [b - a for a, b in itertools.pairwise(seen)]
        # Each resend waited at least its backoff (a loaded machine only makes them later).
        for gap, wait in zip(gaps, (0.3, 0.45, 0.675), strict=True):
            assert gap >= wait - 0.02, gaps
        # Never answered: refused when --timeout runs out, naming the tries and the time.
        seen.clear()
        policy = RetryPolicy(first_wait_s=0.2, backoff=1.5, max_wait_s=0.5, retries=100,
                             timeout_s=1.5)
        answering[0] = False
        started = time.monotonic()
        with pytest.raises(ProtocolError, match=r"GA_K1 = 0.8: no PARAM_VALUE .* tries in"):
            set_service_param(link, "GA_K1", 0.8, policy=policy)
        assert time.monotonic() - started >= 1.5
    finally:
        service.close()
        link.close()


def _run(service, until_s: float) -> threading.Thread:
    thread = threading.Thread(target=service.run, kwargs={"until_wall_s": until_s}, daemon=True)
    thread.start()
    return thread


def test_a_retried_start_or_abort_is_one_flight_and_one_stop() -> None:
    """START sent three times (its ACKs lost, say): three ACCEPTED, one LOADING; abort twice:
    two ACCEPTED, one STOPPED."""
    port = free_udp_port()
    service = build_service(ServiceConfig(), url=f"udpin:127.0.0.1:{port}")
    autopilot = MavlinkLink.open(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    # A ground station's packets, from its own ids and socket (the service reads them, and
    # answers the autopilot's pinned address, which routes the ACK on).
    ground = MavlinkLink.open(f"udpout:127.0.0.1:{port}", source_system=255,
                              source_component=190)
    acks: list[int] = []
    try:
        thread = _run(service, time.monotonic() + 30.0)
        heartbeat = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
            mavlink.MAV_STATE_STANDBY, 3,
        )
        t_ms = 1000
        script = {
            50: (mavlink.MAV_CMD_MISSION_START, 0), 55: (mavlink.MAV_CMD_MISSION_START, 1),
            60: (mavlink.MAV_CMD_MISSION_START, 2), 90: (mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 0),
            95: (mavlink.MAV_CMD_DO_PAUSE_CONTINUE, 1),
        }
        for tick in range(130):
            if tick % 50 == 0:
                autopilot.send(heartbeat)
            autopilot.send(mavlink.MAVLink_local_position_ned_message(
                t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            autopilot.send(mavlink.MAVLink_attitude_message(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            if tick in script:
                command, confirmation = script[tick]
                msg = mavlink.MAVLink_command_long_message(
                    1, 191, command, confirmation, 0, 0, 0, 0, 0, 0, 0)
                ground.send(msg)
            for msg in autopilot.recv(0.02):
                if msg.get_type() == "COMMAND_ACK" and msg.command in (
                    mavlink.MAV_CMD_MISSION_START, mavlink.MAV_CMD_DO_PAUSE_CONTINUE
                ):
                    acks.append(int(msg.result))
            t_ms += 20
        deadline = time.monotonic() + 10.0  # a loaded machine: the service thread may lag
        while len(acks) < 5 and time.monotonic() < deadline:
            acks += [int(m.result) for m in autopilot.recv(0.05) if m.get_type() == "COMMAND_ACK"]
        assert acks == [mavlink.MAV_RESULT_ACCEPTED] * 5
        phases = [text for _, text in service.events if text in ("LOADING", "STOPPED")]
        assert phases == ["LOADING", "STOPPED"]
        assert service.state.phase is Phase.STOPPED
    finally:
        service.exit_requested = True
        service.request_shutdown()
        thread.join(timeout=5.0)
        service.link.close()
        autopilot.close()
        ground.close()


def test_a_refused_resend_is_left_to_the_vehicle_state_a_refused_first_send_fails(
    pair: tuple[MavlinkLink, StandInAutopilot],
) -> None:
    """The service's command sequences: the first copy's ACK lost, the resend refused (the
    first copy did it: a second NAV_TAKEOFF in the climb): not a failure. A refusal of the
    first copy is one."""
    from geoavoid_mav.mavlink.command_spec import CommandSpec  # noqa: PLC0415
    from geoavoid_mav.service.machine import CommandStatus  # noqa: PLC0415
    from geoavoid_mav.service.sequence import CommandSequence  # noqa: PLC0415

    link, peer = pair

    def refuse(msg: Message) -> list[Message]:
        if msg.get_type() != "COMMAND_LONG" or (msg.param1 == 1.0 and msg.confirmation == 0):
            return []  # param1 1: the first copy's ACK is lost
        return [peer.mav.command_ack_encode(msg.command, mavlink.MAV_RESULT_FAILED, 0, 0,
                                            msg.get_srcSystem(), msg.get_srcComponent())]

    peer.serve(refuse)
    sender = CommandSender(link, resend_s=0.2, retries=5)
    for param1, status in ((1.0, CommandStatus.ACCEPTED), (2.0, CommandStatus.FAILED)):
        spec = CommandSpec.of(mavlink.MAV_CMD_NAV_TAKEOFF, (param1,))
        sequence = CommandSequence(sender, (spec,), "takeoff", time.monotonic())
        deadline = time.monotonic() + 10.0
        while sequence.status is CommandStatus.PENDING and time.monotonic() < deadline:
            for msg in link.recv(0.02):
                sender.on_message(msg)
            sender.tick()
            sequence.update(time.monotonic())
        assert sequence.status is status, (param1, sequence.error)
