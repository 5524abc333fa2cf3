"""sd_notify never waits: with nobody reading the notify socket, the sends that the kernel's
queue refuses are counted and return at once (a blocking send hung the guidance loop once
``net.unix.max_dgram_qlen`` datagrams, 10 by default, were waiting)."""

from __future__ import annotations

import socket
import threading
from pathlib import Path

import pytest

from geoavoid_mav.service.sdnotify import SdNotifier

pytestmark = [pytest.mark.integration]  # a real unix datagram socket


def test_a_full_notify_queue_is_counted_never_waited_for(tmp_path: Path) -> None:
    path = tmp_path / "notify.sock"
    reader = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    reader.bind(str(path))
    notifier = SdNotifier({"NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "1000000"})
    sends = 200  # far more than any queue holds

    def send_all() -> None:
        for _ in range(sends):
            notifier.watchdog()

    sender = threading.Thread(target=send_all, daemon=True)
    sender.start()
    sender.join(timeout=30.0)  # a blocked send would hold the thread here for ever
    assert not sender.is_alive(), "a send to the full queue waited"
    assert notifier.sent + notifier.send_errors == sends
    assert 1 <= notifier.sent < sends
    assert notifier.last_error.startswith("BlockingIOError")
    reader.settimeout(0.5)
    queued = 0
    try:
        while True:
            assert reader.recv(4096) == b"WATCHDOG=1"
            queued += 1
    except TimeoutError:
        pass
    assert queued == notifier.sent  # what was counted as sent did arrive
    # Once the reader caught up, sends go through again.
    notifier.watchdog()
    assert reader.recv(4096) == b"WATCHDOG=1"
    reader.close()
