"""One MAVLink 2 link of the service or the CLI: open a pymavlink-style URL, send, receive.

URLs (pymavlink's spelling, README.md):

- ``udpin:HOST:PORT`` (also ``udp:``): bind and listen; answer the peer (see *peer pinning*).
  Port 0 binds an ephemeral port (tests read it back from :attr:`MavlinkLink.local_address`).
- ``udpout:HOST:PORT``: send to HOST:PORT from an ephemeral port; replies arrive there.
- ``tcp:HOST:PORT``: TCP client.
- ``/dev/ttyX[,BAUD]`` (or ``COMn[,BAUD]``): serial port through pyserial, 115200 baud default.

Receiving never raises on bad input: bytes that are not MAVLink, bad CRCs, bad lengths and
messages of ids the dialect lacks are counted in :attr:`MavlinkLink.stats` and dropped. Each
UDP datagram is parsed on its own (a truncated datagram is counted and its remainder discarded)
so one damaged packet cannot swallow the next good one.

Peer pinning (udpin): before anything is known the link answers whoever sent last, as pymavlink
does. Once a HEARTBEAT from the target (system 1, component 1 by default) arrives, its address
is pinned: packets from other addresses are still read (a ground tool routed through the
autopilot arrives from the pinned address anyway) but never change where setpoints go. The pin
moves only if the pinned address has been silent for ``repin_after_s`` (wall clock) and the
target's HEARTBEAT arrives from a new address (the autopilot restarted on another port), or
when :meth:`MavlinkLink.unpin` is called.

Signing: :class:`SigningConfig` is the hook for MAVLink 2 message signing (secret key, link id);
outgoing messages are signed and incoming ones must carry a valid signature unless
``accept_unsigned`` is set. Messages that fail the check are counted as ``bad_signature``, and
within it as ``replayed`` (a timestamp not newer than its stream's, from any address: one
:class:`~geoavoid_mav.mavlink.signing.SignatureVerifier` serves every per-sender parser) or
``unsigned``; none of them reaches the caller.

Spoofing (udpin, hostile-input hardening): once the target is pinned, a packet from another
address that claims the target's own ids (system and component) is dropped and counted as
``spoofed``: the autopilot speaks from its pinned address, so such a packet is a forgery or a
loop, and taking its LOCAL_POSITION_NED or HEARTBEAT would let a stranger steer guidance.
"""

from __future__ import annotations

import collections
import contextlib
import os
import select
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from enum import Enum
from typing import Any, Protocol, cast

from geoavoid_mav.errors import ConfigError, LinkError
from geoavoid_mav.mavlink.messages import (
    AUTOPILOT_COMPONENT_ID,
    SERVICE_COMPONENT_ID,
    SYSTEM_ID,
    mavlink,
)
from geoavoid_mav.mavlink.profiles import AutopilotProfile, profile_for_autopilot
from geoavoid_mav.mavlink.signing import SignatureFailure, SignatureVerifier, configure_encoder
from geoavoid_mav.mavlink.typed import Heartbeat, Message

Address = tuple[str, int]

_UDP_MAX_DATAGRAM = 65535
_MAX_READS_PER_CALL = 2048  # bounds one drain so a flood cannot starve the caller's loop
_MAX_PARSERS = 64  # per-sender parser states kept (UDP), bounded against floods
_HEARTBEAT_PERIOD_S = 1.0
_DEFAULT_BAUD = 115200


