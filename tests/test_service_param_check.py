"""The pre-flight parameter check (geoavoid_mav/mavlink/param_check.py) over real UDP: the
test plays the autopilot on a second MavlinkLink and answers (or not) as a PX4 / ArduPilot
would; the check's retry clock is injected so no test waits for wall-clock resends."""

from __future__ import annotations

import struct
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.mavlink.param_check import KEPT_LIMIT, CheckState, ParamCeilingCheck
from tests.tools.net import free_udp_ports

NAME = "GUID_TIMEOUT"


class Clock:
    def __init__(self) -> None:
        self.t_s = 0.0

    def __call__(self) -> float:
        return self.t_s


@pytest.fixture
def pair():
    (port,) = free_udp_ports(1)
    autopilot = MavlinkLink.open(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
    service = MavlinkLink.open(f"udpout:127.0.0.1:{port}", source_system=1,
                               source_component=191)
    yield service, autopilot
    service.close()
    autopilot.close()


def _requests(link: MavlinkLink, kinds: set[str], timeout_s: float = 2.0) -> list:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = [m for m in link.recv(0.05) if m.get_type() in kinds]
        if got:
            return got
    raise AssertionError(f"nothing of {kinds} arrived")


def _value(value: float, param_type: int = mavlink.MAV_PARAM_TYPE_REAL32):
    return mavlink.MAVLink_param_value_message(NAME.encode(), value, param_type, 40, 7)


def _feed(check: ParamCeilingCheck, service: MavlinkLink, autopilot: MavlinkLink, msg) -> bool:
    autopilot.send(msg)
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        for got in service.recv(0.05):
            if got.get_type() == "PARAM_VALUE":
                return check.on_message(got)
    raise AssertionError("the PARAM_VALUE did not arrive")


def test_above_the_ceiling_it_is_set_and_the_echo_confirms(pair) -> None:
    service, autopilot = pair
    clock = Clock()
    check = ParamCeilingCheck(service, (1, 1), NAME, 0.5, may_set=True, clock=clock)
    check.start()
    (read,) = _requests(autopilot, {"PARAM_REQUEST_READ"})
    assert (read.param_id, read.param_index, read.target_system, read.target_component) == (
        NAME, -1, 1, 1)
    assert _feed(check, service, autopilot, _value(3.0))
    assert check.state is CheckState.SETTING
    (set_msg,) = _requests(autopilot, {"PARAM_SET"})
    assert (set_msg.param_id, set_msg.param_value, set_msg.param_type) == (
        NAME, 0.5, mavlink.MAV_PARAM_TYPE_REAL32)
    # A late answer to a resent read (still 3 s) is not taken for a refusal: the set is resent.
    assert _feed(check, service, autopilot, _value(3.0))
    assert check.state is CheckState.SETTING
    assert _requests(autopilot, {"PARAM_SET"})[0].param_value == 0.5
    assert _feed(check, service, autopilot, _value(0.5))
    assert check.state is CheckState.OK
    assert check.was_set
    assert check.value == 0.5
    # Another parameter's value, or ours again once done, changes nothing.
    assert not check.on_message(_value(9.0))


def test_at_or_below_the_ceiling_nothing_is_set(pair) -> None:
    service, autopilot = pair
    check = ParamCeilingCheck(service, (1, 1), NAME, 0.5, may_set=True, clock=Clock())
    check.start()
    _requests(autopilot, {"PARAM_REQUEST_READ"})
    # float32 of 0.5 exactly, and a value a float32 round trip leaves at the bound.
    limit = struct.unpack("<f", struct.pack("<f", 0.5))[0]
    assert _feed(check, service, autopilot, _value(limit))
    assert check.state is CheckState.OK
    assert not check.was_set
    assert not [m for m in autopilot.recv(0.2) if m.get_type() == "PARAM_SET"]


def test_refusals_name_the_parameter(pair) -> None:
    service, autopilot = pair
    refuse = ParamCeilingCheck(service, (1, 1), NAME, 0.5, may_set=False, clock=Clock())
    refuse.start()
    _requests(autopilot, {"PARAM_REQUEST_READ"})
    assert _feed(refuse, service, autopilot, _value(3.0))
    assert refuse.state is CheckState.REFUSED
    assert refuse.reason == "GUID_TIMEOUT 3 s > 0.5 s"
    # An autopilot that keeps its value through KEPT_LIMIT answers refuses the set.
    kept = ParamCeilingCheck(service, (1, 1), NAME, 0.05, may_set=True, clock=Clock())
    kept.start()
    _requests(autopilot, {"PARAM_REQUEST_READ"})
    for _ in range(KEPT_LIMIT + 1):
        _feed(kept, service, autopilot, _value(3.0))
    assert kept.state is CheckState.REFUSED
    assert kept.reason == "GUID_TIMEOUT kept 3 s (set 0.05)"
    # A timeout that is not a float is refused rather than set with a guessed encoding.
    typed = ParamCeilingCheck(service, (1, 1), NAME, 0.5, may_set=True, clock=Clock())
    typed.start()
    _requests(autopilot, {"PARAM_REQUEST_READ"})
    assert _feed(typed, service, autopilot, _value(3.0, mavlink.MAV_PARAM_TYPE_INT32))
    assert typed.state is CheckState.REFUSED
    assert "param_type 6" in typed.reason


def test_no_answer_is_retried_then_refused(pair) -> None:
    service, autopilot = pair
    clock = Clock()
    check = ParamCeilingCheck(service, (1, 1), NAME, 0.5, may_set=True, resend_s=0.5,
                              retries=2, clock=clock)
    check.start()
    reads = len(_requests(autopilot, {"PARAM_REQUEST_READ"}))
    for step in range(1, 8):
        clock.t_s = 0.5 * step
        check.tick()
    reads += len([m for m in autopilot.recv(0.3) if m.get_type() == "PARAM_REQUEST_READ"])
    assert reads == 3  # the first request and two retries
    assert check.state is CheckState.NO_ANSWER
    assert check.reason == "GUID_TIMEOUT: no answer to read"
