"""A fault-injecting UDP relay for MAVLink between the SITL and the service (127.0.0.1 only).

Topology: the SITL's ``--out udpout:127.0.0.1:VEHICLE_PORT`` sends to the relay's vehicle-side
socket; the relay forwards each datagram from its service-side socket to the service's
``udpin:127.0.0.1:SERVICE_PORT``; the service answers the address it heard from (the
service-side socket), and the relay sends that on to the SITL's address (the newest sender on
the vehicle side). Each direction (``to_service``, ``to_vehicle``) has its own faults' random
stream, its own bounded queue and its own counters.

Per datagram, in this order (all draws from the direction's ``random.Random``, seeded from
``seed`` and the direction, so a run is deterministic given the seed and the order datagrams
arrive in):

1. cut: while the cut is on, the datagram is dropped (counted in ``cut``); ``cut_direction``
   ``both`` (default), ``to_service`` or ``to_vehicle`` (a one-way cut: the radio's uplink
   or downlink alone);
2. loss: dropped with probability ``loss`` (``dropped``); with ``burst`` > 1 the losses come
   in bursts, a Gilbert-Elliott channel: a good state that loses nothing and a bad state that
   loses everything, left with probability 1 / ``burst`` per datagram (so bursts last
   ``burst`` datagrams on average) and entered with the probability that makes ``loss`` the
   long-run fraction, loss / (1 - loss) / burst;
3. delay: held for ``delay_ms + U(-jitter_ms, +jitter_ms)`` ms (at least 0; uniform, so
   "50 +/- 30 ms" is bounded in [20, 80] ms); jitter alone reorders datagrams whose spacing
   is below the jitter, as netem does;
4. reorder: with probability ``reorder`` the datagram is held back until the next one of its
   direction has been sent (it is swapped with its successor; at most ``REORDER_HOLD_S``);
5. duplicate: with probability ``duplicate`` a second copy is sent right after the first.

Counters (per direction): ``received``; ``forwarded`` (originals sent); ``dropped`` (loss);
``cut``; ``overflow`` (the queue was full, ``QUEUE_MAX`` datagrams); ``duplicated`` (extra
copies); ``delayed`` (sent with a delay > 0); ``reordered`` (sent after a datagram of its
direction that arrived later: measured on the wire, so jitter's reorders count too).

The cut's clock is the autopilot's (``time_boot_ms`` of LOCAL_POSITION_NED from system 1,
component 1, read from the datagrams passing to the service), counted from the start of
tracking: the first STATUSTEXT ``geoavoid: FLYING`` the service sends, the zero of
summary.json's times. So ``cut_at_s`` / ``cut_s`` are seconds of simulated time whether the
SITL is lockstepped (then a cut costs one lockstep timeout and the SITL free-runs through it)
or real-time. The SITL keeps sending positions during the cut, so the relay's clock runs on.

The relay stops by itself when nothing arrived for ``idle_timeout_s`` of wall time, and on
:meth:`Relay.stop`. It only ever sends to 127.0.0.1.
"""

from __future__ import annotations

import enum
import heapq
import math
import random
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from geoavoid_mav.errors import ConfigError

LOOPBACK = "127.0.0.1"
QUEUE_MAX = 4096  # datagrams waiting per direction: 50 ms at a few hundred datagrams/s
REORDER_HOLD_S = 0.1  # a reordered datagram waits at most this long for its successor
IDLE_TIMEOUT_S = 30.0
RECV_BYTES = 65535
FLYING_TEXT = b"geoavoid: FLYING"

#: ``LinkFaults.cut_direction`` values: both ways, or one (the Direction's value)
CUT_DIRECTIONS = ("both", "to_service", "to_vehicle")

MSG_ID_LOCAL_POSITION_NED = 32
MSG_ID_STATUSTEXT = 253
AUTOPILOT_IDS = (1, 1)


class Direction(enum.Enum):
    """Which way a datagram goes."""

    TO_SERVICE = "to_service"
    TO_VEHICLE = "to_vehicle"