class Transport(Enum):
    """How a URL reaches its peer."""

    UDP_IN = "udpin"
    UDP_OUT = "udpout"
    TCP = "tcp"
    SERIAL = "serial"


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection URL.

    Fields:
        transport: which transport.
        host: host name or address (UDP/TCP), or the serial device path.
        port: UDP/TCP port (0 for udpin = ephemeral); the baud rate for serial.
    """

    transport: Transport
    host: str
    port: int

    @classmethod
    def parse(cls, url: str) -> Endpoint:
        """Parse a pymavlink URL; ConfigError naming the URL and the wrong part otherwise."""
        text = url.strip()
        if not text:
            raise ConfigError("connection URL: empty")
        if text.startswith("/dev/") or text.upper().startswith("COM"):
            device, _, baud_text = text.partition(",")
            baud = _DEFAULT_BAUD
            if baud_text:
                if not baud_text.isdigit() or int(baud_text) <= 0:
                    raise ConfigError(f"connection URL {url!r}: baud {baud_text!r} is not a rate")
                baud = int(baud_text)
            return cls(Transport.SERIAL, device, baud)
        scheme, sep, rest = text.partition(":")
        schemes = {
            "udpin": Transport.UDP_IN,
            "udp": Transport.UDP_IN,
            "udpout": Transport.UDP_OUT,
            "tcp": Transport.TCP,
        }
        if not sep or scheme not in schemes:
            raise ConfigError(
                f"connection URL {url!r}: scheme {scheme!r} is not one of "
                "udpin, udp, udpout, tcp or a serial device /dev/...[,baud]"
            )
        host, sep, port_text = rest.rpartition(":")
        if not sep or not host:
            raise ConfigError(f"connection URL {url!r}: expected {scheme}:HOST:PORT")
        if not port_text.isdigit():
            raise ConfigError(f"connection URL {url!r}: port {port_text!r} is not a number")
        port = int(port_text)
        transport = schemes[scheme]
        lowest = 0 if transport is Transport.UDP_IN else 1
        if not lowest <= port <= 65535:
            raise ConfigError(f"connection URL {url!r}: port {port} out of range {lowest}..65535")
        return cls(transport, host, port)


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 signing (hook; a later issue hardens key handling).

    Fields:
        secret_key: the 32-byte shared secret.
        link_id: this link's id in the signature block (0..255).
        accept_unsigned: also accept incoming messages without a signature.
    """

    secret_key: bytes
    link_id: int = 0
    accept_unsigned: bool = False

    def __post_init__(self) -> None:
        if len(self.secret_key) != 32:
            raise ConfigError(f"signing.secret_key: {len(self.secret_key)} bytes, expected 32")
        if not 0 <= self.link_id <= 255:
            raise ConfigError(f"signing.link_id: {self.link_id} out of range 0..255")


@dataclass(frozen=True)
class LinkStats:
    """Counters of one link since it was opened (a snapshot).

    Fields:
        datagrams_received: UDP datagrams or stream reads.
        bytes_received: bytes read.
        messages_received: well-formed messages returned by ``recv``.
        bad_data: chunks dropped as not MAVLink, bad CRC, bad length (pymavlink BAD_DATA).
        bad_signature: messages refused by the signing check (all reasons; the next two
            count parts of it).
        replayed: of those, signed messages with an old timestamp (replay, stale stream).
        unsigned: of those, unsigned messages (signing on, unsigned not accepted).
        spoofed: packets from a non-pinned address claiming the target's ids (dropped;
            counted in foreign_packets too).
        truncated: datagrams that ended inside a message (remainder discarded).
        unknown_messages: well-formed messages of an id the dialect lacks (dropped).
        foreign_packets: packets from an address other than the pinned peer (still read).
        messages_sent: messages written.
        send_dropped: messages not sent because no peer address is known yet, or the OS
            refused the write.
        repins: times the pin moved to a new address after the old one fell silent.
    """

    datagrams_received: int = 0
    bytes_received: int = 0
    messages_received: int = 0
    bad_data: int = 0
    bad_signature: int = 0
    replayed: int = 0
    unsigned: int = 0
    spoofed: int = 0
    truncated: int = 0
    unknown_messages: int = 0
    foreign_packets: int = 0
    messages_sent: int = 0
    send_dropped: int = 0
    repins: int = 0


@dataclass(frozen=True)
class AutopilotInfo:
    """What the autopilot's HEARTBEAT says about it.

    Fields:
        system_id / component_id: the sender's MAVLink ids.
        autopilot: HEARTBEAT.autopilot (MAV_AUTOPILOT: 3 ArduPilot, 12 PX4).
        vehicle_type: HEARTBEAT.type (MAV_TYPE, 2 = quadrotor).
        base_mode / custom_mode: the mode words of that heartbeat.
    """

    system_id: int
    component_id: int
    autopilot: int
    vehicle_type: int
    base_mode: int
    custom_mode: int

    @property
    def profile(self) -> AutopilotProfile:
        """The :mod:`~geoavoid_mav.mavlink.profiles` entry of this autopilot (LinkError if none)."""
        return profile_for_autopilot(self.autopilot)


