"""A mission file to the vehicle and back: upload (validated, read back, its GA_* values set)
and download (the vehicle's mission as a mission file).

Both speak to the vehicle as a ground station on an open ground link
(:func:`~geoavoid_mav.ground.link.open_ground_link`).

Upload, in this order, so nothing is sent for a bad file and a failure names its step:

1. load and validate FILE (schema, ranges, every fillet fits; a ``guidance:`` key with no GA_*
   parameter of the service is refused too): ConfigError, exit 2, nothing sent;
2. wait for the autopilot's HEARTBEAT (its profile says whether item 0 is home): exit 3;
3. read HOME_POSITION (asked with MAV_CMD_REQUEST_MESSAGE if it does not come by itself):
   ``enu``/``ned`` waypoints are placed from it, ``global`` ones are sent as given;
4. upload with the mission protocol (:func:`~geoavoid_mav.mavlink.mission_client.upload_mission`);
   the vehicle replaces its mission only on the final MISSION_ACK, so a refusal or a cut-off
   upload (exit 1) leaves the previous mission in place;
5. download the mission back and compare it item by item (float fields as float32): exit 1 on
   any difference;
6. set each ``guidance:`` value as the service's GA_* parameter (PARAM_SET to component 191)
   and check the PARAM_VALUE it answers: exit 1 when it is not confirmed.

Over a lossy link (docs/reliability.md): the mission protocol's timeouts and retries are per
request, so per item (each MISSION_REQUEST_INT / MISSION_ITEM_INT exchange waits
MISSION_TIMEOUT_S and is retried ``--retries`` times, the count starting again at every item
that arrives); each PARAM_SET is resent with backoff until it is confirmed or its own
``--timeout`` runs out (:data:`~geoavoid_mav.mavlink.commands.OPERATOR_POLICY`, sized for a
57600-baud radio losing 30 %). Setting a parameter to the value it has is harmless, so a
resend whose first copy did arrive changes nothing.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from geoavoid_mav.errors import ConfigError, LinkError, ProtocolError
from geoavoid_mav.files import Frame, Home, Mission, load_mission
from geoavoid_mav.ground.link import HEARTBEAT_TIMEOUT_S
from geoavoid_mav.mavlink.commands import OPERATOR_POLICY, RetryPolicy
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.mavlink.messages import (
    AUTOPILOT_COMPONENT_ID,
    SERVICE_COMPONENT_ID,
    mavlink,
)
from geoavoid_mav.mavlink.mission_client import download_mission, upload_mission
from geoavoid_mav.mavlink.mission_items import (
    MissionItem,
    f32,
    home_from_message,
    items_from_mission,
    mission_from_items,
    stored_alike,
    waypoint_params_lost,
)
from geoavoid_mav.path import ReferencePath
from geoavoid_mav.service.params import PARAM_SPECS

Message = mavlink.MAVLink_message
Progress = Callable[[int, int], None]

LOG = logging.getLogger("geoavoid_mav.ground")
_FIN_APP_DEFAULT_M = next(spec.default for spec in PARAM_SPECS if spec.name == "GA_FIN_APP")
HOME_TIMEOUT_S = 5.0  # HOME_POSITION comes at 1 Hz from PX4, ArduPilot and the SITL
HOME_REQUEST_PERIOD_S = 1.0
MISSION_TIMEOUT_S = 0.5  # per-request wait of the mission protocol (retried per item)

#: GA_* parameter of component 191 for each ``guidance:`` key of a mission file.
PARAM_OF_FIELD: dict[str, str] = {spec.field: spec.name for spec in PARAM_SPECS}


def mission_path_for_validation(mission: Mission) -> ReferencePath:
    """The mission's reference path without a vehicle's home.

    ``global`` missions are placed with S as the origin: the path's shape and length do not
    depend on where home is (the tangent-plane error over a mission's span is sub-millimetre).
    """
    home = None
    if mission.frame is Frame.GLOBAL:
        first = mission.waypoints[0]
        home = Home(lat=first.x, lon=first.y, alt_m=0.0)
    return mission.reference_path(home)


@dataclass(frozen=True)
class UploadReport:
    """What an upload did: items sent (home item included), and each GA_* value confirmed."""

    items: tuple[MissionItem, ...]
    home: Home
    params: tuple[tuple[str, float], ...]


def check_guidance_keys(mission: Mission, source: str) -> tuple[tuple[str, float], ...]:
    """(GA_* name, value) of the mission's ``guidance:`` block; ConfigError for a key the
    service has no parameter for (checked before anything is sent)."""
    if mission.guidance is None:
        return ()
    out: list[tuple[str, float]] = []
    problems: list[str] = []
    for field, value in mission.guidance.as_dict().items():
        name = PARAM_OF_FIELD.get(field)
        if name is None:
            problems.append(
                f"{source}: guidance.{field}: the service has no MAVLink parameter for it "
                f"(settable: {', '.join(sorted(PARAM_OF_FIELD))})"
            )
        else:
            out.append((name, float(value)))
    if problems:
        raise ConfigError(problems[0], tuple(problems))
    return tuple(out)


def load_for_upload(path: Path) -> tuple[Mission, tuple[tuple[str, float], ...]]:
    """Step 1: the mission file, validated as ``mission validate`` does, and its GA_* values."""
    mission = load_mission(path)
    mission_path_for_validation(mission)
    return mission, check_guidance_keys(mission, str(path))


def _pump(link: MavlinkLink, timeout_s: float) -> list[Message]:
    msgs = link.recv(timeout_s)
    now_s = time.monotonic()
    if link.heartbeat_due(now_s):
        link.send_heartbeat(now_s)
    return msgs


def read_home(
    link: MavlinkLink,
    timeout_s: float = HOME_TIMEOUT_S,
    on_message: Callable[[Message], None] | None = None,
) -> Home:
    """The autopilot's HOME_POSITION (asked for with MAV_CMD_REQUEST_MESSAGE each second).

    LinkError when none arrives in time; ConfigError naming the field when it is not a
    position.
    """
    deadline = time.monotonic() + timeout_s
    next_request = time.monotonic() + HOME_REQUEST_PERIOD_S
    while (remaining := deadline - time.monotonic()) > 0.0:
        for msg in _pump(link, min(remaining, 0.1)):
            if msg.get_type() == "HOME_POSITION" and msg.get_srcSystem() == link.target_system:
                return home_from_message(msg)
            if on_message is not None:
                on_message(msg)
        if time.monotonic() >= next_request:
            next_request = time.monotonic() + HOME_REQUEST_PERIOD_S
            link.send(
                mavlink.MAVLink_command_long_message(
                    link.target_system, AUTOPILOT_COMPONENT_ID, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                    float(mavlink.MAVLINK_MSG_ID_HOME_POSITION), 0, 0, 0, 0, 0, 0,
                )
            )
    raise LinkError(
        f"no HOME_POSITION from system {link.target_system} on {link.url} within {timeout_s:g} s"
    )


def set_service_param(
    link: MavlinkLink,
    name: str,
    value: float,
    on_message: Callable[[Message], None] | None = None,
    policy: RetryPolicy = OPERATOR_POLICY,
) -> float:
    """PARAM_SET ``name`` on component 191 and return the value its PARAM_VALUE confirms.

    Resent by ``policy`` (backoff, a deadline). ProtocolError when the service answers with
    another value (it refused the set), or does not answer in time.
    """
    msg = mavlink.MAVLink_param_set_message(
        link.target_system, SERVICE_COMPONENT_ID, name.encode("ascii"), float(value),
        mavlink.MAV_PARAM_TYPE_REAL32,
    )
    wanted = f32(value)
    started = time.monotonic()
    give_up = started + policy.timeout_s
    attempts = 0
    while attempts <= policy.retries and time.monotonic() < give_up:
        link.send(msg)
        attempts += 1
        wait_s = policy.wait_s(attempts)
        if attempts > policy.retries and math.isfinite(give_up):
            wait_s = give_up - time.monotonic()  # the last send: its answer until the deadline
        deadline = min(give_up, time.monotonic() + wait_s)
        while (remaining := deadline - time.monotonic()) > 0.0:
            for reply in _pump(link, min(remaining, 0.1)):
                if (
                    reply.get_type() == "PARAM_VALUE"
                    and reply.get_srcComponent() == SERVICE_COMPONENT_ID
                    and reply.param_id == name
                ):
                    got = float(reply.param_value)
                    if f32(got) != wanted:
                        raise ProtocolError(
                            f"PARAM_SET {name} = {value:g}: the service (component "
                            f"{SERVICE_COMPONENT_ID}) kept {got:g} (out of range or refused)"
                        )
                    return got
                if on_message is not None:
                    on_message(reply)
    raise ProtocolError(
        f"PARAM_SET {name} = {value:g}: no PARAM_VALUE from the service (component "
        f"{SERVICE_COMPONENT_ID}) after {attempts} tries in {time.monotonic() - started:.1f} s; "
        "is geoavoid serve running?"
    )


def compare_items(
    sent: Sequence[MissionItem],
    read: Sequence[MissionItem],
    waypoint_params_kept: Sequence[str] = ("param1", "param2", "param3", "param4"),
) -> None:
    """ProtocolError naming the first item that differs between upload and read-back
    (:func:`~geoavoid_mav.mavlink.mission_items.stored_alike`: float32, ``current`` ignored,
    altitude at the vehicle's centimetre resolution)."""
    if len(sent) != len(read):
        raise ProtocolError(
            f"mission read back with {len(read)} items, {len(sent)} were uploaded"
        )
    for a, b in zip(sent, read, strict=True):
        if not stored_alike(a, b, waypoint_params_kept):
            raise ProtocolError(
                f"mission read back differs at items[{a.seq}]: sent {a.command_name} {a}, "
                f"read {b.command_name} {b}"
            )


def upload_to_vehicle(
    link: MavlinkLink,
    mission: Mission,
    params: Sequence[tuple[str, float]],
    *,
    heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
    progress: Progress | None = None,
    on_message: Callable[[Message], None] | None = None,
    policy: RetryPolicy = OPERATOR_POLICY,
) -> UploadReport:
    """Steps 2-6 of the module docstring on an open ground link (the CLI and ``geoavoid sim``).

    ``on_message`` sees every message received that the steps do not consume (the sim records
    the service's STATUSTEXTs with it); ``policy`` gives each PARAM_SET's resends and deadline
    and, its ``retries``, each mission request's.
    """
    info = link.wait_heartbeat(heartbeat_timeout_s)
    with_home_item = info.profile.home_item_at_seq0
    home = read_home(link, on_message=on_message)
    items = items_from_mission(mission, home, with_home_item=with_home_item)
    kept = info.profile.waypoint_params_kept
    lost = _carry_lost_params(items, kept, info.profile.name, service=bool(params))
    params = [*params, *lost]
    upload_mission(
        link, items, timeout_s=MISSION_TIMEOUT_S, retries=policy.retries, progress=progress,
        on_message=on_message, target=(link.target_system, AUTOPILOT_COMPONENT_ID),
    )
    read = download_mission(
        link, timeout_s=MISSION_TIMEOUT_S, retries=policy.retries, on_message=on_message,
        target=(link.target_system, AUTOPILOT_COMPONENT_ID),
    )
    compare_items(items, read, kept)
    confirmed = tuple(
        (name, set_service_param(link, name, value, on_message, policy))
        for name, value in params
    )
    return UploadReport(tuple(items), home, confirmed)


def _carry_lost_params(
    items: Sequence[MissionItem], kept: Sequence[str], autopilot: str, *, service: bool
) -> list[tuple[str, float]]:
    """What the autopilot does not store of the waypoints, carried another way or warned of.

    ArduCopter keeps only NAV_WAYPOINT param1: T's param2, the final approach radius, goes to
    the service as GA_FIN_APP instead (it reads a mission's final approach of 0 as "use
    GA_FIN_APP"; set when the upload talks to the service anyway, ``service``, or the value
    is not GA_FIN_APP's default, so a mission without ``guidance:`` needs no service); a
    fillet radius (param3) has no other carrier yet: a warning says the corner is
    flown sharp (param3 of S and T is only the file's default, no fillet)."""
    out: list[tuple[str, float]] = []
    # S .. T: the NAV_WAYPOINTs after the home item (ArduPilot's item 0 is one too).
    path = [i.seq for i in items if i.command == mavlink.MAV_CMD_NAV_WAYPOINT and i.seq > 0]
    first, last = (path[0], path[-1]) if path else (-1, -1)
    for seq, name, value in waypoint_params_lost(items, kept):
        if name == "param2" and seq == last and (value != _FIN_APP_DEFAULT_M or service):
            out.append(("GA_FIN_APP", value))
        elif name == "param3" and first < seq < last:
            # Known gap: the service then flies this corner sharp (its download reads 0).
            LOG.warning(
                "turn_radius_m: %s stores no NAV_WAYPOINT param3: the fillet radius %g m of "
                "items[%d] is lost and the service flies that corner sharp", autopilot, value, seq
            )
    return out


def download_from_vehicle(
    link: MavlinkLink,
    name: str,
    *,
    heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S,
    policy: RetryPolicy = OPERATOR_POLICY,
) -> Mission:
    """The vehicle's mission as a Mission (frame ``enu`` from its home)."""
    info = link.wait_heartbeat(heartbeat_timeout_s)
    with_home_item = info.profile.home_item_at_seq0
    home = read_home(link)
    items = download_mission(
        link, timeout_s=MISSION_TIMEOUT_S, retries=policy.retries,
        target=(link.target_system, AUTOPILOT_COMPONENT_ID),
    )
    if not items:
        raise ProtocolError("the vehicle has no mission (MISSION_COUNT 0)")
    return mission_from_items(items, home, name, with_home_item=with_home_item)


__all__ = [
    "PARAM_OF_FIELD",
    "UploadReport",
    "check_guidance_keys",
    "compare_items",
    "download_from_vehicle",
    "load_for_upload",
    "mission_path_for_validation",
    "read_home",
    "set_service_param",
    "upload_to_vehicle",
]
