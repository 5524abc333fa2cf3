"""MavlinkLink over real UDP sockets on 127.0.0.1.

The peer here is tests/tools/standin.py's ``StandInAutopilot``: a plain UDP socket with its
own pymavlink encoder (system 1, component 1) that plays the autopilot's side of the wire. It
stands in for the ``geoavoid sitl`` subprocess in the tests of the link itself (pinning,
malformed bytes, signing need a peer that can misbehave on purpose);
tests/test_mavlink_sitl.py flies against the real SITL.
"""

from __future__ import annotations

import os
import socket
import time
import tty

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError, LinkError
from geoavoid_mav.mavlink.link import Endpoint, MavlinkLink, SigningConfig, Transport
from geoavoid_mav.mavlink.modes import PX4_MODES, FlightMode
from geoavoid_mav.mavlink.profiles import ArduPilotProfile, Px4Profile
from tests.tools.standin import Message, StandInAutopilot


@pytest.fixture
def autopilot() -> StandInAutopilot:
    peer = StandInAutopilot()
    yield peer
    peer.close()


@pytest.fixture
def link() -> MavlinkLink:
    opened = MavlinkLink.open("udpin:127.0.0.1:0")
    yield opened
    opened.close()


def _connect(peer: StandInAutopilot, opened: MavlinkLink) -> None:
    peer.dest = opened.local_address


def _recv_until(opened: MavlinkLink, msg_type: str, timeout_s: float = 2.0) -> Message:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for msg in opened.recv(0.05):
            if msg.get_type() == msg_type:
                return msg
    raise AssertionError(f"link got no {msg_type} within {timeout_s} s")


# ---------------------------------------------------------------------------- URLs


@pytest.mark.parametrize(
    ("url", "transport", "host", "port"),
    [
        ("udpin:0.0.0.0:14540", Transport.UDP_IN, "0.0.0.0", 14540),
        ("udp:127.0.0.1:0", Transport.UDP_IN, "127.0.0.1", 0),
        ("udpout:127.0.0.1:14550", Transport.UDP_OUT, "127.0.0.1", 14550),
        ("tcp:127.0.0.1:5760", Transport.TCP, "127.0.0.1", 5760),
        ("/dev/ttyAMA0,921600", Transport.SERIAL, "/dev/ttyAMA0", 921600),
        ("/dev/ttyUSB0", Transport.SERIAL, "/dev/ttyUSB0", 115200),
    ],
)
def test_urls_parse_as_pymavlink_spells_them(
    url: str, transport: Transport, host: str, port: int
) -> None:
    assert Endpoint.parse(url) == Endpoint(transport, host, port)


@pytest.mark.parametrize(
    ("url", "named"),
    [
        ("", "empty"),
        ("udpx:127.0.0.1:14540", "scheme 'udpx'"),
        ("udpin:127.0.0.1", "expected udpin:HOST:PORT"),
        ("udpout:127.0.0.1:abc", "port 'abc'"),
        ("udpout:127.0.0.1:0", "port 0 out of range"),
        ("tcp:127.0.0.1:70000", "port 70000 out of range"),
        ("/dev/ttyS0,fast", "baud 'fast'"),
    ],
)
def test_bad_urls_name_the_wrong_part(url: str, named: str) -> None:
    with pytest.raises(ConfigError, match=named):
        MavlinkLink.open(url)


def test_missing_serial_device_is_a_link_error() -> None:
    with pytest.raises(LinkError, match="no such serial device"):
        MavlinkLink.open("/dev/ttyGEOAVOID_NONE,57600")


def test_port_in_use_is_a_link_error(link: MavlinkLink) -> None:
    host, port = link.local_address
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    try:
        with pytest.raises(LinkError, match="cannot open"):
            MavlinkLink.open(f"udpin:127.0.0.1:{taken.getsockname()[1]}")
    finally:
        taken.close()
    assert port > 0
    assert host == "127.0.0.1"


def test_tcp_connection_refused_is_a_link_error() -> None:
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    listener.close()  # nobody listens there now
    with pytest.raises(LinkError, match="cannot open"):
        MavlinkLink.open(f"tcp:127.0.0.1:{port}")


# ---------------------------------------------------------------------------- heartbeat