class MessageLink(Protocol):
    """What the command, mission and setpoint helpers need from a link."""

    @property
    def mav(self) -> mavlink.MAVLink: ...

    @property
    def source_system(self) -> int: ...

    @property
    def source_component(self) -> int: ...

    def send(self, msg: Message) -> None: ...

    def recv(self, timeout_s: float) -> list[Message]: ...

    def heartbeat_due(self, now_s: float) -> bool: ...

    def send_heartbeat(self, now_s: float | None = None) -> None: ...


class _Writer:
    """The file-like object pymavlink's encoder writes packed messages to."""

    def __init__(self, link: MavlinkLink) -> None:
        self._link = link

    def write(self, data: bytes) -> None:
        self._link._write(bytes(data))


def _new_parser(
    signing: SigningConfig | None, verifier: SignatureVerifier | None = None
) -> mavlink.MAVLink:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    if signing is not None:
        parser.signing.secret_key = signing.secret_key
        if verifier is not None:
            verifier.install(parser)
        if signing.accept_unsigned:
            parser.signing.allow_unsigned_callback = lambda _mav, _msg_id: True
    return parser


def _discard_partial(parser: mavlink.MAVLink) -> bool:
    """Drop bytes of an unfinished message left in a parser; True if there were any.

    pymavlink keeps them to join with the next read, right for a byte stream, wrong for UDP
    where a datagram holds whole messages.
    """
    if parser.buf_len() == 0:
        return False
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mavlink.HEADER_LEN_V1 + 2
    return True


