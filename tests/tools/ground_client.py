"""A mavutil ground tool for the SITL's UDP tests, and the paced SITL it talks to.

:class:`GroundClient` is a ground tool on ``udpin:127.0.0.1:port`` that keeps the latest
message of each type; :func:`running_sitl` starts ``geoavoid sitl`` (paced, ``--speedup``)
with one; :func:`takeoff` is the contract's take-off sequence per personality.
"""

from __future__ import annotations

import contextlib
import math
import socket
import time
from collections.abc import Callable, Iterator

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.tools.net import free_udp_port
from tests.tools.processes import Process, geoavoid

Msg = mavlink.MAVLink_message
NAN = math.nan


class GroundClient:
    """A ground tool on ``udpin:127.0.0.1:port``: keeps the latest message of each type."""

    def __init__(self, port: int, system: int = 255, component: int = 190) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=system, source_component=component,
            dialect="ardupilotmega",
        )
        # a loaded machine may let the reader fall behind a 10x stream: room for a second of it
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self.last: dict[str, Msg] = {}
        self.seen: list[Msg] = []
        self.keep: set[str] = {"STATUSTEXT", "HEARTBEAT", "COMMAND_ACK"}

    def close(self) -> None:
        self.conn.close()

    def recv(self, timeout_s: float = 0.1) -> Msg | None:
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if msg is not None and msg.get_type() != "BAD_DATA":
            self.last[msg.get_type()] = msg
            if msg.get_type() in self.keep:
                self.seen.append(msg)
        return msg

    def wait(self, kind: str, cond: Callable[[Msg], bool] = lambda _m: True,
             timeout_s: float = 15.0) -> Msg:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.recv(0.1)
            if msg is not None and msg.get_type() == kind and cond(msg):
                return msg
        raise AssertionError(f"no {kind} matching within {timeout_s} s wall")

    def send_command(self, command: int, *params: float, confirmation: int = 0) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.conn.mav.command_long_send(1, 1, command, confirmation, *p)

    def command(self, command: int, *params: float, confirmation: int = 0) -> int:
        self.send_command(command, *params, confirmation=confirmation)
        ack = self.wait("COMMAND_ACK", lambda m: m.command == command, 10.0)
        return int(ack.result)

    def setpoint(self, t_ms: int, vn: float, ve: float, vd: float = 0.0, yaw_rate: float = 0.0,
                 frame: int = mavlink.MAV_FRAME_LOCAL_NED, mask: int = 0x05C7) -> None:
        self.conn.mav.set_position_target_local_ned_send(
            t_ms, 1, 1, frame, mask, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0, yaw_rate
        )

    def fly(self, until: Callable[[Msg], bool], setpoint: tuple[float, ...] | None = None,
            *, frame: int = mavlink.MAV_FRAME_LOCAL_NED, mask: int = 0x05C7,
            timeout_s: float = 30.0) -> Msg:
        """Answer every LOCAL_POSITION_NED with ``setpoint`` (vn, ve, vd, yaw_rate) until
        ``until(lpn)``; with ``setpoint`` None just watch. Returns that LOCAL_POSITION_NED."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.recv(0.1)
            if msg is None or msg.get_type() != "LOCAL_POSITION_NED":
                continue
            if until(msg):
                return msg
            if setpoint is not None:
                self.setpoint(msg.time_boot_ms, *setpoint, frame=frame, mask=mask)
        raise AssertionError(f"condition not met within {timeout_s} s wall")

    def now_ms(self) -> int:
        return int(self.wait("LOCAL_POSITION_NED").time_boot_ms)

    def texts(self) -> list[str]:
        return [m.text for m in self.seen if m.get_type() == "STATUSTEXT"]


@contextlib.contextmanager
def running_sitl(*args: str, speedup: float | None = 10.0) -> Iterator[tuple[GroundClient,
                                                                              Process]]:
    """``geoavoid sitl ARGS`` on a free port, with a ground client that has its heartbeat."""
    port = free_udp_port()
    client = GroundClient(port)
    pace = ("--speedup", str(speedup)) if speedup is not None else ()
    proc = geoavoid("sitl", "--out", f"udpout:127.0.0.1:{port}", *pace, *args)
    try:
        client.wait("HEARTBEAT", timeout_s=30.0)
        yield client, proc
    finally:
        rc = proc.stop()
        client.close()
        assert rc == 0, f"geoavoid sitl exited {rc}:\n" + "\n".join(proc.lines[-20:])


def takeoff(client: GroundClient, autopilot: str, alt_m: float = 5.0) -> Msg:
    """The contract's take-off sequence per personality; returns the LPN at altitude."""
    if autopilot == "ardupilot":
        assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4) == mavlink.MAV_RESULT_ACCEPTED
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m) == 0
    else:
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        # PX4 takes param7 as AMSL (home 488 m)
        assert client.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([NAN] * 6), 488.0 + alt_m) == 0
    return client.fly(lambda m: m.z <= -(alt_m - 0.25), timeout_s=30.0)
