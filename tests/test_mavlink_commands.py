"""CommandSender and run_command over real UDP against a stand-in autopilot.

The stand-in (tests/tools/standin.py's :class:`StandInAutopilot`, the ``pair`` fixture of
tests/conftest.py) answers COMMAND_LONG the
way each test needs: ignore the first sends, refuse, report progress. It is a stand-in because
the SITL, correctly, never misbehaves like that.
"""

from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import LinkError, ProtocolError
from geoavoid_mav.mavlink.commands import (
    CommandResult,
    CommandSender,
    CommandSpec,
    message_interval_command,
    run_command,
)
from geoavoid_mav.mavlink.link import MavlinkLink
from tests.tools.standin import StandInAutopilot

Message = mavlink.MAVLink_message


def _ack(peer: StandInAutopilot, msg: Message, result: int, progress: int = 0) -> Message:
    return peer.mav.command_ack_encode(
        msg.command, result, progress, 0, msg.get_srcSystem(), msg.get_srcComponent()
    )


def _drive(link: MavlinkLink, sender: CommandSender, until: float) -> None:
    """The service loop in miniature: receive, feed ACKs, tick."""
    while time.monotonic() < until:
        for msg in link.recv(0.02):
            sender.on_message(msg)
        sender.tick()
        if not sender.pending:
            return


def test_resends_with_confirmation_until_answered(
    pair: tuple[MavlinkLink, StandInAutopilot],
) -> None:
    link, peer = pair

    def answer_third(msg: Message) -> list[Message]:
        if msg.get_type() != "COMMAND_LONG" or msg.confirmation < 2:
            return []  # the peer ignores the first two sends
        return [_ack(peer, msg, mavlink.MAV_RESULT_ACCEPTED)]

    peer.serve(answer_third)
    sender = CommandSender(link)
    start = time.monotonic()
    pending = sender.start(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
    assert not pending.done
    _drive(link, sender, start + 5.0)
    elapsed = time.monotonic() - start
    assert pending.result is CommandResult.ACCEPTED
    assert pending.attempts == 3
    sent = peer.received("COMMAND_LONG")
    assert [m.confirmation for m in sent] == [0, 1, 2]
    assert all(m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM for m in sent)
    assert all((m.target_system, m.target_component) == (1, 1) for m in sent)
    assert [m.param1 for m in sent] == [1.0, 1.0, 1.0]
    # Two resends 0.5 s apart: about 1.0 s, never faster than the resend interval.
    assert 0.95 <= elapsed < 2.5


def test_gives_up_after_three_retries(pair: tuple[MavlinkLink, StandInAutopilot]) -> None:
    link, peer = pair
    peer.serve(lambda _msg: [])
    sender = CommandSender(link, resend_s=0.1, retries=3)
    pending = sender.start(mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 5.0))
    _drive(link, sender, time.monotonic() + 3.0)
    assert pending.result is CommandResult.TIMEOUT
    assert pending.attempts == 4
    time.sleep(0.1)
    assert [m.confirmation for m in peer.received("COMMAND_LONG")] == [0, 1, 2, 3]


def test_in_progress_stops_the_resends_until_the_final_answer(
    pair: tuple[MavlinkLink, StandInAutopilot],
) -> None:
    link, peer = pair
    sender = CommandSender(link, resend_s=0.1)
    pending = sender.start(mavlink.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 5.0))
    first = peer.expect("COMMAND_LONG")
    peer.send(_ack(peer, first, mavlink.MAV_RESULT_IN_PROGRESS, progress=40))
    _drive(link, sender, time.monotonic() + 0.6)  # six resend intervals
    assert pending.in_progress
    assert pending.progress_pct == 40
    assert pending.attempts == 1
    assert peer.read(0.05) == []  # nothing was resent
    peer.send(_ack(peer, first, mavlink.MAV_RESULT_ACCEPTED))
    _drive(link, sender, time.monotonic() + 1.0)
    assert pending.result is CommandResult.ACCEPTED


def test_acks_for_someone_else_do_not_count(pair: tuple[MavlinkLink, StandInAutopilot]) -> None:
    link, peer = pair
    sender = CommandSender(link, resend_s=10.0)
    pending = sender.start(mavlink.MAV_CMD_DO_SET_MODE, (1, 6))
    request = peer.expect("COMMAND_LONG")
    # An ACK of the same command addressed to the ground station (255/190) ...
    peer.send(peer.mav.command_ack_encode(request.command, 0, 0, 0, 255, 190))
    # ... an ACK of another command to us, and an ACK from another component.
    peer.send(peer.mav.command_ack_encode(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 1, 191))
    camera = StandInAutopilot(component=100)
    try:
        camera.dest = link.local_address
        camera.send(camera.mav.command_ack_encode(request.command, 0, 0, 0, 1, 191))
        _drive(link, sender, time.monotonic() + 0.4)
        assert not pending.done
        peer.send(_ack(peer, request, mavlink.MAV_RESULT_DENIED))
        _drive(link, sender, time.monotonic() + 1.0)
    finally:
        camera.close()
    assert pending.result is CommandResult.DENIED


def test_run_command_raises_naming_the_command_and_result(
    pair: tuple[MavlinkLink, StandInAutopilot],
) -> None:
    link, peer = pair
    peer.serve(
        lambda msg: [_ack(peer, msg, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)]
        if msg.get_type() == "COMMAND_LONG"
        else []
    )
    with pytest.raises(ProtocolError, match=r"MAV_CMD_COMPONENT_ARM_DISARM refused .*"
                       r"MAV_RESULT_TEMPORARILY_REJECTED \(1\)"):
        run_command(link, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
    pending = run_command(link, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), check=False)
    assert pending.result is CommandResult.TEMPORARILY_REJECTED
    assert pending.attempts == 1


def test_run_command_without_answer_is_a_link_error(
    pair: tuple[MavlinkLink, StandInAutopilot],
) -> None:
    link, _peer = pair
    start = time.monotonic()
    with pytest.raises(LinkError, match=r"MAV_CMD_NAV_LAND: no COMMAND_ACK .* after 3 attempts"):
        run_command(link, mavlink.MAV_CMD_NAV_LAND, resend_s=0.1, retries=2)
    assert time.monotonic() - start < 1.5


def test_restarting_the_same_command_cancels_the_older(
    pair: tuple[MavlinkLink, StandInAutopilot],
) -> None:
    link, _peer = pair
    sender = CommandSender(link)
    older = sender.start(mavlink.MAV_CMD_DO_SET_MODE, (1, 4))
    newer = sender.start(mavlink.MAV_CMD_DO_SET_MODE, (1, 5))
    other = sender.start(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
    assert older.result is CommandResult.CANCELLED
    assert sender.pending == (newer, other)


def test_specs_pad_params_and_name_commands() -> None:
    spec = CommandSpec.of(mavlink.MAV_CMD_DO_SET_MODE, (1, 6))
    assert spec.params == (1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert spec.name == "MAV_CMD_DO_SET_MODE"
    assert CommandSpec.of(54321).name == "MAV_CMD(54321)"
    with pytest.raises(ValueError, match="8 params"):
        CommandSpec.of(176, range(8))
    assert CommandResult.of(99) is CommandResult.FAILED


def test_message_interval_command() -> None:
    spec = message_interval_command(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0)
    assert spec.command_id == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    assert spec.params[:2] == (32.0, 20000.0)
    assert message_interval_command(30, 0.0).params[1] == -1.0
    with pytest.raises(ValueError, match="rate_hz"):
        message_interval_command(30, math.nan)
