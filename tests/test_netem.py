"""The fault-injecting relay (sitl/netem.py) over real UDP sockets on 127.0.0.1.

A "vehicle" socket sends numbered datagrams (sequence number and the wall send time in the
payload) to the relay's vehicle port; a "service" socket bound on its own port receives them
and answers. Loss, delay and its jitter, duplicates, reorder and the cut are measured on what
arrives; statistical bounds are 4.5 sigma of the binomial so a correct relay fails about once
in 10^5 runs.
"""

from __future__ import annotations

import itertools
import math
import socket
import struct
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError
from sitl.netem import LinkFaults, Relay, frame_header
from tests.tools.net import LOOPBACK

N = 1500
SPACING_S = 0.0005
PACKET = struct.Struct("<Id")


def _sock() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    sock.bind((LOOPBACK, 0))
    sock.settimeout(0.05)
    return sock


class Pair:
    """A vehicle socket and a service socket with a relay between them."""

    def __init__(self, faults: LinkFaults, **kwargs: object) -> None:
        self.vehicle = _sock()
        self.service = _sock()
        self.relay = Relay(self.service.getsockname()[1], faults, **kwargs).start()
        self.to = (LOOPBACK, self.relay.vehicle_port)

    def send_numbered(self, count: int = N) -> None:
        for seq in range(count):
            self.vehicle.sendto(PACKET.pack(seq, time.monotonic()), self.to)
            time.sleep(SPACING_S)

    def collect(self, sock: socket.socket, quiet_s: float = 0.4) -> list[tuple[int, float, float]]:
        """(seq, sent wall s, received wall s) of each datagram until ``quiet_s`` of silence."""
        out: list[tuple[int, float, float]] = []
        last = time.monotonic()
        while time.monotonic() - last < quiet_s:
            try:
                data, _ = sock.recvfrom(2048)
            except TimeoutError:
                continue
            now = time.monotonic()
            seq, sent = PACKET.unpack(data[: PACKET.size])
            out.append((seq, sent, now))
            last = now
        return out

    def close(self) -> None:
        self.relay.stop()
        self.vehicle.close()
        self.service.close()


@pytest.fixture
def pair_factory():
    pairs: list[Pair] = []

    def make(faults: LinkFaults, **kwargs: object) -> Pair:
        pair = Pair(faults, **kwargs)
        pairs.append(pair)
        return pair

    yield make
    for pair in pairs:
        pair.close()


def _binomial_bounds(n: int, p: float) -> tuple[float, float]:
    sigma = math.sqrt(n * p * (1.0 - p))
    return n * p - 4.5 * sigma, n * p + 4.5 * sigma


def _warm_up(pair: Pair) -> None:
    """One datagram each way so the relay knows the vehicle's address."""
    pair.vehicle.sendto(PACKET.pack(10**6, time.monotonic()), pair.to)
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        try:
            pair.service.recvfrom(2048)
            return
        except TimeoutError:
            continue
    raise AssertionError("the relay forwarded nothing")


def test_loss_is_independent_per_direction_and_within_binomial_bounds(pair_factory) -> None:
    pair = pair_factory(LinkFaults(loss=0.2, seed=3))
    pair.send_numbered()
    got = pair.collect(pair.service)
    lo, hi = _binomial_bounds(N, 0.8)
    assert lo <= len(got) <= hi, len(got)
    counters = pair.relay.report()["to_service"]
    assert counters["received"] == N
    assert counters["dropped"] + counters["forwarded"] == N
    assert counters["forwarded"] == len(got)  # loopback itself lost nothing
    assert len({seq for seq, _, _ in got}) == len(got)  # no duplicates without --link-duplicate
    # The other way: the service answers the relay's address; 20 % lost again, independently.
    relay_side = None
    while relay_side is None:
        pair.vehicle.sendto(PACKET.pack(N, time.monotonic()), pair.to)
        try:
            _, relay_side = pair.service.recvfrom(2048)
        except TimeoutError:
            continue
    for seq in range(N):
        pair.service.sendto(PACKET.pack(seq, time.monotonic()), relay_side)
        time.sleep(SPACING_S)
    back = pair.collect(pair.vehicle)
    assert lo <= len(back) <= hi, len(back)
    lost_up = set(range(N)) - {seq for seq, _, _ in got}
    lost_down = set(range(N)) - {seq for seq, _, _ in back}
    # Independent draws: the overlap is about 0.2 * 0.2 * N = 60, not 300 (the same stream).
    assert len(lost_up & lost_down) < 0.1 * N


def test_the_same_seed_drops_the_same_datagrams(pair_factory) -> None:
    runs = []
    for seed in (11, 11, 12):
        pair = pair_factory(LinkFaults(loss=0.3, seed=seed))
        pair.send_numbered(400)
        runs.append({seq for seq, _, _ in pair.collect(pair.service)})
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]
    assert abs(len(runs[0]) - 280) < 60


