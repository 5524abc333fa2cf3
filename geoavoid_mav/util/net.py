"""Free loopback UDP ports (the OS picks them; nothing here talks to any address but
127.0.0.1). The one helper for the full-stack simulation, the benches and the tests."""

from __future__ import annotations

import socket

LOOPBACK = "127.0.0.1"


def free_udp_ports(count: int) -> list[int]:
    """``count`` distinct UDP ports on 127.0.0.1 that were free a moment ago.

    The sockets are held open together while picking, so no port repeats; they are closed
    before returning, so there is a tiny race with any other process binding one."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
    try:
        for sock in socks:
            sock.bind((LOOPBACK, 0))
        return [int(sock.getsockname()[1]) for sock in socks]
    finally:
        for sock in socks:
            sock.close()


def free_udp_port() -> int:
    """One free UDP port on 127.0.0.1 (see :func:`free_udp_ports`)."""
    return free_udp_ports(1)[0]


__all__ = ["LOOPBACK", "free_udp_port", "free_udp_ports"]
