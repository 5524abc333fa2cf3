"""Run ``geoavoid sitl`` as a real subprocess with ground tools on free loopback ports."""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.tools.ground import UdpGround
from tests.tools.processes import Process, geoavoid

HEARTBEAT_TIMEOUT_S = 30.0  # a loaded 2-core machine: interpreter start + imports can be slow


@contextmanager
def running_sitl(
    autopilot: str,
    grounds: Sequence[tuple[int, int]] = ((255, 190),),
    extra_args: Sequence[str] = (),
) -> Iterator[tuple[Process, list[UdpGround]]]:
    """Start the SITL with one ``--out`` per ground tool (ids given) and wait until each has
    heard the autopilot's HEARTBEAT; stop the SITL and close the sockets afterwards."""
    tools = [UdpGround(system, component) for system, component in grounds]
    argv = ["sitl", "--autopilot", autopilot]
    for tool in tools:
        argv += ["--out", tool.out_url]
    proc = geoavoid(*argv, *extra_args)
    try:
        deadline = time.monotonic() + HEARTBEAT_TIMEOUT_S
        for tool in tools:
            while not any(_is_autopilot_heartbeat(m) for m in tool.received):
                if proc.proc.poll() is not None or time.monotonic() > deadline:
                    raise AssertionError(
                        f"no HEARTBEAT on {tool.out_url} (rc={proc.proc.poll()}); output:\n"
                        + "\n".join(proc.drain()[-30:])
                    )
                tool.poll(0.2)
        yield proc, tools
    finally:
        proc.stop()
        for tool in tools:
            tool.close()


def _is_autopilot_heartbeat(msg: mavlink.MAVLink_message) -> bool:
    return msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1
