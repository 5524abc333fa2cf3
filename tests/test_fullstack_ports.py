"""The one free-port helper (geoavoid_mav.util.net) that the full stack and the tests share, and
the per-process CPU clock the full-stack speed figures use."""

from __future__ import annotations

import math
import os
import socket
import time

from geoavoid_mav.sim.fullstack import process_cpu_s
from geoavoid_mav.util import net
from tests.tools import net as test_net


def test_free_ports_are_distinct_loopback_ports_that_can_be_bound() -> None:
    ports = net.free_udp_ports(8)
    assert len(set(ports)) == 8
    assert all(1024 <= p <= 65535 for p in ports)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in ports]
    try:
        for sock, port in zip(socks, ports, strict=True):
            sock.bind((net.LOOPBACK, port))  # free again once the helper returned
            assert sock.getsockname() == ("127.0.0.1", port)
    finally:
        for sock in socks:
            sock.close()


def test_tests_use_the_package_helper() -> None:
    assert test_net.free_udp_ports is net.free_udp_ports
    assert test_net.free_udp_port is net.free_udp_port
    port = net.free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((net.LOOPBACK, port))


def test_process_cpu_seconds_follow_the_work_done() -> None:
    before, own_before = process_cpu_s(os.getpid()), time.process_time()
    total = 0
    while time.process_time() - own_before < 0.3:
        total += sum(range(1000))
    after, own_after = process_cpu_s(os.getpid()), time.process_time()
    # /proc counts in clock ticks (10 ms): the two clocks agree to a few ticks
    assert abs((after - before) - (own_after - own_before)) < 0.05
    assert math.isnan(process_cpu_s(2**22 + 12345))  # above pid_max: no such process
