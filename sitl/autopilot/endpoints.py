"""The SITL's UDP endpoints and the routing between them (as an autopilot routes).

One UDP socket per ``--out udpout:HOST:PORT``: the SITL sends every message it emits to every
endpoint, and accepts datagrams arriving at each socket's own ephemeral port (where a
``udpin`` peer's replies land). Each endpoint has its own MAVLink parser, so a datagram split
over reads on one link never mixes with another's bytes.

Routing (``Router.route``), per received message, with targets from target_system /
target_component (absent = broadcast 0):

- to this vehicle's autopilot (system 1, component 1 or 0) or broadcast: handled locally;
- to anything else, or broadcast: forwarded, unchanged bytes, to the endpoints where that
  (system, component) was last heard from, or to every other endpoint while it is unknown;
- never sent back to the endpoint it came from.

Hostile input (issue 6): every datagram is parsed on its own (an unfinished message at its end
is counted as truncated and dropped, so it cannot swallow the next good one); bytes that are
not MAVLink, bad CRCs, messages of unknown ids, refused signatures and messages claiming this
autopilot's own ids (system 1, component 1: a loop or a forgery) are dropped and counted in
:class:`RxCounters`. With MAVLink 2 signing on (:class:`SitlSigning`), every endpoint's parser
checks signatures with one shared :class:`~geoavoid_mav.mavlink.signing.SignatureVerifier`.
"""

from __future__ import annotations

import select
import socket
from collections import Counter
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.mavlink.link import _discard_partial
from geoavoid_mav.mavlink.messages import (
    AUTOPILOT_COMPONENT_ID,
    SYSTEM_ID,
    new_encoder,
    target_of,
)
from geoavoid_mav.mavlink.signing import SignatureFailure, SignatureVerifier

# Bounds one drain so a flood on one endpoint cannot starve the loop (the rest waits in the
# socket buffer for the next poll).
MAX_READS_PER_CALL = 2048
#: A batched datagram is sent before it would grow past this: one Ethernet frame's UDP payload
#: (1472 bytes) less a margin, as PX4 packs its MAVLink messages into network-sized datagrams.
MAX_DATAGRAM_BYTES = 1400

#: RxCounters names, in the order of the SITL's log line.
RX_COUNTER_NAMES: tuple[str, ...] = (
    "bad_data", "truncated", "unknown", "bad_signature", "replayed", "unsigned", "spoofed",
)


@dataclass(frozen=True)
class SitlSigning:
    """MAVLink 2 signing of the SITL (``geoavoid sitl --signing-key FILE``).

    Fields:
        secret_key: the 32-byte shared secret (never logged).
        link_id: the link id stamped on what the SITL signs (0..255).
        accept_unsigned: also take unsigned messages (default False: refused and counted).
    """

    secret_key: bytes = field(repr=False)
    link_id: int = 0
    accept_unsigned: bool = False


class RxCounters:
    """Received datagrams the SITL dropped, by reason (``RX_COUNTER_NAMES``), all endpoints."""

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()

    @property
    def total(self) -> int:
        # bad_signature already includes replayed and unsigned
        return sum(self.counts[n] for n in RX_COUNTER_NAMES if n not in ("replayed", "unsigned"))

    def line(self) -> str:
        return " ".join(f"{n}={self.counts[n]}" for n in RX_COUNTER_NAMES)


def parse_out_url(url: str) -> tuple[str, int]:
    """``udpout:HOST:PORT`` -> (host, port); ConfigError naming ``--out`` otherwise.

    Only the loopback and literal IPv4 addresses are taken (no name lookups)."""
    scheme, _, rest = url.partition(":")
    host, _, port_text = rest.rpartition(":")
    if scheme != "udpout" or not host or not port_text:
        raise ConfigError(f"--out {url!r}: expected udpout:HOST:PORT")
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(f"--out {url!r}: port {port_text!r} is not a number") from None
    if not 1 <= port <= 65535:
        raise ConfigError(f"--out {url!r}: port {port} is outside 1..65535")
    if host == "localhost":
        host = "127.0.0.1"
    try:
        socket.inet_aton(host)
    except OSError:
        raise ConfigError(f"--out {url!r}: host {host!r} is not an IPv4 address") from None
    return host, port


