"""A notify socket read as systemd reads it: continuously, from a thread.

A test that only read its socket at the end would let the kernel's small per-socket queue
(``net.unix.max_dgram_qlen``, 10 here) fill while the service runs; the service then drops
what does not fit (it never waits), so what the test counts would depend on how long the test
took, that is on the machine's load.
"""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path


class NotifyListener:
    """A unix datagram socket at ``path`` whose every datagram is kept, split into lines."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.bind(str(path))
        self._sock.settimeout(0.1)
        self._lines: list[str] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            with self._lock:
                self._lines.extend(data.decode().split("\n"))

    @property
    def lines(self) -> list[str]:
        """Every line received so far, in order."""
        with self._lock:
            return list(self._lines)

    def wait_count(self, line: str, count: int, timeout_s: float) -> None:
        """Wait until ``line`` was received ``count`` times (AssertionError after
        ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        while self.lines.count(line) < count:
            if time.monotonic() > deadline:
                raise AssertionError(f"{line!r} not {count} times in {timeout_s} s: {self.lines}")
            time.sleep(0.05)

    def close(self) -> list[str]:
        """Stop reading (after what is queued has been read); every line received."""
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:  # let the thread take what is still queued
            before = len(self.lines)
            time.sleep(0.2)
            if len(self.lines) == before:
                break
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sock.close()
        return self.lines
