"""The service loop's order of work, in process over real UDP on 127.0.0.1 (a MavlinkLink
plays the autopilot, the service is built by ``build_service`` with its real perception feed):

- the receive call parses at most ``max_datagrams`` datagrams, so the loop checks its tick
  deadline between bursts of a flood;
- a range scan is perceived only after the answer to the next LOCAL_POSITION_NED went out,
  with the pose and autopilot time of its own arrival (the setpoint never waits for it).
"""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.service.app import build_service
from geoavoid_mav.service.config import ServiceConfig
from geoavoid_mav.service.runner import RECV_CHUNK_DATAGRAMS
from tests.tools.net import free_udp_port


def _heartbeat() -> mavlink.MAVLink_message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_STANDBY, 3
    )


def _scan() -> mavlink.MAVLink_message:
    # 72 sectors of 5 deg, all beyond max_distance: seen and free.
    return mavlink.MAVLink_obstacle_distance_message(
        1_010_000, mavlink.MAV_DISTANCE_SENSOR_LASER, [501] * 72, 5, 20, 500, 5.0, 0.0,
        mavlink.MAV_FRAME_BODY_FRD,
    )


def _lpn(t_ms: int, x_m: float = 0.0) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_local_position_ned_message(t_ms, x_m, 0.0, -2.0, 0.0, 0.0, 0.0)


def _attitude(t_ms: int) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_attitude_message(t_ms, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)


@pytest.fixture
def service_and_autopilot():
    port = free_udp_port()
    service = build_service(ServiceConfig(), url=f"udpin:127.0.0.1:{port}")
    autopilot = MavlinkLink.open(f"udpout:127.0.0.1:{port}", source_system=1,
                                 source_component=1)
    yield service, autopilot
    service.link.close()
    autopilot.close()


def _receive(link: MavlinkLink, count: int, max_datagrams: int | None = None) -> list:
    got: list = []
    deadline = time.monotonic() + 3.0
    while len(got) < count and time.monotonic() < deadline:
        got.extend(link.recv(0.05, max_datagrams=max_datagrams))
    assert len(got) == count, got
    return got


def test_receive_is_bounded_per_call(service_and_autopilot) -> None:
    service, autopilot = service_and_autopilot
    for _ in range(40):
        autopilot.send(_heartbeat())
    time.sleep(0.3)  # all 40 datagrams wait in the socket
    sizes = [len(service.link.recv(0.5, max_datagrams=RECV_CHUNK_DATAGRAMS)) for _ in range(3)]
    assert sizes == [16, 16, 8]
    assert service.link.recv(0.05, max_datagrams=RECV_CHUNK_DATAGRAMS) == []


def test_a_scan_is_perceived_after_the_next_answer(service_and_autopilot) -> None:
    service, autopilot = service_and_autopilot
    calls: list[tuple[int, float, float]] = []
    real_on_scan = service.feed.on_scan

    def on_scan(msg, t_s, x_m, y_m, psi_rad, wall_s):
        calls.append((service.link.stats.messages_sent, t_s, y_m))
        return real_on_scan(msg, t_s, x_m, y_m, psi_rad, wall_s)

    service.feed.on_scan = on_scan  # type: ignore[method-assign]
    # The SITL's order within a step: LOCAL_POSITION_NED, then ATTITUDE of the same time.
    for msg in (_heartbeat(), _lpn(1000), _attitude(1000), _scan(), _lpn(1020, x_m=3.0),
                _attitude(1020)):
        autopilot.send(msg)
    msgs = _receive(service.link, 6)
    assert [m.get_type() for m in msgs] == [
        "HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "OBSTACLE_DISTANCE",
        "LOCAL_POSITION_NED", "ATTITUDE"]
    now = time.monotonic()
    for msg in msgs[:4]:
        service.handle(msg, now)
    assert calls == []  # queued, not perceived: the position behind it is not yet answered
    sent_before = service.link.stats.messages_sent
    service.handle(msgs[4], now)
    assert len(calls) == 1
    sent_at_perception, t_s, y_m = calls[0]
    assert sent_at_perception > sent_before  # the answer to 1020 left first
    # ... with the pose and time of the scan's arrival (x_ned 0 -> y_enu 0, t 1.0 s), not
    # those of the position answered before it was perceived (x_ned 3 m at 1.02 s).
    assert (t_s, y_m) == (1.0, 0.0)
    heard: list = []
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:
        heard.extend(autopilot.recv(0.05))
    answers = [m for m in heard if m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "GA_PHASE"]
    assert [int(m.time_boot_ms) for m in answers] == [1000, 1020]
    assert service.feed.last_scan_t_s() == 1.0
