"""The options every command that talks to a vehicle shares: link, identity, target, signing.

One place for them, so ``mission upload|download|start|abort`` spell them alike:
``--connect URL``, ``--source-system N``, ``--source-component N`` (who the CLI is on the
link), ``--target-system N`` (the vehicle), and ``--signing-key FILE``. Options a command adds
for itself (the mission transfer's ``--timeout``/``--retries``) go beside them.

The default identity is system 245, component 190: a ground tool, but not QGroundControl's
255/190 nor MAVProxy's 255/230, so the CLI can run on the same machine as either without the
autopilot (or a router) taking one for the other; replies go by (system, component).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.mavlink.messages import SYSTEM_ID, mavlink
from geoavoid_mav.mavlink.signing import add_signing_arguments

DEFAULT_GROUND_URL = "udpin:0.0.0.0:14550"
DEFAULT_SOURCE_SYSTEM = 245
DEFAULT_SOURCE_COMPONENT = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190, on system 245
#: identities of the ground tools the defaults must not collide with
RESERVED_IDENTITIES: frozenset[tuple[int, int]] = frozenset({(255, 190), (255, 230)})


@dataclass(frozen=True)
class LinkIdentity:
    """Who the CLI is on the link and which vehicle it addresses."""

    source_system: int = DEFAULT_SOURCE_SYSTEM
    source_component: int = DEFAULT_SOURCE_COMPONENT
    target_system: int = SYSTEM_ID

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> LinkIdentity:
        identity = cls(
            int(args.source_system), int(args.source_component), int(args.target_system)
        )
        for flag, value in (
            ("--source-system", identity.source_system),
            ("--source-component", identity.source_component),
            ("--target-system", identity.target_system),
        ):
            if not 1 <= value <= 255:
                raise ConfigError(f"{flag} {value}: expected 1..255")
        return identity


assert (DEFAULT_SOURCE_SYSTEM, DEFAULT_SOURCE_COMPONENT) not in RESERVED_IDENTITIES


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


__all__ = [
    "DEFAULT_GROUND_URL", "DEFAULT_SOURCE_COMPONENT", "DEFAULT_SOURCE_SYSTEM", "LinkIdentity",
    "add_vehicle_link_options",
]
