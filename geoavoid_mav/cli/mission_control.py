"""``geoavoid mission start|abort [LINK OPTIONS]``: tell the service to fly, or to stop and hold.

Registered into the ``mission`` subcommand group by :mod:`geoavoid_mav.cli.mission_cmd`
(``register_control(mission_subparsers)``); the operations are
:mod:`geoavoid_mav.ground.control`'s. Each sends one COMMAND_LONG to the service
(``--target-system``, component 191) through the autopilot's routing and waits for its
COMMAND_ACK (the link options: :mod:`geoavoid_mav.cli.options`):

- start: MAV_CMD_MISSION_START (300);
- abort: MAV_CMD_DO_PAUSE_CONTINUE (193) with param1 = 0 (pause: the service holds).

Exit codes: 0 accepted; 1 refused (the service names why in a STATUSTEXT); 3 no autopilot
heartbeat or no answer in time.

Over a lossy link the command is resent with backoff until its ACK or ``--timeout``
(``--retries`` resends at most; defaults: :data:`~geoavoid_mav.mavlink.commands.OPERATOR_POLICY`,
a 57600-baud radio losing 30 %). The service answers a repeated START or abort as it answered
the first, and starts one flight: a resend whose first copy arrived but whose ACK was lost
is harmless.
"""

from __future__ import annotations

import argparse

from geoavoid_mav.cli.options import add_vehicle_link_options, identity_from_args
from geoavoid_mav.errors import ConfigError
from geoavoid_mav.ground.control import ABORT, START, send_service_command
from geoavoid_mav.mavlink.commands import OPERATOR_POLICY, RetryPolicy


def add_retry_arguments(parser: argparse.ArgumentParser) -> None:
    """``--timeout S`` and ``--retries N`` of an operator command (OPERATOR_POLICY's default)."""
    parser.add_argument(
        "--timeout", type=float, default=OPERATOR_POLICY.timeout_s, metavar="S",
        help=f"give up on a request after S s of wall time (default {OPERATOR_POLICY.timeout_s:g}"
        ": a 57600-baud radio losing 30 %%)",
    )
    parser.add_argument(
        "--retries", type=int, default=OPERATOR_POLICY.retries, metavar="N",
        help=f"resend an unanswered request at most N times, with backoff (default "
        f"{OPERATOR_POLICY.retries})",
    )


def policy_from_args(args: argparse.Namespace) -> RetryPolicy:
    """OPERATOR_POLICY with ``--timeout`` / ``--retries``; ConfigError (exit 2) naming the
    flag for a value that is not one."""
    timeout_s = float(getattr(args, "timeout", OPERATOR_POLICY.timeout_s))
    retries = int(getattr(args, "retries", OPERATOR_POLICY.retries))
    if not 0.0 < timeout_s < 1e6:
        raise ConfigError(f"--timeout {timeout_s!r}: expected seconds > 0")
    if not 0 <= retries <= 1000:
        raise ConfigError(f"--retries {retries!r}: expected 0 to 1000")
    return OPERATOR_POLICY.operator(timeout_s=timeout_s, retries=retries)


def _start(args: argparse.Namespace) -> int:
    send_service_command(
        args.connect, START, args.signing_key, policy_from_args(args), identity_from_args(args)
    )
    print("mission start accepted by the service")
    return 0


def _abort(args: argparse.Namespace) -> int:
    send_service_command(
        args.connect, ABORT, args.signing_key, policy_from_args(args), identity_from_args(args)
    )
    print("mission abort accepted: the service holds")
    return 0


def register_control(
    mission_subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
) -> None:
    """Add ``start`` and ``abort`` to the ``mission`` group's subparsers."""
    for name, func, text in (
        ("start", _start, "tell the service (component 191) to fly the vehicle's mission"),
        ("abort", _abort, "tell the service to stop and hold"),
    ):
        parser = mission_subparsers.add_parser(name, help=text, description=text)
        add_vehicle_link_options(parser)
        add_retry_arguments(parser)
        parser.set_defaults(func=func)
