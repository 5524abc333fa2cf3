"""The service's commands from the ground: start the mission, or abort it (the service holds).

Each is one COMMAND_LONG to the service (component 191 of the addressed system) through the
autopilot's routing, resent by a :class:`~geoavoid_mav.mavlink.commands.RetryPolicy` until its
COMMAND_ACK (default :data:`~geoavoid_mav.mavlink.commands.OPERATOR_POLICY`, a 57600-baud radio
losing 30 %). The service answers a repeated START or abort as it answered the first, and
starts one flight: a resend whose first copy arrived but whose ACK was lost is harmless.

- start: MAV_CMD_MISSION_START (300);
- abort: MAV_CMD_DO_PAUSE_CONTINUE (193) with param1 = 0 (pause: the service holds).
"""

from __future__ import annotations

from geoavoid_mav.ground import link as ground_link
from geoavoid_mav.ground.link import LinkIdentity, open_ground_link
from geoavoid_mav.mavlink.commands import OPERATOR_POLICY, RetryPolicy, run_command
from geoavoid_mav.mavlink.messages import SERVICE_COMPONENT_ID, mavlink

#: (MAV_CMD, params) of the two operator commands
START = (mavlink.MAV_CMD_MISSION_START, (0.0, 0.0))
ABORT = (mavlink.MAV_CMD_DO_PAUSE_CONTINUE, (0.0,))


def send_service_command(
    url: str,
    command: tuple[int, tuple[float, ...]],
    signing_key: str | None = None,
    policy: RetryPolicy = OPERATOR_POLICY,
    identity: LinkIdentity | None = None,
) -> int:
    """Send one command to component 191 and wait for the ACK (resent by ``policy``); raises
    the project's errors (LinkError: no HEARTBEAT within HEARTBEAT_TIMEOUT_S, or no answer)."""
    command_id, params = command
    who = identity or LinkIdentity()
    with open_ground_link(url, signing_key, who) as link:
        # Read at call time, so a caller (or a test) may shorten the wait.
        link.wait_heartbeat(ground_link.HEARTBEAT_TIMEOUT_S)
        run_command(
            link, command_id, params, target=(who.target_system, SERVICE_COMPONENT_ID),
            policy=policy,
        )
    return 0


__all__ = ["ABORT", "START", "send_service_command"]
