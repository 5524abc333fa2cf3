"""A small sd_notify(3) client: tells systemd the service is ready, alive, or stopping.

The protocol: newline-separated ``VARIABLE=value`` assignments in one datagram to the
AF_UNIX socket named by ``$NOTIFY_SOCKET`` — a filesystem path (``/run/systemd/notify``) or,
with a leading ``@``, a name in the abstract namespace (the ``@`` becomes a NUL byte). Without
``$NOTIFY_SOCKET`` (not started by systemd, or ``NotifyAccess=none``) every call is a no-op.

``$WATCHDOG_USEC`` (set by systemd when the unit has ``WatchdogSec=``) is the deadline between
two ``WATCHDOG=1``; sd_watchdog_enabled(3) recommends pinging at half of it, which
:attr:`SdNotifier.watchdog_interval_s` gives and :meth:`SdNotifier.watchdog_if_due` follows
on the injected clock. ``$WATCHDOG_PID``, when set, names the process the watchdog is for.

A failed send never raises (the flight must not stop because the notify socket went away):
it is counted in :attr:`SdNotifier.send_errors` with the last error kept. Nor does a send
wait: the kernel queues few datagrams per unix socket (``net.unix.max_dgram_qlen``, often
10), and a blocking send to a reader that fell behind would stall the guidance loop it is
called from until the reader caught up; a datagram the full queue refuses is counted instead.
Malformed environment values raise :class:`~geoavoid_mav.errors.ConfigError` naming the
variable.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Mapping

from geoavoid_mav.errors import ConfigError

Clock = Callable[[], float]


def parse_watchdog_usec(environ: Mapping[str, str], pid: int | None = None) -> float | None:
    """Watchdog deadline in seconds from ``WATCHDOG_USEC`` (None: no watchdog for this process)."""
    raw = environ.get("WATCHDOG_USEC")
    if raw is None or raw == "":
        return None
    owner = environ.get("WATCHDOG_PID")
    if owner:
        try:
            owner_pid = int(owner)
        except ValueError:
            raise ConfigError(f"WATCHDOG_PID: {owner!r} is not a process id") from None
        if owner_pid != (os.getpid() if pid is None else pid):
            return None  # the watchdog is for another process (e.g. our parent)
    try:
        usec = int(raw)
    except ValueError:
        raise ConfigError(f"WATCHDOG_USEC: {raw!r} is not a whole number of microseconds") from None
    if usec <= 0:
        raise ConfigError(f"WATCHDOG_USEC: {usec} must be positive")
    return usec / 1e6


def socket_address(notify_socket: str) -> str | bytes:
    """``$NOTIFY_SOCKET`` -> the address ``socket.sendto`` takes (abstract names as bytes)."""
    if notify_socket.startswith("@"):
        return b"\0" + notify_socket[1:].encode()
    if notify_socket.startswith("/"):
        return notify_socket
    raise ConfigError(
        f"NOTIFY_SOCKET: {notify_socket!r} is neither an absolute path nor an @abstract name"
    )


class SdNotifier:
    """sd_notify over ``$NOTIFY_SOCKET`` (module doc); the clock paces the watchdog."""

    def __init__(
        self,
        environ: Mapping[str, str] | None = None,
        clock: Clock = time.monotonic,
    ) -> None:
        env = os.environ if environ is None else environ
        raw = env.get("NOTIFY_SOCKET", "")
        self._address = socket_address(raw) if raw else None
        self.watchdog_timeout_s = parse_watchdog_usec(env) if self._address else None
        self._clock = clock
        self._socket: socket.socket | None = None
        self._last_ping_s = -float("inf")
        self.sent = 0
        self.send_errors = 0
        self.last_error = ""

    @property
    def enabled(self) -> bool:
        """True when there is a notify socket to talk to."""
        return self._address is not None

    @property
    def watchdog_interval_s(self) -> float | None:
        """How often to send ``WATCHDOG=1``: half the deadline, None without a watchdog."""
        return None if self.watchdog_timeout_s is None else self.watchdog_timeout_s / 2.0

    def notify(self, *assignments: str) -> bool:
        """Send ``VARIABLE=value`` lines in one datagram; False if disabled or the send failed."""
        if self._address is None:
            return False
        for line in assignments:
            if "=" not in line or "\n" in line:
                raise ValueError(f"sd_notify assignment {line!r}: need one VARIABLE=value line")
        payload = "\n".join(assignments).encode()
        try:
            if self._socket is None:
                self._socket = socket.socket(
                    socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC
                )
            self._socket.sendto(payload, socket.MSG_DONTWAIT, self._address)
        except OSError as error:
            self.send_errors += 1
            self.last_error = f"{type(error).__name__}: {error}"
            return False
        self.sent += 1
        return True

    def ready(self, status: str = "") -> None:
        """``READY=1`` (the unit becomes active), with an optional STATUS line."""
        if status:
            self.notify("READY=1", _status_line(status))
        else:
            self.notify("READY=1")

    def status(self, text: str) -> None:
        """``STATUS=...``, shown by ``systemctl status``."""
        self.notify(_status_line(text))

    def watchdog(self) -> None:
        """``WATCHDOG=1`` now (the guidance loop is alive)."""
        if self.notify("WATCHDOG=1"):
            self._last_ping_s = self._clock()

    def watchdog_if_due(self) -> bool:
        """Ping when half the deadline has passed since the last ping; True if it pinged."""
        interval = self.watchdog_interval_s
        if interval is None or self._clock() - self._last_ping_s < interval:
            return False
        before = self.sent
        self.watchdog()
        return self.sent > before

    def stopping(self) -> None:
        """``STOPPING=1`` (shutting down on purpose)."""
        self.notify("STOPPING=1")

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close()
            self._socket = None


def _status_line(text: str) -> str:
    # One datagram line per assignment: a newline in the text would start a bogus variable.
    return "STATUS=" + " ".join(str(text).split("\n"))
