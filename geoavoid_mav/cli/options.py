"""The options every command that talks to a vehicle shares: link, identity, target, signing.

One place for them, so ``mission upload|download|start|abort`` spell them alike:
``--connect URL``, ``--source-system N``, ``--source-component N`` (who the CLI is on the
link), ``--target-system N`` (the vehicle), and ``--signing-key FILE``. Options a command adds
for itself (the mission transfer's ``--timeout``/``--retries``) go beside them.

The identity itself and its defaults (system 245, component 190) are the ground station's:
:mod:`geoavoid_mav.ground.link`.
"""

from __future__ import annotations

import argparse

from geoavoid_mav.ground.link import (
    DEFAULT_GROUND_URL,
    DEFAULT_SOURCE_COMPONENT,
    DEFAULT_SOURCE_SYSTEM,
    LinkIdentity,
)
from geoavoid_mav.mavlink.messages import SYSTEM_ID
from geoavoid_mav.mavlink.signing import add_signing_arguments


def identity_from_args(args: argparse.Namespace) -> LinkIdentity:
    """The ``--source-system``/``--source-component``/``--target-system`` of a command;
    ConfigError (exit 2) naming the flag of an id outside 1..255."""
    return LinkIdentity(
        int(args.source_system), int(args.source_component), int(args.target_system)
    ).checked()


def add_vehicle_link_options(parser: argparse.ArgumentParser) -> None:
    """``--connect``, ``--source-system``, ``--source-component``, ``--target-system`` and
    ``--signing-key`` on a command that talks to a vehicle."""
    group = parser.add_argument_group("link")
    group.add_argument(
        "--connect", default=DEFAULT_GROUND_URL, metavar="URL",
        help=f"MAVLink URL of the ground link (default {DEFAULT_GROUND_URL})",
    )
    group.add_argument(
        "--source-system", type=int, default=DEFAULT_SOURCE_SYSTEM, metavar="N",
        help=f"our system id (default {DEFAULT_SOURCE_SYSTEM}; QGroundControl and MAVProxy "
        "use 255)",
    )
    group.add_argument(
        "--source-component", type=int, default=DEFAULT_SOURCE_COMPONENT, metavar="N",
        help=f"our component id (default {DEFAULT_SOURCE_COMPONENT})",
    )
    group.add_argument(
        "--target-system", type=int, default=SYSTEM_ID, metavar="N",
        help=f"the vehicle's system id (default {SYSTEM_ID})",
    )
    add_signing_arguments(group)


__all__ = ["add_vehicle_link_options", "identity_from_args"]
