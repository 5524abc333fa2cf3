"""The autopilot's side of a UDP link, for the tests of the service's own MAVLink layer.

:class:`StandInAutopilot` is a plain UDP socket on 127.0.0.1 with its own pymavlink encoder
(system 1, component 1). It stands in for the ``geoavoid sitl`` subprocess where a test needs a
peer that misbehaves on purpose (pinning, malformed bytes, signing); the SITL tests fly against
the real SITL.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

Message = mavlink.MAVLink_message
Responder = Callable[[Message], list[Message]]


class StandInAutopilot:
    """The autopilot's end of a UDP link, for tests: real socket, real pymavlink bytes.

    ``serve(responder)`` answers in a background thread: ``responder(msg)`` returns the
    messages to send back to the sender. Everything received is kept in ``inbox``.
    """

    def __init__(
        self,
        *,
        system: int = 1,
        component: int = 1,
        autopilot: int = mavlink.MAV_AUTOPILOT_PX4,
        signing_key: bytes | None = None,
    ) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.address = self.sock.getsockname()
        self.mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        if signing_key is not None:
            for side in (self.mav, self.parser):
                side.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.autopilot = autopilot
        self.dest: tuple[str, int] | None = None
        self.inbox: list[Message] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.sock.close()

    def send(self, msg: Message, dest: tuple[str, int] | None = None) -> None:
        self.sock.sendto(msg.pack(self.mav), dest or self.dest)

    def send_raw(self, data: bytes, dest: tuple[str, int] | None = None) -> None:
        self.sock.sendto(data, dest or self.dest)

    def heartbeat(self, custom_mode: int = 0, base_mode: int | None = None) -> Message:
        if base_mode is None:
            base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return self.mav.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR, self.autopilot, base_mode, custom_mode,
            mavlink.MAV_STATE_STANDBY,
        )

    def read(self, timeout_s: float) -> list[tuple[Message, tuple[str, int]]]:
        """What arrives within ``timeout_s`` (returns as soon as something did)."""
        deadline = time.monotonic() + timeout_s
        out: list[tuple[Message, tuple[str, int]]] = []
        while time.monotonic() < deadline and not out:
            try:
                data, address = self.sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                continue
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() != "BAD_DATA":
                    out.append((msg, address))
        return out

    def expect(self, msg_type: str, timeout_s: float = 2.0) -> Message:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for msg, _ in self.read(deadline - time.monotonic()):
                if msg.get_type() == msg_type:
                    return msg
        raise AssertionError(f"no {msg_type} within {timeout_s} s")

    def serve(self, responder: Responder) -> None:
        def loop() -> None:
            while not self._stop.is_set():
                for msg, address in self.read(0.05):
                    with self._lock:
                        self.inbox.append(msg)
                    for answer in responder(msg):
                        self.send(answer, address)

        self._thread = threading.Thread(target=loop, daemon=True)
        self._thread.start()

    def received(self, msg_type: str) -> list[Message]:
        with self._lock:
            return [m for m in self.inbox if m.get_type() == msg_type]