class MavlinkLink:
    """A MAVLink 2 connection: :meth:`open` it, then :meth:`recv`, :meth:`send`, heartbeat.

    Not thread-safe: one loop owns it. Wall-clock time (``time.monotonic``) is used only for
    receive timeouts, the heartbeat schedule and the re-pin silence.
    """

    def __init__(
        self,
        endpoint: Endpoint,
        handle: Any,
        *,
        url: str,
        source_system: int,
        source_component: int,
        target_system: int,
        target_component: int,
        signing: SigningConfig | None,
        repin_after_s: float | None,
        clock: Callable[[], float],
        destination: Address | None = None,
    ) -> None:
        self.url = url
        self.endpoint = endpoint
        self._handle = handle
        self._source_system = source_system
        self._source_component = source_component
        self.target_system = target_system
        self.target_component = target_component
        self._signing = signing
        self._repin_after_s = repin_after_s
        self._clock = clock
        self._encoder = mavlink.MAVLink(
            _Writer(self), srcSystem=source_system, srcComponent=source_component
        )
        self._verifier: SignatureVerifier | None = None
        if signing is not None:
            # The signing clock is real (UTC) time, so a restarted node's timestamps keep
            # increasing (geoavoid_mav.mavlink.signing); no other use of wall time depends on it.
            configure_encoder(self._encoder, signing.secret_key, signing.link_id)
            self._verifier = SignatureVerifier(signing.secret_key)
        self._parsers: dict[Address | None, mavlink.MAVLink] = {}
        self._counts: collections.Counter[str] = collections.Counter()
        self._backlog: collections.deque[Message] = collections.deque(maxlen=4096)
        self._destination: Address | None = destination
        self._pinned: Address | None = None
        self._pinned_heard_s = -float("inf")
        self._last_heartbeat_s = -float("inf")
        self._closed = False
        #: called with every raw frame sent and every frame received and accepted (the
        #: service's flight record, geoavoid_mav.tlog); None: nothing recorded
        self.recorder: Callable[[bytes], None] | None = None

    # ------------------------------------------------------------------ opening

    @classmethod
    def open(
        cls,
        url: str,
        *,
        source_system: int = SYSTEM_ID,
        source_component: int = SERVICE_COMPONENT_ID,
        signing: SigningConfig | None = None,
        target_system: int = SYSTEM_ID,
        target_component: int = AUTOPILOT_COMPONENT_ID,
        repin_after_s: float | None = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> MavlinkLink:
        """Open ``url`` (see the module docstring); ConfigError for a bad URL or id,
        LinkError when the OS refuses (port in use, no such device, connection refused)."""
        for name, value in (
            ("source_system", source_system),
            ("source_component", source_component),
            ("target_system", target_system),
        ):
            if not 1 <= int(value) <= 255:
                raise ConfigError(f"{name}: {value} out of range 1..255")
        if not 0 <= int(target_component) <= 255:
            raise ConfigError(f"target_component: {target_component} out of range 0..255")
        endpoint = Endpoint.parse(url)
        destination: Address | None = None
        if endpoint.transport is Transport.UDP_OUT:
            try:
                destination = (socket.gethostbyname(endpoint.host), endpoint.port)
            except OSError as error:
                raise LinkError(f"{url}: cannot resolve {endpoint.host!r}: {error}") from error
        handle = _open_handle(endpoint, url)
        return cls(
            endpoint,
            handle,
            url=url,
            source_system=int(source_system),
            source_component=int(source_component),
            target_system=int(target_system),
            target_component=int(target_component),
            signing=signing,
            repin_after_s=repin_after_s,
            clock=clock,
            destination=destination,
        )

    def close(self) -> None:
        """Close the socket or port (idempotent)."""
        if not self._closed:
            self._closed = True
            with contextlib.suppress(OSError):
                self._handle.close()

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ properties

    @property
    def mav(self) -> mavlink.MAVLink:
        """The encoder (``link.mav.command_long_encode(...)``); its ids are this link's."""
        return self._encoder

    @property
    def source_system(self) -> int:
        return self._source_system

    @property
    def source_component(self) -> int:
        return self._source_component

    @property
    def peer_address(self) -> Address | None:
        """Where messages go now (None while a udpin link has heard nobody)."""
        return self._destination

    @property
    def pinned_address(self) -> Address | None:
        """The autopilot's pinned address (udpin), or None before its first HEARTBEAT."""
        return self._pinned

    @property
    def local_address(self) -> Address | None:
        """The bound (host, port) of a UDP/TCP link, None for serial."""
        if self.endpoint.transport is Transport.SERIAL:
            return None
        host, port = self._handle.getsockname()[:2]
        return str(host), int(port)

    @property
    def stats(self) -> LinkStats:
        return LinkStats(**{name: self._counts[name] for name in LinkStats.__dataclass_fields__})

    def fileno(self) -> int:
        """For ``select``: readable when bytes have arrived."""
        return int(self._handle.fileno())

    def unpin(self) -> None:
        """Forget the pinned autopilot address (the next target HEARTBEAT pins again)."""
        self._pinned = None

    # ------------------------------------------------------------------ sending

    def send(self, msg: Message) -> None:
        """Encode with this link's ids and sequence, and write to the peer.

        Never raises for a missing peer or an OS refusal; both are counted in ``send_dropped``.
        """
        self._encoder.send(msg)

    def _write(self, data: bytes) -> None:
        transport = self.endpoint.transport
        try:
            if transport in (Transport.UDP_IN, Transport.UDP_OUT):
                if self._destination is None:
                    self._counts["send_dropped"] += 1
                    return
                self._handle.sendto(data, self._destination)
            elif transport is Transport.TCP:
                self._handle.sendall(data)
            else:
                self._handle.write(data)
        except OSError:
            self._counts["send_dropped"] += 1
            return
        self._counts["messages_sent"] += 1
        if self.recorder is not None:
            self.recorder(data)

    def send_heartbeat(self, now_s: float | None = None) -> None:
        """Our HEARTBEAT: MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE."""
        self._last_heartbeat_s = self._clock() if now_s is None else now_s
        self.send(
            self._encoder.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        )

    def heartbeat_due(self, now_s: float) -> bool:
        """True once a second (wall clock): call :meth:`send_heartbeat` then."""
        return now_s - self._last_heartbeat_s >= _HEARTBEAT_PERIOD_S

    # ------------------------------------------------------------------ receiving

    def recv(self, timeout_s: float, max_datagrams: int | None = None) -> list[Message]:
        """Every message available now, waiting at most ``timeout_s`` for the first.

        ``max_datagrams`` bounds how many datagrams (reads, for a stream) one call parses, so a
        caller with a deadline (the service's setpoint tick) gets control back between bursts
        of a flood; the rest stay queued in the socket for the next call. Returns an empty list
        on timeout. Never raises on malformed input (counted); raises LinkError only when the
        link itself is gone (TCP closed, serial unplugged).
        """
        limit = _MAX_READS_PER_CALL if max_datagrams is None else max(1, int(max_datagrams))
        if self._backlog:
            out = list(self._backlog)
            self._backlog.clear()
            out.extend(self._drain(limit))
            return out
        deadline = self._clock() + max(0.0, timeout_s)
        while True:
            out = self._drain(limit)
            if out:
                return out
            remaining = deadline - self._clock()
            if remaining <= 0.0:
                return []
            try:
                readable, _, _ = select.select([self._handle], [], [], remaining)
            except InterruptedError:
                continue
            if not readable:
                return []

    #: datagrams (reads) the newest :meth:`recv` call took from the socket: fewer than its
    #: ``max_datagrams`` means the socket was drained
    last_recv_datagrams = 0

    def _drain(self, limit: int = _MAX_READS_PER_CALL) -> list[Message]:
        out: list[Message] = []
        self.last_recv_datagrams = 0
        for data, address in self._read_chunks(limit):
            self.last_recv_datagrams += 1
            self._counts["datagrams_received"] += 1
            self._counts["bytes_received"] += len(data)
            self._parse(data, address, out)
        return out

    def _read_chunks(
        self, limit: int = _MAX_READS_PER_CALL
    ) -> Iterator[tuple[bytes, Address | None]]:
        transport = self.endpoint.transport
        for _ in range(min(limit, _MAX_READS_PER_CALL)):
            try:
                if transport in (Transport.UDP_IN, Transport.UDP_OUT):
                    data, address = self._handle.recvfrom(_UDP_MAX_DATAGRAM)
                    yield data, (str(address[0]), int(address[1]))
                    continue
                if transport is Transport.TCP:
                    data = self._handle.recv(_UDP_MAX_DATAGRAM)
                    if not data:
                        raise LinkError(f"{self.url}: connection closed by the peer")
                else:
                    waiting = self._handle.in_waiting
                    if not waiting:
                        return
                    data = self._handle.read(waiting)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                # An ICMP port-unreachable from an earlier send; nothing to read.
                return
            except OSError as error:
                raise LinkError(f"{self.url}: {error}") from error
            yield data, None

    def _parse(self, data: bytes, address: Address | None, out: list[Message]) -> None:
        parser = self._parsers.get(address)
        if parser is None:
            if len(self._parsers) >= _MAX_PARSERS:
                # Many senders (a port scan, a flood): forget all but the pinned peer's state.
                keep = self._parsers.get(self._pinned)
                self._parsers = {} if keep is None else {self._pinned: keep}
            parser = _new_parser(self._signing, self._verifier)
            self._parsers[address] = parser
        messages = parser.parse_buffer(data) or []
        if address is not None and _discard_partial(parser):
            self._counts["truncated"] += 1
        for msg in messages:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                signature = getattr(msg, "reason", "") == "Invalid signature"
                if signature:
                    self._counts["bad_signature"] += 1
                    detail = self._signature_refusal(msg)
                    if detail:
                        self._counts[detail] += 1
                else:
                    self._counts["bad_data"] += 1
                continue
            if kind.startswith("UNKNOWN_"):
                self._counts["unknown_messages"] += 1
                continue
            if address is not None and self._spoofed(msg, address):
                self._counts["spoofed"] += 1
                self._counts["foreign_packets"] += 1
                continue
            if address is not None:
                self._note_sender(msg, address)
            self._counts["messages_received"] += 1
            if self.recorder is not None:
                self.recorder(bytes(msg.get_msgbuf()))
            out.append(msg)

    def _signature_refusal(self, msg: Message) -> str:
        """The detail counter of one signing refusal: unsigned, replayed or none (forged)."""
        data = bytes(getattr(msg, "data", b""))
        signed = len(data) > 2 and data[0] == mavlink.PROTOCOL_MARKER_V2 and data[2] & 0x01
        if not signed:
            return "unsigned"
        verifier = self._verifier
        failure = verifier.last_failure if verifier is not None else None
        if failure in (SignatureFailure.REPLAY, SignatureFailure.STALE_STREAM):
            return "replayed"
        return ""

    def _spoofed(self, msg: Message, address: Address) -> bool:
        """A non-pinned sender claiming the pinned target's ids (see the module docstring)."""
        return (
            self.endpoint.transport is Transport.UDP_IN
            and self._pinned is not None
            and address != self._pinned
            and msg.get_srcSystem() == self.target_system
            and msg.get_srcComponent() == self.target_component
            and (
                self._repin_after_s is None
                or self._clock() - self._pinned_heard_s < self._repin_after_s
            )
        )

    def _note_sender(self, msg: Message, address: Address) -> None:
        """Peer pinning (udpin): who gets our messages."""
        if self.endpoint.transport is not Transport.UDP_IN:
            return
        now_s = self._clock()
        if (
            msg.get_type() == "HEARTBEAT"
            and msg.get_srcSystem() == self.target_system
            and msg.get_srcComponent() == self.target_component
        ):
            if self._pinned is None:
                self._pinned = address
            elif (
                address != self._pinned
                and self._repin_after_s is not None
                and now_s - self._pinned_heard_s >= self._repin_after_s
            ):
                self._pinned = address
                self._counts["repins"] += 1
        if self._pinned is None:
            self._destination = address
            return
        if address == self._pinned:
            self._pinned_heard_s = now_s
            self._destination = address
        else:
            self._counts["foreign_packets"] += 1

    def wait_heartbeat(self, timeout_s: float) -> AutopilotInfo:
        """Wait for the target autopilot's HEARTBEAT, sending our own once a second.

        Every message received meanwhile, that HEARTBEAT included, is kept for the next
        :meth:`recv` (so a dispatcher fed from ``recv`` sees them all). LinkError names the URL,
        ids and timeout when none arrives in time.
        """
        deadline = self._clock() + timeout_s
        kept: list[Message] = []
        try:
            while True:
                now_s = self._clock()
                if self.heartbeat_due(now_s):
                    self.send_heartbeat(now_s)
                remaining = deadline - now_s
                if remaining <= 0.0:
                    raise LinkError(
                        f"no HEARTBEAT from system {self.target_system} component "
                        f"{self.target_component} on {self.url} within {timeout_s:g} s"
                    )
                for msg in self.recv(min(remaining, _HEARTBEAT_PERIOD_S)):
                    if (
                        msg.get_type() == "HEARTBEAT"
                        and msg.get_srcSystem() == self.target_system
                        and msg.get_srcComponent() == self.target_component
                    ):
                        kept.append(msg)
                        msg = cast(Heartbeat, msg)  # its type name was checked just above
                        return AutopilotInfo(
                            system_id=msg.get_srcSystem(),
                            component_id=msg.get_srcComponent(),
                            autopilot=int(msg.autopilot),
                            vehicle_type=int(msg.type),
                            base_mode=int(msg.base_mode),
                            custom_mode=int(msg.custom_mode),
                        )
                    kept.append(msg)
        finally:
            self._backlog.extend(kept)


def _open_handle(endpoint: Endpoint, url: str) -> Any:
    """The OS-level socket or serial port of an endpoint, non-blocking."""
    try:
        if endpoint.transport in (Transport.UDP_IN, Transport.UDP_OUT):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            if endpoint.transport is Transport.UDP_IN:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind((endpoint.host, endpoint.port))
            sock.setblocking(False)
            return sock
        if endpoint.transport is Transport.TCP:
            sock = socket.create_connection((endpoint.host, endpoint.port), timeout=5.0)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(False)
            return sock
        if not os.path.exists(endpoint.host) and endpoint.host.startswith("/dev/"):
            raise LinkError(f"{url}: no such serial device {endpoint.host}")
        # pyserial is optional (a dev extra): only serial links need it.
        import serial  # noqa: PLC0415

        return serial.Serial(endpoint.host, endpoint.port, timeout=0, write_timeout=0.1)
    except (OSError, ValueError, ImportError) as error:
        raise LinkError(f"{url}: cannot open: {error}") from error
