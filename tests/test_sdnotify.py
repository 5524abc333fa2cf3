"""sd_notify client against real AF_UNIX datagram sockets bound by the test."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.service.sdnotify import SdNotifier, parse_watchdog_usec


@pytest.fixture
def path_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(5.0)
    yield str(path), sock
    sock.close()


@pytest.fixture
def abstract_socket() -> Iterator[tuple[str, socket.socket]]:
    name = f"geoavoid-test-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    sock.settimeout(5.0)
    yield "@" + name, sock
    sock.close()


def _recv(sock: socket.socket) -> str:
    return sock.recv(4096).decode()


def test_path_socket_gets_each_message(path_socket: tuple[str, socket.socket]) -> None:
    address, sock = path_socket
    notifier = SdNotifier({"NOTIFY_SOCKET": address})
    assert notifier.enabled
    notifier.ready("link up")
    assert _recv(sock) == "READY=1\nSTATUS=link up"
    notifier.status("tracking\npath")  # a newline would start a bogus assignment
    assert _recv(sock) == "STATUS=tracking path"
    notifier.watchdog()
    assert _recv(sock) == "WATCHDOG=1"
    notifier.stopping()
    assert _recv(sock) == "STOPPING=1"
    assert (notifier.sent, notifier.send_errors) == (4, 0)
    notifier.close()


def test_abstract_namespace_socket(abstract_socket: tuple[str, socket.socket]) -> None:
    address, sock = abstract_socket
    notifier = SdNotifier({"NOTIFY_SOCKET": address})
    notifier.ready()
    assert _recv(sock) == "READY=1"
    notifier.close()


def test_no_socket_is_a_no_op() -> None:
    notifier = SdNotifier({"WATCHDOG_USEC": "1000000"})
    assert not notifier.enabled
    notifier.ready("x")
    notifier.watchdog()
    notifier.stopping()
    assert not notifier.watchdog_if_due()
    assert notifier.watchdog_interval_s is None  # no socket: nobody to ping
    assert (notifier.sent, notifier.send_errors) == (0, 0)


def test_watchdog_paced_at_half_the_deadline_on_the_injected_clock(
    path_socket: tuple[str, socket.socket],
) -> None:
    address, sock = path_socket
    now = [100.0]
    notifier = SdNotifier(
        {"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "4000000", "WATCHDOG_PID": str(os.getpid())},
        clock=lambda: now[0],
    )
    assert notifier.watchdog_timeout_s == 4.0
    assert notifier.watchdog_interval_s == 2.0
    pinged = []
    for step in range(60):  # 6 s at 0.1 s
        now[0] = 100.0 + 0.1 * step
        if notifier.watchdog_if_due():
            pinged.append(round(now[0] - 100.0, 6))
    assert pinged == [0.0, 2.0, 4.0]
    assert [_recv(sock) for _ in pinged] == ["WATCHDOG=1"] * 3


def test_watchdog_environment_parsing() -> None:
    assert parse_watchdog_usec({}) is None
    assert parse_watchdog_usec({"WATCHDOG_USEC": "500000"}) == 0.5
    assert parse_watchdog_usec({"WATCHDOG_USEC": "500000", "WATCHDOG_PID": "1"}, pid=2) is None
    assert parse_watchdog_usec({"WATCHDOG_USEC": "500000", "WATCHDOG_PID": "2"}, pid=2) == 0.5
    with pytest.raises(ConfigError, match="WATCHDOG_USEC"):
        parse_watchdog_usec({"WATCHDOG_USEC": "2s"})
    with pytest.raises(ConfigError, match="WATCHDOG_USEC"):
        parse_watchdog_usec({"WATCHDOG_USEC": "0"})
    with pytest.raises(ConfigError, match="WATCHDOG_PID"):
        parse_watchdog_usec({"WATCHDOG_USEC": "1", "WATCHDOG_PID": "me"})
    with pytest.raises(ConfigError, match="NOTIFY_SOCKET"):
        SdNotifier({"NOTIFY_SOCKET": "relative/path"})


def test_a_vanished_socket_is_counted_not_raised(tmp_path: Path) -> None:
    notifier = SdNotifier({"NOTIFY_SOCKET": str(tmp_path / "gone.sock")})
    notifier.ready()
    notifier.watchdog()
    assert (notifier.sent, notifier.send_errors) == (0, 2)
    assert "FileNotFoundError" in notifier.last_error or "ConnectionRefused" in notifier.last_error


def test_a_child_process_notifies_from_its_environment(
    abstract_socket: tuple[str, socket.socket],
) -> None:
    address, sock = abstract_socket
    code = (
        "from geoavoid_mav.service.sdnotify import SdNotifier\n"
        "n = SdNotifier()\n"
        "n.ready('child ' + str(n.watchdog_interval_s))\n"
    )
    env = {**os.environ, "NOTIFY_SOCKET": address, "WATCHDOG_USEC": "3000000"}
    env.pop("WATCHDOG_PID", None)
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=60)
    assert _recv(sock) == "READY=1\nSTATUS=child 1.5"
