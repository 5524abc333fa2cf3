"""``geoavoid mission start|abort [LINK OPTIONS]``: tell the service to fly, or to stop and hold.

Registered into the ``mission`` subcommand group by :mod:`geoavoid_mav.cli.mission_cmd`
(``register_control(mission_subparsers)``). Each sends one COMMAND_LONG to the service
(``--target-system``, component 191) through the autopilot's routing and waits for its
COMMAND_ACK (the link options: :mod:`geoavoid_mav.cli.options`):

- start: MAV_CMD_MISSION_START (300);
- abort: MAV_CMD_DO_PAUSE_CONTINUE (193) with param1 = 0 (pause: the service holds).

Exit codes: 0 accepted; 1 refused (the service names why in a STATUSTEXT); 3 no autopilot
heartbeat or no answer in time.
"""

from __future__ import annotations

import argparse

from geoavoid_mav.cli.options import (
    DEFAULT_GROUND_URL,
    DEFAULT_SOURCE_COMPONENT,
    DEFAULT_SOURCE_SYSTEM,
    LinkIdentity,
    add_vehicle_link_options,
)
from geoavoid_mav.mavlink.commands import run_command
from geoavoid_mav.mavlink.link import MavlinkLink, SigningConfig
from geoavoid_mav.mavlink.messages import SERVICE_COMPONENT_ID, mavlink
from geoavoid_mav.mavlink.signing import load_signing_key

#: the CLI's default identity (cli/options.py: not QGroundControl's nor MAVProxy's)
GROUND_SYSTEM_ID = DEFAULT_SOURCE_SYSTEM
GROUND_COMPONENT_ID = DEFAULT_SOURCE_COMPONENT
HEARTBEAT_TIMEOUT_S = 5.0

START = (mavlink.MAV_CMD_MISSION_START, (0.0, 0.0))
ABORT = (mavlink.MAV_CMD_DO_PAUSE_CONTINUE, (0.0,))


__all__ = [
    "DEFAULT_GROUND_URL", "GROUND_COMPONENT_ID", "GROUND_SYSTEM_ID", "HEARTBEAT_TIMEOUT_S",
    "ground_signing", "send_service_command",
]


def ground_signing(key_file: str | None) -> SigningConfig | None:
    """``--signing-key FILE`` -> the ground link's signing (None without the option); the
    key file is checked (ConfigError naming it, exit 2) before anything is sent."""
    if key_file is None:
        return None
    return SigningConfig(load_signing_key(key_file, what="--signing-key").secret)


def send_service_command(
    url: str,
    command: tuple[int, tuple[float, ...]],
    signing_key: str | None = None,
    identity: LinkIdentity | None = None,
) -> int:
    """Send one command to component 191 and wait for the ACK; raises the project's errors."""
    command_id, params = command
    who = identity or LinkIdentity()
    signing = ground_signing(signing_key)
    with MavlinkLink.open(
        url, source_system=who.source_system, source_component=who.source_component,
        signing=signing, target_system=who.target_system,
    ) as link:
        link.wait_heartbeat(HEARTBEAT_TIMEOUT_S)
        run_command(link, command_id, params, target=(who.target_system, SERVICE_COMPONENT_ID))
    return 0


def _start(args: argparse.Namespace) -> int:
    send_service_command(args.connect, START, args.signing_key, LinkIdentity.from_args(args))
    print("mission start accepted by the service")
    return 0


def _abort(args: argparse.Namespace) -> int:
    send_service_command(args.connect, ABORT, args.signing_key, LinkIdentity.from_args(args))
    print("mission abort accepted: the service holds")
    return 0


def register_control(mission_subparsers: argparse._SubParsersAction) -> None:
    """Add ``start`` and ``abort`` to the ``mission`` group's subparsers."""
    for name, func, text in (
        ("start", _start, "tell the service (component 191) to fly the vehicle's mission"),
        ("abort", _abort, "tell the service to stop and hold"),
    ):
        parser = mission_subparsers.add_parser(name, help=text, description=text)
        add_vehicle_link_options(parser)
        parser.set_defaults(func=func)