@dataclass(frozen=True)
class LinkFaults:
    """The faults of one relay (the same for both directions, drawn independently).

    loss / duplicate / reorder: probabilities in [0, 1]. burst: mean length of a loss
    burst in datagrams (1: independent losses; > 1: Gilbert-Elliott, module docstring).
    delay_ms / jitter_ms: wall milliseconds, jitter <= delay (a delay never goes below 0).
    cut_at_s / cut_s: the cut, in seconds of autopilot time from the start of tracking (module
    docstring); cut_s 0: no cut. cut_direction: one of CUT_DIRECTIONS. seed: the random
    streams' seed.
    """

    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    cut_at_s: float = 0.0
    cut_s: float = 0.0
    seed: int = 0
    burst: float = 1.0
    cut_direction: str = "both"

    def __post_init__(self) -> None:
        problems = list(self._problems())
        if problems:
            raise ConfigError(problems[0], tuple(problems))

    def _problems(self) -> list[str]:
        out: list[str] = []
        for name in ("loss", "duplicate", "reorder"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                out.append(f"--link-{name} {value!r}: expected a probability in [0, 1]")
        for name, flag in (("delay_ms", "delay-ms"), ("jitter_ms", "jitter-ms"),
                           ("cut_at_s", "cut-at-s"), ("cut_s", "cut-s")):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                out.append(f"--link-{flag} {value!r}: expected a number >= 0")
        if not (math.isfinite(self.burst) and 1.0 <= self.burst <= 1000.0):
            out.append(f"--link-burst {self.burst!r}: expected a mean burst of 1 to 1000 "
                       "datagrams")
        elif self.burst > 1.0 and self.loss >= 1.0:
            out.append(f"--link-burst {self.burst!r}: needs --link-loss below 1")
        elif self.burst > 1.0 and self.loss > 0.0 and self._enter_bad() > 1.0:
            out.append(f"--link-burst {self.burst!r}: too short for --link-loss {self.loss!r} "
                       "(the bad state would have to be entered more often than always)")
        if self.cut_direction not in CUT_DIRECTIONS:
            out.append(f"--link-cut-dir {self.cut_direction!r}: expected one of "
                       f"{', '.join(CUT_DIRECTIONS)}")
        if math.isfinite(self.delay_ms) and self.delay_ms > 10_000.0:
            out.append(f"--link-delay-ms {self.delay_ms!r}: above 10000 ms")
        if (math.isfinite(self.jitter_ms) and math.isfinite(self.delay_ms)
                and self.jitter_ms > self.delay_ms):
            out.append(
                f"--link-jitter-ms {self.jitter_ms!r}: above --link-delay-ms "
                f"{self.delay_ms!r} (a delay cannot go below 0)"
            )
        return out

    def _enter_bad(self) -> float:
        """Gilbert-Elliott: P(good -> bad) per datagram that makes ``loss`` the long-run
        loss with bursts of mean ``burst`` (stationary bad fraction p / (p + r), r = 1/burst)."""
        return self.loss / (1.0 - self.loss) / self.burst

    def cuts(self, direction: Direction) -> bool:
        """Whether the cut applies to datagrams going ``direction``."""
        return self.cut_direction in ("both", direction.value)

    @property
    def active(self) -> bool:
        """Whether any fault is on (else the relay is a plain forwarder)."""
        return any((self.loss, self.delay_ms, self.jitter_ms, self.duplicate, self.reorder,
                    self.cut_s))

    @property
    def delays(self) -> bool:
        """Whether datagrams are held in wall time (delay or jitter)."""
        return self.delay_ms > 0.0 or self.jitter_ms > 0.0

    def as_dict(self) -> dict[str, float | int]:
        return {
            "loss": self.loss, "delay_ms": self.delay_ms, "jitter_ms": self.jitter_ms,
            "duplicate": self.duplicate, "reorder": self.reorder, "cut_at_s": self.cut_at_s,
            "cut_s": self.cut_s, "seed": self.seed, "burst": self.burst,
            "cut_direction": self.cut_direction,
        }


@dataclass
class Counters:
    """One direction's counts of datagrams (module docstring)."""

    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    cut: int = 0
    overflow: int = 0
    duplicated: int = 0
    delayed: int = 0
    reordered: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


def frame_header(data: bytes) -> tuple[int, int, int, bytes] | None:
    """(system, component, message id, payload) of the first MAVLink 1 or 2 frame of a
    datagram, or None when it is not one (the payload as sent: MAVLink 2 trims trailing
    zeros)."""
    return next(iter(frame_headers(data)), None)


def frame_headers(data: bytes) -> list[tuple[int, int, int, bytes]]:
    """:func:`frame_header` of every frame of a datagram, in order (the SITL batches several
    packets into one datagram); stops at the first byte that does not start a frame."""
    out: list[tuple[int, int, int, bytes]] = []
    i, n = 0, len(data)
    while i < n:
        if n - i >= 8 and data[i] == 0xFE:
            length = data[i + 1]
            out.append((data[i + 3], data[i + 4], data[i + 5], data[i + 6 : i + 6 + length]))
            i += 8 + length
        elif n - i >= 12 and data[i] == 0xFD:
            length = data[i + 1]
            msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            out.append((data[i + 5], data[i + 6], msg_id, data[i + 10 : i + 10 + length]))
            i += 12 + length + (13 if data[i + 2] & 0x01 else 0)  # 13: the signature
        else:
            break
    return out


@dataclass(order=True)
class _Pending:
    send_at_s: float
    order: int
    direction: Direction = field(compare=False)
    data: bytes = field(compare=False)
    seq: int = field(compare=False)
    delayed: bool = field(compare=False)
    original: bool = field(compare=False)


class _Lane:
    """One direction's random stream, queue bookkeeping and counters."""

    def __init__(self, direction: Direction, seed: int) -> None:
        self.direction = direction
        self.rng = random.Random(f"{seed}:{direction.value}")
        self.counters = Counters()
        self.queued = 0
        self.next_seq = 0
        self.max_sent_seq = -1
        self.held: _Pending | None = None
        self.held_due_s = 0.0  # when the held datagram was due before it was held back
        self.bad = False  # Gilbert-Elliott: in the bad (losing) state


class Relay:
    """The relay (module docstring). ``vehicle_port``: where the SITL sends (bound here);
    ``service_port``: the service's udpin port. Runs in its own thread from :meth:`start`."""

    def __init__(
        self,
        service_port: int,
        faults: LinkFaults | None = None,
        *,
        vehicle_port: int = 0,
        idle_timeout_s: float = IDLE_TIMEOUT_S,
        clock: Any = time.monotonic,
    ) -> None:
        self.faults = faults or LinkFaults()
        self._clock = clock
        self.idle_timeout_s = idle_timeout_s
        self.service_addr = (LOOPBACK, int(service_port))
        self.vehicle_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.service_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for sock in (self.vehicle_sock, self.service_sock):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.setblocking(False)
        self.vehicle_sock.bind((LOOPBACK, vehicle_port))
        self.service_sock.bind((LOOPBACK, 0))
        self.vehicle_port = int(self.vehicle_sock.getsockname()[1])
        self.vehicle_addr: tuple[str, int] | None = None
        self.lanes = {d: _Lane(d, self.faults.seed) for d in Direction}
        self._heap: list[_Pending] = []
        self._order = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        #: autopilot time (ms) of the newest LOCAL_POSITION_NED seen, and at tracking start
        self.autopilot_ms: int = -1
        self.track_start_ms: int | None = None
        #: the relay's clock (time.monotonic) when it passed the FLYING text, or None
        self.track_start_wall_s: float | None = None
        self.cut_events: list[tuple[str, float]] = []  # ("cut on"/"cut off", autopilot s)
        self._cut_on = False
        self.stopped_reason = ""

    @property
    def vehicle_url(self) -> str:
        """The SITL's ``--out`` for the service through this relay."""
        return f"udpout:{LOOPBACK}:{self.vehicle_port}"

    # ------------------------------------------------------------------ the clock of the cut

    def _observe(self, direction: Direction, data: bytes) -> None:
        for header in frame_headers(data):
            self._observe_frame(direction, *header)

    def _observe_frame(self, direction: Direction, system: int, component: int, msg_id: int,
                       payload: bytes) -> None:
        if (direction is Direction.TO_SERVICE and msg_id == MSG_ID_LOCAL_POSITION_NED
                and (system, component) == AUTOPILOT_IDS):
            raw = payload[:4].ljust(4, b"\0")
            self.autopilot_ms = int(struct.unpack("<I", raw)[0])
        elif (direction is Direction.TO_VEHICLE and msg_id == MSG_ID_STATUSTEXT
              and self.track_start_ms is None and payload[1:].startswith(FLYING_TEXT)):
            self.track_start_ms = self.autopilot_ms
            self.track_start_wall_s = self._clock()

    def cut_active(self) -> bool:
        """Whether the cut is on at the newest autopilot time seen (module docstring)."""
        f = self.faults
        if f.cut_s <= 0.0 or self.track_start_ms is None or self.autopilot_ms < 0:
            return False
        t_s = (self.autopilot_ms - self.track_start_ms) / 1e3
        on = f.cut_at_s <= t_s < f.cut_at_s + f.cut_s
        if on != self._cut_on:
            self._cut_on = on
            self.cut_events.append(("cut on" if on else "cut off", self.autopilot_ms / 1e3))
        return on

    # ------------------------------------------------------------------ the faults

    def _push(self, item: _Pending) -> None:
        heapq.heappush(self._heap, item)
        self.lanes[item.direction].queued += 1

    def _new(self, lane: _Lane, data: bytes, at_s: float, seq: int, delayed: bool,
             original: bool) -> _Pending:
        self._order += 1
        return _Pending(at_s, self._order, lane.direction, data, seq, delayed, original)

    def accept(self, direction: Direction, data: bytes, now_s: float) -> None:
        """Apply the faults to one received datagram (queue it, or count its drop)."""
        lane = self.lanes[direction]
        c = lane.counters
        c.received += 1
        self._observe(direction, data)
        f = self.faults
        seq = lane.next_seq
        lane.next_seq += 1
        if self.cut_active() and f.cuts(direction):
            c.cut += 1
            return
        rng = lane.rng
        if f.loss > 0.0 and self._lost(lane):
            c.dropped += 1
            return
        delay_s = f.delay_ms / 1e3
        if f.jitter_ms > 0.0:
            delay_s += rng.uniform(-f.jitter_ms, f.jitter_ms) / 1e3
        delay_s = max(0.0, delay_s)
        hold = f.reorder > 0.0 and rng.random() < f.reorder
        dup = f.duplicate > 0.0 and rng.random() < f.duplicate
        if lane.queued + 1 + int(dup) > QUEUE_MAX:
            c.overflow += 1
            return
        at_s = now_s + delay_s
        item = self._new(lane, data, at_s, seq, delay_s > 0.0, True)
        held = lane.held
        if held is not None:
            # The held datagram goes right after this one (its successor): the swap.
            lane.held = None
            held.send_at_s = max(lane.held_due_s, at_s)
            self._push(item)
            self._push(self._new(lane, held.data, held.send_at_s, held.seq, held.delayed, True))
        elif hold:
            item.send_at_s = at_s + REORDER_HOLD_S  # released early by the next datagram
            lane.held = item
            lane.held_due_s = at_s
        else:
            self._push(item)
        if dup:
            self._push(self._new(lane, data, at_s, seq, delay_s > 0.0, False))

    def _lost(self, lane: _Lane) -> bool:
        """One loss draw: independent, or the Gilbert-Elliott channel's step (burst > 1)."""
        f = self.faults
        if f.burst <= 1.0:
            return lane.rng.random() < f.loss
        if lane.bad:
            lane.bad = lane.rng.random() >= 1.0 / f.burst
        else:
            lane.bad = lane.rng.random() < f._enter_bad()
        return lane.bad

    def _release_held(self, now_s: float) -> None:
        for lane in self.lanes.values():
            held = lane.held
            if held is not None and now_s >= held.send_at_s:
                lane.held = None
                self._push(held)

    def _send_due(self, now_s: float) -> None:
        while self._heap and self._heap[0].send_at_s <= now_s:
            item = heapq.heappop(self._heap)
            lane = self.lanes[item.direction]
            lane.queued -= 1
            if item.direction is Direction.TO_SERVICE:
                sock, addr = self.service_sock, self.service_addr
            else:
                sock, addr = self.vehicle_sock, self.vehicle_addr
            if addr is None:
                continue  # nothing heard from the SITL yet: nowhere to send
            try:
                sock.sendto(item.data, addr)
            except (BlockingIOError, ConnectionRefusedError):
                continue  # the peer is not listening (yet): the datagram is lost, as on UDP
            c = lane.counters
            if item.original:
                c.forwarded += 1
                if item.delayed:
                    c.delayed += 1
                if item.seq < lane.max_sent_seq:
                    c.reordered += 1
                lane.max_sent_seq = max(lane.max_sent_seq, item.seq)
            else:
                c.duplicated += 1

    # ------------------------------------------------------------------ the loop

    def _drain(self, sock: socket.socket, direction: Direction, now_s: float) -> int:
        count = 0
        while True:
            try:
                data, addr = sock.recvfrom(RECV_BYTES)
            except (BlockingIOError, ConnectionRefusedError):
                return count
            if addr[0] != LOOPBACK:
                continue
            if direction is Direction.TO_SERVICE:
                self.vehicle_addr = addr
            elif addr != self.service_addr:
                continue  # only the service's answers go back to the vehicle
            count += 1
            with self._lock:
                self.accept(direction, data, now_s)

    def run(self) -> None:
        """Relay until :meth:`stop` or ``idle_timeout_s`` without a datagram."""
        last_rx = self._clock()
        socks = [self.vehicle_sock, self.service_sock]
        try:
            while not self._stop.is_set():
                now = self._clock()
                wait = 0.05
                if self._heap:
                    wait = min(wait, max(0.0, self._heap[0].send_at_s - now))
                for lane in self.lanes.values():
                    if lane.held is not None:
                        wait = min(wait, max(0.0, lane.held.send_at_s - now))
                readable, _, _ = select.select(socks, [], [], wait)
                now = self._clock()
                got = 0
                if self.vehicle_sock in readable:
                    got += self._drain(self.vehicle_sock, Direction.TO_SERVICE, now)
                if self.service_sock in readable:
                    got += self._drain(self.service_sock, Direction.TO_VEHICLE, now)
                if got:
                    last_rx = now
                elif now - last_rx > self.idle_timeout_s:
                    self.stopped_reason = f"idle for {self.idle_timeout_s:g} s"
                    break
                with self._lock:
                    self._release_held(now)
                    self._send_due(now)
        finally:
            self.vehicle_sock.close()
            self.service_sock.close()
            if not self.stopped_reason:
                self.stopped_reason = "stopped"

    def start(self) -> Relay:
        self._thread = threading.Thread(target=self.run, name="netem-relay", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)

    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> Relay:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def report(self) -> dict[str, Any]:
        """summary.json's ``link_faults``: the faults, each direction's counters, the cut."""
        with self._lock:
            track = self.track_start_ms
            return {
                **self.faults.as_dict(),
                "cut_clock": "autopilot time from tracking start",
                "to_service": self.lanes[Direction.TO_SERVICE].counters.as_dict(),
                "to_vehicle": self.lanes[Direction.TO_VEHICLE].counters.as_dict(),
                "cut_events": [
                    {"event": name, "t_s": round(t_s - track / 1e3, 3) if track is not None
                     else None}
                    for name, t_s in self.cut_events
                ],
            }


# --------------------------------------------------------------------------- in ``geoavoid sim``

#: Lockstep's wait for each setpoint when the link loses datagrams (no delay). 20 % loss each
#: way loses 36 % of the 50 Hz exchanges; the service's timer tick answers most of them within
#: one guidance period, and the wait runs out only when that answer is lost too. Short enough
#: that those cost little, well above the service's answer time (docs/reliability.md).
LOSSY_LOCKSTEP_TIMEOUT_S = 0.05


def sitl_pace(faults: LinkFaults | None, realtime: bool, lockstep_timeout_s: float) -> list[str]:
    """The SITL's pacing flags for a flight over this relay.

    No faults: as asked (``--speedup 1`` when ``realtime``, else lockstep). A delay or jitter
    is wall time: in lockstep the SITL would wait out the round trip at every 20 ms step
    (about 5x slower than real time) and the vehicle would never feel the latency, so the
    SITL runs real-time and the delay is a real latency. Loss, duplicates, reorder or a cut
    alone keep lockstep with the short LOSSY_LOCKSTEP_TIMEOUT_S. Lockstep is pipelined (the
    SITL simulates a period while the service answers the last one; docs/sitl.md).
    """
    if realtime or (faults is not None and faults.delays):
        return ["--speedup", "1"]
    if faults is not None and faults.active:
        lockstep_timeout_s = min(lockstep_timeout_s, LOSSY_LOCKSTEP_TIMEOUT_S)
    return ["--lockstep", "--lockstep-pipeline", "--lockstep-timeout", f"{lockstep_timeout_s:g}"]


def faults_report(relay: Relay, stats: dict[str, Any]) -> dict[str, Any]:
    """summary.json's additive fields for a flight over the relay: ``link_faults`` (the
    faults, counters, cut events), ``stop_reason`` / ``final_phase`` (the service's) and its
    ``events`` in seconds from the start of tracking (the summary's time base)."""
    t0 = stats.get("tracking_start_t_s")
    events = [
        {"t_s": round(float(t_s) - float(t0), 3) if t0 is not None else None, "event": str(text)}
        for t_s, text in stats.get("events", [])
    ]
    return {
        "link_faults": relay.report(),
        "stop_reason": str(stats.get("reason", "")),
        "final_phase": str(stats.get("phase", "")),
        "events": events,
    }