@dataclass
class Endpoint:
    """One ``udpout`` link: its socket, peer address and parser."""

    index: int
    url: str
    address: tuple[str, int]
    sock: socket.socket
    parser: mavlink.MAVLink = field(repr=False)
    rx_packets: int = 0
    tx_errors: int = 0
    rx: RxCounters = field(default_factory=RxCounters, repr=False)
    verifier: SignatureVerifier | None = field(default=None, repr=False)
    #: Batching: :meth:`send` queues whole messages and :meth:`flush` sends them as one
    #: datagram (several MAVLink packets back to back, as a byte stream parser reads them).
    batch: bool = False
    datagrams_sent: int = 0
    _pending: bytearray = field(default_factory=bytearray, repr=False)

    @classmethod
    def open(
        cls,
        index: int,
        url: str,
        *,
        signing: SitlSigning | None = None,
        verifier: SignatureVerifier | None = None,
        rx: RxCounters | None = None,
        batch: bool = False,
    ) -> Endpoint:
        """Bind the endpoint's socket; with ``signing``, its parser checks signatures with
        ``verifier`` (shared by all endpoints) and counts into ``rx`` (shared too); with
        ``batch``, sends are queued until :meth:`flush`."""
        address = parse_out_url(url)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        sock.bind(("127.0.0.1" if address[0].startswith("127.") else "0.0.0.0", 0))
        sock.setblocking(False)
        parser = new_encoder(255, 0)
        if signing is not None:
            verifier = verifier or SignatureVerifier(signing.secret_key)
            verifier.install(parser)
            if signing.accept_unsigned:
                parser.signing.allow_unsigned_callback = lambda _mav, _msg_id: True
        return cls(index, url, address, sock, parser, rx=rx or RxCounters(), verifier=verifier,
                   batch=batch)

    def send(self, data: bytes) -> None:
        """One whole MAVLink packet: sent now, or queued for :meth:`flush` when batching."""
        if not self.batch:
            self._sendto(data)
            return
        if self._pending and len(self._pending) + len(data) > MAX_DATAGRAM_BYTES:
            self.flush()
        self._pending += data

    def flush(self) -> None:
        """Send what is queued as one datagram (nothing when nothing is queued)."""
        if self._pending:
            data = bytes(self._pending)
            self._pending.clear()
            self._sendto(data)

    def _sendto(self, data: bytes) -> None:
        self.datagrams_sent += 1
        try:
            self.sock.sendto(data, self.address)
        except OSError:
            # a peer that is not up yet (or a full buffer) costs that datagram only
            self.tx_errors += 1

    def receive(self) -> list[mavlink.MAVLink_message]:
        """Every message in the datagrams waiting on this socket (non-blocking)."""
        out: list[mavlink.MAVLink_message] = []
        for _ in range(MAX_READS_PER_CALL):
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                return out
            self.rx_packets += 1
            try:
                msgs = self.parser.parse_buffer(data) or []
            except mavlink.MAVError:
                self.rx.counts["bad_data"] += 1
                _discard_partial(self.parser)
                continue
            if _discard_partial(self.parser):
                self.rx.counts["truncated"] += 1
            for msg in msgs:
                kind = msg.get_type()
                if kind == "BAD_DATA":
                    self._count_bad(msg)
                elif kind.startswith("UNKNOWN_"):
                    self.rx.counts["unknown"] += 1
                elif (msg.get_srcSystem(), msg.get_srcComponent()) == (
                    SYSTEM_ID, AUTOPILOT_COMPONENT_ID
                ):
                    self.rx.counts["spoofed"] += 1
                else:
                    out.append(msg)
        return out

    def _count_bad(self, msg: mavlink.MAVLink_message) -> None:
        if getattr(msg, "reason", "") != "Invalid signature":
            self.rx.counts["bad_data"] += 1
            return
        self.rx.counts["bad_signature"] += 1
        data = bytes(getattr(msg, "data", b""))
        if not (len(data) > 2 and data[0] == mavlink.PROTOCOL_MARKER_V2 and data[2] & 0x01):
            self.rx.counts["unsigned"] += 1
        elif self.verifier is not None and self.verifier.last_failure in (
            SignatureFailure.REPLAY, SignatureFailure.STALE_STREAM
        ):
            self.rx.counts["replayed"] += 1

    def close(self) -> None:
        self.flush()
        self.sock.close()


class Router:
    """Decides, per received message, local handling and forwarding (see module docstring)."""

    def __init__(self, endpoints: list[Endpoint]) -> None:
        self.endpoints = endpoints
        self._routes: dict[tuple[int, int], int] = {}
        self.forwarded = 0

    def learn(self, endpoint: Endpoint, msg: mavlink.MAVLink_message) -> None:
        self._routes[(msg.get_srcSystem(), msg.get_srcComponent())] = endpoint.index

    def route(self, endpoint: Endpoint, msg: mavlink.MAVLink_message) -> bool:
        """Forward ``msg`` where it is going; return True when the autopilot should handle it."""
        self.learn(endpoint, msg)
        target_system, target_component = target_of(msg)
        for_us = target_system in (0, SYSTEM_ID) and target_component in (
            0, AUTOPILOT_COMPONENT_ID
        )
        if target_system == SYSTEM_ID and target_component == AUTOPILOT_COMPONENT_ID:
            return True
        if len(self.endpoints) > 1:
            dest = self._routes.get((target_system, target_component))
            if target_system == 0 or target_component == 0 or dest is None:
                targets = [e for e in self.endpoints if e.index != endpoint.index]
            else:
                targets = [] if dest == endpoint.index else [self.endpoints[dest]]
            if targets:
                data = bytes(msg.get_msgbuf())
                for e in targets:
                    e.send(data)
                self.forwarded += 1
        return for_us

    def flush(self) -> None:
        """Every endpoint's queued messages out, one datagram each (batching endpoints)."""
        for e in self.endpoints:
            e.flush()

    def wait_readable(self, timeout_s: float) -> list[Endpoint]:
        """Endpoints with datagrams waiting, after at most ``timeout_s`` of wall time."""
        if not self.endpoints:
            return []
        ready, _, _ = select.select(
            [e.sock for e in self.endpoints], [], [], max(0.0, timeout_s)
        )
        return [e for e in self.endpoints if e.sock in ready]

    def close(self) -> None:
        for e in self.endpoints:
            e.close()