@pytest.mark.parametrize(
    ("autopilot_type", "profile_type"),
    [
        (mavlink.MAV_AUTOPILOT_PX4, Px4Profile),
        (mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, ArduPilotProfile),
    ],
)
def test_wait_heartbeat_picks_the_profile(
    link: MavlinkLink, autopilot_type: int, profile_type: type
) -> None:
    peer = StandInAutopilot(autopilot=autopilot_type)
    try:
        _connect(peer, link)
        peer.send(peer.mav.attitude_encode(10, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0))
        peer.send(peer.heartbeat(custom_mode=4))
        info = link.wait_heartbeat(2.0)
        assert (info.system_id, info.component_id) == (1, 1)
        assert info.autopilot == autopilot_type
        assert info.vehicle_type == mavlink.MAV_TYPE_QUADROTOR
        assert info.custom_mode == 4
        assert isinstance(info.profile, profile_type)
        # What arrived while waiting is not lost: the ATTITUDE and the HEARTBEAT come next.
        kinds = [m.get_type() for m in link.recv(0.5)]
        assert kinds[:2] == ["ATTITUDE", "HEARTBEAT"]
    finally:
        peer.close()


def test_wait_heartbeat_ignores_other_components_and_times_out(
    link: MavlinkLink, autopilot: StandInAutopilot
) -> None:
    _connect(autopilot, link)
    camera = StandInAutopilot(component=100)
    try:
        camera.dest = link.local_address
        camera.send(camera.heartbeat())
        start = time.monotonic()
        with pytest.raises(LinkError, match="no HEARTBEAT from system 1 component 1"):
            link.wait_heartbeat(0.4)
        elapsed = time.monotonic() - start
    finally:
        camera.close()
    assert 0.39 <= elapsed < 1.5


def test_unknown_autopilot_has_no_profile(link: MavlinkLink) -> None:
    peer = StandInAutopilot(autopilot=mavlink.MAV_AUTOPILOT_GENERIC)
    try:
        _connect(peer, link)
        peer.send(peer.heartbeat())
        info = link.wait_heartbeat(2.0)
        with pytest.raises(LinkError, match="neither PX4"):
            _ = info.profile
    finally:
        peer.close()


def test_our_heartbeat_is_an_onboard_controller_once_a_second(
    link: MavlinkLink, autopilot: StandInAutopilot
) -> None:
    _connect(autopilot, link)
    autopilot.send(autopilot.heartbeat())
    _recv_until(link, "HEARTBEAT")
    assert link.heartbeat_due(100.0)
    link.send_heartbeat(100.0)
    assert not link.heartbeat_due(100.999)
    assert link.heartbeat_due(101.0)
    msg = autopilot.expect("HEARTBEAT")
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 191)
    assert msg.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID
    assert msg.get_header().incompat_flags == 0  # unsigned
    # MAVLink 2 framing (0xFD), not MAVLink 1.
    assert msg.get_msgbuf()[0] == 0xFD


# ---------------------------------------------------------------------------- pinning


def test_stranger_heartbeat_does_not_redirect_setpoints(
    link: MavlinkLink, autopilot: StandInAutopilot
) -> None:
    _connect(autopilot, link)
    autopilot.send(autopilot.heartbeat())
    link.wait_heartbeat(2.0)
    assert link.pinned_address == autopilot.address
    assert [m.get_type() for m in link.recv(0.1)] == ["HEARTBEAT"]  # kept by wait_heartbeat

    # A stranger claims to be the autopilot (system 1, component 1) from another port, and a
    # ground station (255) sends too. The ground's is read, the stranger's dropped as spoofed
    # (hostile-input hardening, issue 6); neither takes the destination.
    stranger = StandInAutopilot()
    ground = StandInAutopilot(system=255, component=190)
    try:
        for other in (stranger, ground):
            other.dest = link.local_address
            other.send(other.heartbeat())
        got = []
        deadline = time.monotonic() + 2.0
        while link.stats.spoofed + len(got) < 2 and time.monotonic() < deadline:
            got += [m for m in link.recv(0.1) if m.get_type() == "HEARTBEAT"]
        assert [m.get_srcSystem() for m in got] == [255]
        assert link.stats.spoofed == 1
        assert link.stats.foreign_packets == 2
        assert link.peer_address == autopilot.address

        link.send(link.mav.set_position_target_local_ned_encode(
            1234, 1, 1, 1, 0x05C7, 0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0.1))
        assert autopilot.expect("SET_POSITION_TARGET_LOCAL_NED").time_boot_ms == 1234
        assert stranger.read(0.3) == []
        assert ground.read(0.05) == []
    finally:
        stranger.close()
        ground.close()


def test_before_the_pin_the_link_answers_the_last_sender(link: MavlinkLink) -> None:
    first = StandInAutopilot(system=255, component=190)
    second = StandInAutopilot(system=254, component=190)
    try:
        for peer in (first, second):
            peer.dest = link.local_address
            peer.send(peer.heartbeat())
            _recv_until(link, "HEARTBEAT")
        assert link.pinned_address is None
        link.send_heartbeat()
        assert second.expect("HEARTBEAT").type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        assert first.read(0.2) == []
    finally:
        first.close()
        second.close()


