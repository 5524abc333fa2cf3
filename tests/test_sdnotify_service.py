"""The unit's notify contract end to end: ``geoavoid serve`` (a real subprocess) tells a real
notify socket READY=1 only once the autopilot link is up, pings WATCHDOG=1 from its loop, and
says STOPPING=1 on SIGTERM.

It runs under the kernel's memory-deny-write-execute (prctl PR_SET_MDWE, Linux >= 6.3, what
the unit's ``MemoryDenyWriteExecute=yes`` enforces), so a dependency that needs W+X memory
would fail here rather than on the vehicle."""

from __future__ import annotations

import os
import socket
import struct
import sys
import time
import uuid

from tests.tools.net import free_udp_port
from tests.tools.processes import REPO_ROOT, Process, geoavoid

# prctl(PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN) survives execve; then run the CLI.
_UNDER_MDWE = (
    "import ctypes, os, sys\n"
    "if ctypes.CDLL(None, use_errno=True).prctl(65, 1, 0, 0, 0) != 0:\n"
    "    sys.exit('PR_SET_MDWE failed: errno %d' % ctypes.get_errno())\n"
    "print('mdwe on', flush=True)\n"
    "os.execv(sys.executable, [sys.executable, '-m', 'geoavoid_mav', *sys.argv[1:]])\n"
)


# The kernel stamps each datagram as it is queued (SO_TIMESTAMPNS, 35 on Linux's generic and
# x86 ABIs): the gaps are then the service's, not this test's own scheduling on a busy machine.
_SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("qq")


def _receive(sock: socket.socket, timeout_s: float) -> tuple[float, str] | None:
    """One datagram and the wall time the kernel queued it; None on timeout."""
    sock.settimeout(timeout_s)
    try:
        data, ancillary, _flags, _addr = sock.recvmsg(4096, socket.CMSG_SPACE(_TIMESPEC.size))
    except TimeoutError:
        return None
    for level, kind, raw in ancillary:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
            seconds, nanoseconds = _TIMESPEC.unpack(raw[: _TIMESPEC.size])
            return seconds + nanoseconds * 1e-9, data.decode()
    raise AssertionError("the kernel gave no SO_TIMESTAMPNS for a datagram")


def _datagrams(sock: socket.socket, duration_s: float) -> list[tuple[float, str]]:
    out = []
    deadline = time.monotonic() + duration_s
    while (left := deadline - time.monotonic()) > 0:
        got = _receive(sock, left)
        if got is None:
            break
        out.append(got)
    return out


def _wait_for(sock: socket.socket, text: str, timeout_s: float, seen: list[str]) -> float:
    """Kernel time of the first datagram with the line ``text``."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        got = _receive(sock, left)
        if got is None:
            break
        seen.append(got[1])
        if text in got[1].split("\n"):
            return got[0]
    raise AssertionError(f"no {text!r} within {timeout_s} s; got {seen[-10:]}")


def test_serve_is_ready_only_with_a_link_and_keeps_the_watchdog_fed() -> None:
    name = f"geoavoid-notify-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    port = free_udp_port()
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO_ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    env["NOTIFY_SOCKET"] = "@" + name
    env["WATCHDOG_USEC"] = "2000000"  # a 2 s deadline: ping at least every second
    serve = Process(
        [sys.executable, "-c", _UNDER_MDWE, "serve", "--connect", f"udpin:127.0.0.1:{port}"],
        env=env,
    )
    sitl = None
    try:
        # No autopilot yet: however long it runs, the service must not claim to be ready.
        before = _datagrams(sock, 4.0)
        assert serve.proc.poll() is None, serve.drain()[-20:]
        assert not any("READY=1" in m.split("\n") for _, m in before), before
        sitl = geoavoid("sitl", "--autopilot", "px4", "--out", f"udpout:127.0.0.1:{port}")
        seen: list[str] = []
        ready_at = _wait_for(sock, "READY=1", 60.0, seen)
        after = _datagrams(sock, 5.0)
        pings = [t for t, m in after if "WATCHDOG=1" in m.split("\n")]
        assert len(pings) >= 3, after  # about one a second
        # Gaps between the kernel's stamps: a gap past the deadline is a restart.
        gaps = [b - a for a, b in zip([ready_at, *pings], pings, strict=False)]
        assert max(gaps) < 2.0, gaps
        assert "mdwe on" in serve.drain()
        serve.proc.send_signal(15)
        seen_stop: list[str] = []
        _wait_for(sock, "STOPPING=1", 10.0, seen_stop)
        assert serve.proc.wait(timeout=10.0) == 0
    finally:
        serve.stop()
        if sitl is not None:
            sitl.stop()
        sock.close()
