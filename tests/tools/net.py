"""Free loopback UDP ports for tests: the package's one helper (geoavoid_mav.util.net)."""

from __future__ import annotations

from geoavoid_mav.util.net import LOOPBACK, free_udp_port, free_udp_ports

__all__ = ["LOOPBACK", "free_udp_port", "free_udp_ports"]
