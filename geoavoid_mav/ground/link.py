"""The ground station on the link: its identity, its signing, the link it opens.

The default identity is system 245, component 190: a ground tool, but not QGroundControl's
255/190 nor MAVProxy's 255/230, so the CLI can run on the same machine as either without the
autopilot (or a router) taking one for the other; replies go by (system, component).
"""

from __future__ import annotations

from dataclasses import dataclass

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.mavlink.link import MavlinkLink, SigningConfig
from geoavoid_mav.mavlink.messages import SYSTEM_ID, mavlink
from geoavoid_mav.mavlink.signing import load_signing_key

DEFAULT_GROUND_URL = "udpin:0.0.0.0:14550"
DEFAULT_SOURCE_SYSTEM = 245
DEFAULT_SOURCE_COMPONENT = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190, on system 245
#: identities of the ground tools the defaults must not collide with
RESERVED_IDENTITIES: frozenset[tuple[int, int]] = frozenset({(255, 190), (255, 230)})
#: seconds to wait for the autopilot's HEARTBEAT before an operation gives up (exit 3)
HEARTBEAT_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class LinkIdentity:
    """Who the ground station is on the link and which vehicle it addresses."""

    source_system: int = DEFAULT_SOURCE_SYSTEM
    source_component: int = DEFAULT_SOURCE_COMPONENT
    target_system: int = SYSTEM_ID

    def checked(self) -> LinkIdentity:
        """This identity; ConfigError naming the flag of an id outside 1..255."""
        for flag, value in (
            ("--source-system", self.source_system),
            ("--source-component", self.source_component),
            ("--target-system", self.target_system),
        ):
            if not 1 <= value <= 255:
                raise ConfigError(f"{flag} {value}: expected 1..255")
        return self


assert (DEFAULT_SOURCE_SYSTEM, DEFAULT_SOURCE_COMPONENT) not in RESERVED_IDENTITIES


def ground_signing(key_file: str | None) -> SigningConfig | None:
    """``--signing-key FILE`` -> the ground link's signing (None without the option); the
    key file is checked (ConfigError naming it, exit 2) before anything is sent."""
    if key_file is None:
        return None
    return SigningConfig(load_signing_key(key_file, what="--signing-key").secret)


def open_ground_link(
    url: str, signing_key: str | None = None, identity: LinkIdentity | None = None
) -> MavlinkLink:
    """The ground station's link talking to the autopilot (``identity``: who we are and which
    system we address, default :class:`LinkIdentity`), signed with the key file
    ``signing_key`` when given (checked first: ConfigError)."""
    who = identity or LinkIdentity()
    signing = ground_signing(signing_key)
    return MavlinkLink.open(
        url, source_system=who.source_system, source_component=who.source_component,
        signing=signing, target_system=who.target_system,
    )


__all__ = [
    "DEFAULT_GROUND_URL", "DEFAULT_SOURCE_COMPONENT", "DEFAULT_SOURCE_SYSTEM",
    "HEARTBEAT_TIMEOUT_S", "LinkIdentity", "ground_signing", "open_ground_link",
]
