"""The SITL's batched datagrams, over real UDP on 127.0.0.1 with a raw socket client.

In lockstep the SITL sends what one period emitted as one datagram per endpoint (several
MAVLink packets back to back, as PX4 packs its network buffer): the client here parses each
datagram with pymavlink's byte-stream parser and counts them. The relay (sitl/netem.py) reads
every frame of such a datagram.
"""

from __future__ import annotations

import select
import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.endpoints import MAX_DATAGRAM_BYTES
from sitl.netem import frame_header, frame_headers
from tests.tools.net import LOOPBACK
from tests.tools.processes import geoavoid

SIM_MS = 3000


def test_lockstep_sends_one_datagram_per_period() -> None:
    """A companion answering every LOCAL_POSITION_NED gets one datagram per 20 ms."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    port = int(sock.getsockname()[1])
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)  # the companion's ids
    parser = mavlink.MAVLink(None)
    proc = geoavoid("sitl", "--lockstep", "--lockstep-timeout", "2",
                    "--out", f"udpout:{LOOPBACK}:{port}")

    def setpoint(t_ms: int) -> bytes:
        return mavlink.MAVLink_set_position_target_local_ned_message(
            t_ms, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x05C7, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.0,
        ).pack(enc)

    datagrams: list[tuple[int, list[str]]] = []  # (bytes, message types) from 1 s on
    lpn_ms: list[int] = []
    try:
        sock.settimeout(30.0)
        _, addr = sock.recvfrom(65535)
        sock.sendto(setpoint(0), addr)  # starts the clock and the lockstep
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and (not lpn_ms or lpn_ms[-1] < SIM_MS):
            ready, _, _ = select.select([sock], [], [], 0.5)
            if not ready:
                continue
            data, addr = sock.recvfrom(65535)
            msgs = parser.parse_buffer(data) or []
            kinds = [m.get_type() for m in msgs]
            assert "BAD_DATA" not in kinds, kinds
            assert [h[2] for h in frame_headers(data)] == [m.get_msgId() for m in msgs]
            for m in msgs:
                if m.get_type() == "LOCAL_POSITION_NED":
                    lpn_ms.append(int(m.time_boot_ms))
                    sock.sendto(setpoint(int(m.time_boot_ms)), addr)
            if lpn_ms and lpn_ms[-1] >= 1000:
                datagrams.append((len(data), kinds))
    finally:
        rc = proc.stop()
        sock.close()
    assert rc == 0, "\n".join(proc.lines[-20:])
    assert lpn_ms[-1] >= SIM_MS, lpn_ms[-5:]
    periods = (SIM_MS - 1000) // 20
    messages = sum(len(k) for _, k in datagrams)
    # 50 Hz LOCAL_POSITION_NED and ATTITUDE, 10 Hz GLOBAL_POSITION_INT, 5 Hz GPS, 4 Hz VFR_HUD,
    # 1 Hz status: about 125 messages a second, in one datagram per 20 ms period
    assert messages >= 2.4 * periods
    # engaged with the companion, nothing leaves between two positions: not the 4 Hz VFR_HUD
    # nor the 1 Hz MISSION_CURRENT of the steps in between
    assert periods <= len(datagrams) <= periods + 1
    with_position = [k for _, k in datagrams if "LOCAL_POSITION_NED" in k]
    assert len(with_position) >= periods
    # the position is the last thing a period emits: its datagram carries the ATTITUDE too
    assert all({"LOCAL_POSITION_NED", "ATTITUDE"} <= set(k) for k in with_position)
    assert max(n for n, _ in datagrams) <= MAX_DATAGRAM_BYTES


def test_relay_reads_every_frame_of_a_batched_datagram() -> None:
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    beat = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(enc)
    lpn = mavlink.MAVLink_local_position_ned_message(123456, 1, 2, 3, 0, 0, 0).pack(enc)
    text = mavlink.MAVLink_statustext_message(6, b"geoavoid: FLYING").pack(enc)
    frames = frame_headers(beat + lpn + text + b"\x00junk")
    assert [f[2] for f in frames] == [0, 32, 253]
    assert all(f[:2] == (1, 1) for f in frames)
    assert int.from_bytes(frames[1][3][:4], "little") == 123456
    assert frames[2][3][1:].startswith(b"geoavoid: FLYING")
    assert frame_header(beat + lpn) == frames[0]
    assert frame_headers(b"not mavlink") == []