def test_delay_and_jitter_are_uniform_within_the_bounds(pair_factory) -> None:
    pair = pair_factory(LinkFaults(delay_ms=50.0, jitter_ms=30.0, seed=5))
    count = 600
    got: list[tuple[int, float, float]] = []
    # Received while sending, so a datagram's time is its arrival, not when the test read it.
    reader = threading.Thread(target=lambda: got.extend(pair.collect(pair.service, 1.0)))
    reader.start()
    pair.send_numbered(count)
    reader.join(timeout=30.0)
    assert len(got) == count
    delays_ms = sorted((rx - tx) * 1e3 for _, tx, rx in got)
    mean = sum(delays_ms) / count
    std = math.sqrt(sum((d - mean) ** 2 for d in delays_ms) / count)
    # Uniform on [20, 80] ms: mean 50, std 30/sqrt(3) = 17.3; scheduling adds a little.
    assert delays_ms[0] >= 20.0 - 0.5
    assert delays_ms[-1] <= 80.0 + 50.0  # a busy 2-core machine wakes the relay late
    assert 46.0 <= mean <= 60.0, mean
    assert 14.0 <= std <= 24.0, std
    assert delays_ms[count // 10] < 30.0
    assert delays_ms[-count // 10] > 70.0
    counters = pair.relay.report()["to_service"]
    assert counters["delayed"] == count
    # 0.5 ms apart with 60 ms of jitter: most datagrams overtake or are overtaken.
    order = [seq for seq, _, _ in got]
    inversions = sum(1 for a, b in itertools.pairwise(order) if b < a)
    assert inversions > count // 4
    assert counters["reordered"] > count // 4


def test_duplicates_are_counted_and_each_datagram_arrives_at_most_twice(pair_factory) -> None:
    pair = pair_factory(LinkFaults(duplicate=0.1, seed=9))
    pair.send_numbered()
    got = pair.collect(pair.service)
    seqs = [seq for seq, _, _ in got]
    assert set(seqs) == set(range(N))
    copies = len(seqs) - N
    lo, hi = _binomial_bounds(N, 0.1)
    assert lo <= copies <= hi, copies
    assert max(seqs.count(s) for s in set(seqs)) == 2
    assert pair.relay.report()["to_service"]["duplicated"] == copies


def test_reorder_swaps_a_datagram_with_its_successor(pair_factory) -> None:
    pair = pair_factory(LinkFaults(reorder=0.2, seed=4))
    pair.send_numbered()
    order = [seq for seq, _, _ in pair.collect(pair.service)]
    assert sorted(order) == list(range(N))  # nothing lost, nothing doubled
    late = [i for i, seq in enumerate(order) if i > 0 and seq < max(order[:i])]
    # A held datagram is swapped with the next one: about P / (1 + P) of them, one place late.
    lo, hi = _binomial_bounds(N, 0.2 / 1.2)
    assert lo <= len(late) <= hi, len(late)
    for i in late:
        assert order[i - 1] == order[i] + 1
    assert pair.relay.report()["to_service"]["reordered"] == len(late)


def _position(encoder: mavlink.MAVLink, t_ms: int) -> bytes:
    return mavlink.MAVLink_local_position_ned_message(t_ms, 1.0, 2.0, -5.0, 0, 0, 0).pack(encoder)


def test_the_cut_runs_on_autopilot_time_from_tracking_start(pair_factory) -> None:
    pair = pair_factory(LinkFaults(cut_at_s=0.5, cut_s=1.0))
    autopilot = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    service = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    pair.vehicle.sendto(_position(autopilot, 900), pair.to)
    _, relay_side = pair.service.recvfrom(2048)
    # Tracking starts when the service says FLYING (the newest autopilot time is 0.9 s).
    flying = mavlink.MAVLink_statustext_message(6, b"geoavoid: FLYING").pack(service)
    pair.service.sendto(flying, relay_side)
    assert b"geoavoid: FLYING" in pair.vehicle.recvfrom(2048)[0]
    assert pair.relay.track_start_ms == 900
    assert pair.relay.track_start_wall_s is not None
    passed: list[int] = []
    answered = 0
    for t_ms in range(1000, 3000, 20):  # 50 Hz of autopilot time
        pair.vehicle.sendto(_position(autopilot, t_ms), pair.to)
        try:
            data, _ = pair.service.recvfrom(2048)
        except TimeoutError:
            continue
        msg = parser.parse_char(data)
        passed.append(int(msg.time_boot_ms))
        pair.service.sendto(flying, relay_side)  # an answer while the cut may be on
        try:
            pair.vehicle.recvfrom(2048)
            answered += 1
        except TimeoutError:
            pass
    dropped = sorted(set(range(1000, 3000, 20)) - set(passed))
    # The cut is [0.9 + 0.5, 0.9 + 1.5) s of autopilot time = stamps 1400 ... 2380.
    assert dropped == list(range(1400, 2400, 20))
    assert answered == len(passed)  # the service's answers are cut in the same span
    report = pair.relay.report()
    assert report["to_service"]["cut"] == len(dropped)
    assert [e["event"] for e in report["cut_events"]] == ["cut on", "cut off"]
    assert [e["t_s"] for e in report["cut_events"]] == [0.5, 1.5]


def test_burst_loss_is_gilbert_elliott_with_the_asked_rate_and_burst(pair_factory) -> None:
    """30 % loss in bursts of 2 on average: the long-run rate is 30 %, runs of lost datagrams
    average 2 (independent loss at 30 % gives 1 / 0.7 = 1.43), and a lost datagram is
    followed by another loss half the time (independent: 30 %)."""
    pair = pair_factory(LinkFaults(loss=0.3, burst=2.0, seed=5))
    pair.send_numbered(3000)
    got = {seq for seq, _, _ in pair.collect(pair.service)}
    lost = [seq not in got for seq in range(3000)]
    rate = sum(lost) / len(lost)
    # Bursts correlate the draws: the rate's spread is wider than the binomial's; 0.05 is
    # over 4 of its sigma at 3000 datagrams (sigma ~ sqrt(p (1-p) / n (1 + 2 r)) ~ 0.012).
    assert abs(rate - 0.3) < 0.05, rate
    runs = [len(list(g)) for lost_, g in itertools.groupby(lost) if lost_]
    assert 1.7 < sum(runs) / len(runs) < 2.4, sum(runs) / len(runs)
    pairs_lost = sum(a and b for a, b in itertools.pairwise(lost))
    assert 0.4 < pairs_lost / sum(lost) < 0.6
    assert pair.relay.report()["burst"] == 2.0


def test_a_one_way_cut_drops_one_direction_only(pair_factory) -> None:
    """--link-cut-dir to_vehicle: the autopilot's stream goes on, the service's answers are
    cut for the span (and the other way round)."""
    for direction in ("to_vehicle", "to_service"):
        pair = pair_factory(LinkFaults(cut_at_s=0.2, cut_s=0.4, cut_direction=direction))
        autopilot = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        service = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
        pair.vehicle.sendto(_position(autopilot, 900), pair.to)
        _, relay_side = pair.service.recvfrom(2048)
        flying = mavlink.MAVLink_statustext_message(6, b"geoavoid: FLYING").pack(service)
        pair.service.sendto(flying, relay_side)
        pair.vehicle.recvfrom(2048)
        up = down = 0
        for t_ms in range(1000, 1800, 20):
            pair.vehicle.sendto(_position(autopilot, t_ms), pair.to)
            try:
                pair.service.recvfrom(2048)
                up += 1
            except TimeoutError:
                pass
            pair.service.sendto(flying, relay_side)
            try:
                pair.vehicle.recvfrom(2048)
                down += 1
            except TimeoutError:
                pass
        report = pair.relay.report()
        assert report["cut_direction"] == direction
        # [1.1, 1.5) s of autopilot time: 20 datagrams of the 40 cut one way, none the other
        # (the relay's counts: what a socket read in time depends on the machine's load).
        other = "to_service" if direction == "to_vehicle" else "to_vehicle"
        # +/- 1 at the edges: which of the two sockets the relay reads first when both hold
        # a datagram decides on which side of the boundary an answer falls.
        assert 19 <= report[direction]["cut"] <= 21, (direction, up, down)
        assert report[other]["cut"] == 0
        assert report[other]["forwarded"] == report[other]["received"]
        assert (down if direction == "to_vehicle" else up) <= 40 - 19


def test_the_relay_stops_by_itself_when_idle(pair_factory) -> None:
    pair = pair_factory(LinkFaults(), idle_timeout_s=0.3)
    deadline = time.monotonic() + 5.0
    while pair.relay.alive() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not pair.relay.alive()
    assert pair.relay.stopped_reason == "idle for 0.3 s"


@pytest.mark.parametrize(
    ("kwargs", "flag"),
    [
        ({"loss": 1.5}, "--link-loss"),
        ({"duplicate": -0.1}, "--link-duplicate"),
        ({"reorder": math.nan}, "--link-reorder"),
        ({"delay_ms": -1.0}, "--link-delay-ms"),
        ({"delay_ms": 10.0, "jitter_ms": 20.0}, "--link-jitter-ms"),
        ({"cut_s": math.inf}, "--link-cut-s"),
        ({"burst": 0.5}, "--link-burst"),
        ({"loss": 0.8, "burst": 2.0}, "--link-burst"),  # bursts of 2 cannot lose 80 %
        ({"cut_direction": "sideways"}, "--link-cut-dir"),
    ],
)
def test_bad_faults_name_the_flag(kwargs: dict[str, float], flag: str) -> None:
    with pytest.raises(ConfigError, match=flag):
        LinkFaults(**kwargs)


def test_frame_header_reads_mavlink_1_and_2() -> None:
    v2 = _position(mavlink.MAVLink(None, srcSystem=1, srcComponent=1), 123456)
    system, component, msg_id, payload = frame_header(v2) or (0, 0, 0, b"")
    assert (system, component, msg_id) == (1, 1, 32)
    assert struct.unpack("<I", payload[:4])[0] == 123456
    v1 = bytes([0xFE, 4, 0, 7, 9, 32]) + struct.pack("<I", 42) + b"\0\0"
    assert frame_header(v1) == (7, 9, 32, struct.pack("<I", 42))
    assert frame_header(b"not mavlink") is None
