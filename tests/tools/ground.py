"""A minimal ground tool over real UDP on 127.0.0.1, speaking MAVLink 2 with pymavlink's
encoder and parser (not mavutil, whose MAVLink version depends on import-time environment).

It is the ``udpin`` side of a SITL ``--out udpout:127.0.0.1:PORT`` endpoint: it binds the port
first (so nothing the SITL sends early is lost), learns the SITL's address from the first
datagram, and sends its own messages back there, as MAVProxy or QGroundControl would.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.tools.net import LOOPBACK

Predicate = Callable[[mavlink.MAVLink_message], bool]


class UdpGround:
    """One ground tool: a UDP socket on 127.0.0.1 (``port``), its ids, and what it received."""

    def __init__(self, system: int = 255, component: int = 190, port: int = 0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((LOOPBACK, port))
        self.port = int(self.sock.getsockname()[1])
        self.ids = (system, component)
        self.encoder = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.received: list[mavlink.MAVLink_message] = []

    @property
    def out_url(self) -> str:
        """The SITL's ``--out`` for this tool."""
        return f"udpout:{LOOPBACK}:{self.port}"

    def send(self, msg: mavlink.MAVLink_message) -> None:
        if self.peer is None:
            raise AssertionError("no datagram from the SITL yet: its address is unknown")
        self.sock.sendto(msg.pack(self.encoder), self.peer)

    def poll(self, timeout_s: float) -> list[mavlink.MAVLink_message]:
        """Receive what arrives within ``timeout_s`` (returns after the first datagram)."""
        self.sock.settimeout(max(timeout_s, 1e-3))
        try:
            data, address = self.sock.recvfrom(65535)
        except TimeoutError:
            return []
        if address[0] != LOOPBACK:
            raise AssertionError(f"datagram from {address}: only loopback is expected")
        self.peer = address
        messages = self.parser.parse_buffer(data) or []
        got = [m for m in messages if m.get_type() != "BAD_DATA"]
        self.received.extend(got)
        return got

    def wait(self, predicate: Predicate | str, timeout_s: float) -> mavlink.MAVLink_message:
        """The first *new* message matching ``predicate`` (or of that type name)."""
        match = _matcher(predicate)
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            for msg in self.poll(remaining):
                if match(msg):
                    return msg
        raise AssertionError(f"nothing matching {predicate!r} within {timeout_s} s")

    def collect(self, predicate: Predicate | str, duration_s: float) -> list:
        """Every new message matching ``predicate`` during ``duration_s``."""
        match = _matcher(predicate)
        found = []
        deadline = time.monotonic() + duration_s
        while (remaining := deadline - time.monotonic()) > 0:
            found.extend(m for m in self.poll(remaining) if match(m))
        return found

    def close(self) -> None:
        self.sock.close()


def _matcher(predicate: Predicate | str) -> Predicate:
    if isinstance(predicate, str):
        name = predicate
        return lambda m: m.get_type() == name
    return predicate