def test_pin_moves_only_after_the_autopilot_fell_silent(autopilot: StandInAutopilot) -> None:
    opened = MavlinkLink.open("udpin:127.0.0.1:0", repin_after_s=0.3)
    restarted = StandInAutopilot()
    try:
        _connect(autopilot, opened)
        restarted.dest = opened.local_address
        autopilot.send(autopilot.heartbeat())
        opened.wait_heartbeat(2.0)
        restarted.send(restarted.heartbeat())
        _recv_until(opened, "HEARTBEAT")
        assert opened.pinned_address == autopilot.address  # the old one was heard just now
        time.sleep(0.35)
        restarted.send(restarted.heartbeat())
        _recv_until(opened, "HEARTBEAT")
        assert opened.pinned_address == restarted.address
        assert opened.stats.repins == 1
    finally:
        restarted.close()
        opened.close()


def test_messages_before_any_peer_are_dropped_and_counted(link: MavlinkLink) -> None:
    link.send_heartbeat()
    assert link.stats.send_dropped == 1
    assert link.stats.messages_sent == 0


# ---------------------------------------------------------------------------- bad input


def test_malformed_bytes_are_counted_never_raised(
    link: MavlinkLink, autopilot: StandInAutopilot
) -> None:
    _connect(autopilot, link)
    good = autopilot.mav.attitude_encode(7, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    autopilot.send_raw(b"\x00\x01garbage that is not mavlink at all\x02")
    packed = bytearray(good.pack(autopilot.mav))
    packed[12] ^= 0xFF  # a payload byte: the CRC no longer matches
    autopilot.send_raw(bytes(packed))
    truncated = good.pack(autopilot.mav)[:15]  # header says 28 bytes of payload; 5 arrive
    autopilot.send_raw(truncated)
    autopilot.send(good)  # the next good datagram must survive the truncated one
    autopilot.send_raw(bytes([0xFD, 0x00, 0x00, 0x00, 0x00, 1, 1, 0x39, 0x30, 0x00, 0x00, 0x00]))
    time.sleep(0.1)
    msgs = link.recv(0.5)
    msgs += link.recv(0.1)
    stats = link.stats
    assert [m.get_type() for m in msgs] == ["ATTITUDE"]
    assert msgs[0].time_boot_ms == 7
    assert stats.bad_data == 2  # the garbage and the bad CRC
    assert stats.truncated == 1
    assert stats.unknown_messages == 1  # id 12345 is not in the dialect
    assert stats.datagrams_received == 5
    assert stats.messages_received == 1


def test_recv_never_waits_longer_than_its_timeout(link: MavlinkLink) -> None:
    for timeout_s in (0.0, 0.05, 0.2):
        start = time.monotonic()
        assert link.recv(timeout_s) == []
        assert time.monotonic() - start < timeout_s + 0.15


def test_recv_drains_everything_available(link: MavlinkLink, autopilot: StandInAutopilot) -> None:
    _connect(autopilot, link)
    for i in range(200):
        autopilot.send(autopilot.mav.local_position_ned_encode(i, 0, 0, -5, 0, 0, 0))
    time.sleep(0.2)
    msgs = link.recv(0.5)
    assert [m.time_boot_ms for m in msgs] == list(range(200))


# ---------------------------------------------------------------------------- transports


def test_udpout_sends_to_its_peer_and_reads_the_replies() -> None:
    peer = StandInAutopilot()
    opened = MavlinkLink.open(f"udpout:127.0.0.1:{peer.address[1]}")
    try:
        opened.send_heartbeat()
        msg = peer.expect("HEARTBEAT")
        assert msg.get_srcComponent() == 191
        peer.dest = opened.local_address
        peer.send(peer.heartbeat())
        assert opened.wait_heartbeat(2.0).autopilot == mavlink.MAV_AUTOPILOT_PX4
    finally:
        opened.close()
        peer.close()


def test_tcp_link_frames_a_byte_stream() -> None:
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    port = listener.getsockname()[1]
    opened = MavlinkLink.open(f"tcp:127.0.0.1:{port}")
    conn, _ = listener.accept()
    try:
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        data = b"".join(
            mav.local_position_ned_encode(i, 1.0, 2.0, -3.0, 0, 0, 0).pack(mav) for i in range(5)
        )
        # Split mid-message: a stream has no datagram boundaries.
        conn.sendall(data[:37])
        time.sleep(0.05)
        conn.sendall(data[37:])
        got: list[Message] = []
        deadline = time.monotonic() + 2.0
        while len(got) < 5 and time.monotonic() < deadline:
            got += opened.recv(0.1)
        assert [m.time_boot_ms for m in got] == [0, 1, 2, 3, 4]
        assert opened.stats.bad_data == 0
        conn.close()
        time.sleep(0.05)
        with pytest.raises(LinkError, match="closed"):
            opened.recv(0.5)
    finally:
        opened.close()
        listener.close()


# ---------------------------------------------------------------------------- signing


def test_signed_link_accepts_the_key_and_refuses_others() -> None:
    key = bytes(range(32))
    signing = SigningConfig(secret_key=key, link_id=3)
    opened = MavlinkLink.open("udpin:127.0.0.1:0", signing=signing)
    good = StandInAutopilot(signing_key=key)
    forger = StandInAutopilot(signing_key=bytes(32))
    unsigned = StandInAutopilot()
    try:
        for peer in (good, forger, unsigned):
            peer.dest = opened.local_address
        forger.send(forger.mav.attitude_encode(1, 0, 0, 0, 0, 0, 0))
        unsigned.send(unsigned.mav.attitude_encode(2, 0, 0, 0, 0, 0, 0))
        good.send(good.heartbeat())
        info = opened.wait_heartbeat(2.0)
        assert info.system_id == 1
        assert [m.get_type() for m in opened.recv(0.2)] == ["HEARTBEAT"]
        assert opened.stats.bad_signature == 2
        opened.send_heartbeat()
        reply = good.expect("HEARTBEAT")
        assert reply._signed
        assert reply._link_id == 3
    finally:
        for peer in (good, forger, unsigned):
            peer.close()
        opened.close()


def test_signing_config_names_bad_fields() -> None:
    with pytest.raises(ConfigError, match="secret_key: 5 bytes"):
        SigningConfig(secret_key=b"short")
    with pytest.raises(ConfigError, match="link_id: 300"):
        SigningConfig(secret_key=bytes(32), link_id=300)


def test_mode_heartbeat_round_trip_through_the_link(
    link: MavlinkLink, autopilot: StandInAutopilot
) -> None:
    _connect(autopilot, link)
    autopilot.send(autopilot.heartbeat(custom_mode=PX4_MODES.custom_mode(FlightMode.GUIDED)))
    info = link.wait_heartbeat(2.0)
    heartbeat = next(m for m in link.recv(0.2) if m.get_type() == "HEARTBEAT")
    assert info.profile.is_offboard(heartbeat)


def test_serial_link_over_a_pseudo_terminal() -> None:
    """A serial URL (``/dev/...,baud``) through pyserial, on a pty pair instead of a UART."""
    master, slave = os.openpty()
    tty.setraw(slave)
    opened = MavlinkLink.open(f"{os.ttyname(slave)},921600")
    try:
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        hb = mav.heartbeat_encode(2, 3, 1, 4, 3).pack(mav)
        os.write(master, b"\x55\xaa" + hb[:7])  # line noise, then a message split in two
        time.sleep(0.05)
        os.write(master, hb[7:])
        info = opened.wait_heartbeat(2.0)
        assert (info.autopilot, info.custom_mode) == (3, 4)
        assert opened.stats.bad_data == 1
        opened.send_heartbeat()
        time.sleep(0.05)
        parsed = mavlink.MAVLink(None).parse_buffer(os.read(master, 1024))
        assert parsed is not None
        # wait_heartbeat sent one too: ours, as component 191, every one of them.
        heartbeats = [m for m in parsed if m.get_type() == "HEARTBEAT"]
        assert len(heartbeats) == 2
        assert {m.get_srcComponent() for m in heartbeats} == {191}
    finally:
        opened.close()
        os.close(master)
        os.close(slave)


def test_many_senders_do_not_disturb_the_pinned_peer(
    link: MavlinkLink, autopilot: StandInAutopilot
) -> None:
    _connect(autopilot, link)
    autopilot.send(autopilot.heartbeat())
    link.wait_heartbeat(2.0)
    link.recv(0.05)
    crowd = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(80)]
    try:
        mav = mavlink.MAVLink(None, srcSystem=200, srcComponent=1)
        for sock in crowd:
            sock.sendto(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav), link.local_address)
        autopilot.send(autopilot.mav.attitude_encode(77, 0, 0, 0, 0, 0, 0))
        got: list[Message] = []
        deadline = time.monotonic() + 2.0
        while len(got) < 81 and time.monotonic() < deadline:
            got += link.recv(0.1)
        assert sum(m.get_type() == "HEARTBEAT" for m in got) == 80
        assert [m.time_boot_ms for m in got if m.get_type() == "ATTITUDE"] == [77]
        assert link.stats.foreign_packets == 80
        assert link.pinned_address == autopilot.address
        assert len(link._parsers) <= 64  # per-sender parser state stays bounded
    finally:
        for sock in crowd:
            sock.close()
