"""Mission items on the wire, and the mapping between a mission file and its items.

:class:`MissionItem` is one MISSION_ITEM_INT, as a frozen value. The mapping of a
:class:`~geoavoid_mav.files.Mission` to items (and back) is this project's encoding, built
on what PX4 and ArduPilot read:

==========================================  ====================================================
mission file                                items (frame MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
                                            for position items, MAV_FRAME_MISSION = 2 otherwise)
==========================================  ====================================================
(ArduPilot profile only)                    seq 0: home, NAV_WAYPOINT at the home position,
                                            MAV_FRAME_GLOBAL (0), z = home AMSL altitude
``speed_mps`` (v_r)                         MAV_CMD_DO_CHANGE_SPEED, param1 = 1 (ground speed),
                                            param2 = speed, param3 = -1 (throttle unchanged)
each waypoint S ... T                       MAV_CMD_NAV_WAYPOINT at its lat/lon, z = altitude_m;
                                            param2 = acceptance radius, param3 = pass radius
``turn_radius_m`` at interior waypoints     param3 of that waypoint (the fillet radius)
``turn_radius_m`` (the file's default)      param3 of S and of T, where no fillet is flown
``final_approach_m``                        param2 of T (0 elsewhere = the autopilot's default)
``on_arrival: hold``                        last item MAV_CMD_NAV_LOITER_UNLIM at T
``on_arrival: land``                        last item MAV_CMD_NAV_LAND at T
``name``                                    not carried: a downloaded mission is named by the
                                            caller (the output file's stem)
``guidance`` block                          not carried (component 191's GA_* parameters)
==========================================  ====================================================

A per-waypoint ``turn_radius_m`` equal to the default reads back as the default; one on S or T
(where the path has no fillet) is not carried. param4 (yaw) is NaN: "keep the current
heading mode" for PX4, ignored by ArduPilot.

Float fields travel as float32, so :class:`MissionItem` holds them already rounded to
float32 and decoded values are printed back with the shortest decimal that names the same
float32 (2.0 stays 2.0, 1.3 stays 1.3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any, cast

import numpy as np

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.files import (
    Frame,
    Home,
    Mission,
    OnArrival,
    Waypoint,
    dump_mission_yaml,
    load_mission_text,
)
from geoavoid_mav.frames import (
    enu_from_ned,
    geodetic_from_local_ned,
    local_ned_from_geodetic,
    ned_from_enu,
)
from geoavoid_mav.mavlink.messages import mavlink
from geoavoid_mav.mavlink.typed import HomePosition, Message, MissionItemMessage

MISSION_TYPE_MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL
FRAME_GLOBAL_RELATIVE_ALT_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FRAME_GLOBAL_RELATIVE_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
FRAME_MISSION = mavlink.MAV_FRAME_MISSION

_PARAMS = ("param1", "param2", "param3", "param4")
_FLOAT_FIELDS = (*_PARAMS, "z")


def f32(value: float) -> float:
    """The float32 nearest ``value``, as a Python float (what the wire carries)."""
    return float(np.float32(value))


def f32_decimal(value: float) -> float:
    """The shortest decimal that rounds to the same float32 (``f32(1.3)`` -> 1.3)."""
    if not math.isfinite(value):
        return value
    return float(np.format_float_positional(np.float32(value), unique=True, trim="-"))


_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1


def _has_location(command: int) -> bool:
    entry = mavlink.enums["MAV_CMD"].get(command)
    # Like MAVProxy: a command pymavlink does not describe is taken to carry a position.
    return bool(getattr(entry, "has_location", True)) if entry is not None else True


def legacy_xy_scale(frame: int, command: int | None = None) -> float:
    """MISSION_ITEM float x/y -> MISSION_ITEM_INT int32 x/y, as the MAVLink spec scales them.

    With ``command``: one that carries no position (MAV_CMD_DO_CHANGE_SPEED ...) has plain
    params 5/6 in any frame, as ArduPilot converts them."""
    if command is not None and not _has_location(command):
        return 1.0
    entry = mavlink.enums["MAV_FRAME"].get(frame)
    name = entry.name if entry is not None else ""
    if name.startswith("MAV_FRAME_GLOBAL"):
        return 1e7  # degrees * 1e7
    if frame == FRAME_MISSION:
        return 1.0  # plain params
    return 1e4  # local frames: metres * 1e4



def legacy_xy_int(name: str, value: float, scale: float) -> int:
    """One legacy float x or y scaled to MISSION_ITEM_INT's int32; ValueError naming ``name``
    when it is not finite or does not fit int32."""
    if not math.isfinite(value):
        raise ValueError(f"{name}: {value!r} is not finite")
    scaled = round(value * scale)
    if not _INT32_MIN <= scaled <= _INT32_MAX:
        raise ValueError(f"{name}: {value!r} * {scale:g} does not fit int32")
    return scaled


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


#: The altitude step a vehicle stores an item's z in: ArduPilot keeps a location's altitude as
#: whole centimetres (AP_Mission: ``location.alt = packet.z * 100.0f`` into an int32, so the
#: conversion truncates), and reads it back as ``alt * 0.01f``. 488.1 goes up as the float32
#: 488.1000061 and comes back as 488.0999756.
ALTITUDE_STEP_M = 0.01
#: Each ``_INT`` frame -> its float twin (the same frame; only the x/y encoding differs).
_FRAME_OF_INT = {
    mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}
#: float32 rounding of an altitude read back (about 3e-5 m at 500 m AMSL), with room.
_ALTITUDE_FLOAT_SLACK_M = 1e-4


def stored_alike(
    sent: MissionItem,
    read: MissionItem,
    waypoint_params_kept: Sequence[str] = ("param1", "param2", "param3", "param4"),
) -> bool:
    """True when ``read`` is what a vehicle stores of ``sent``: every field equal (float32,
    NaN = NaN), except ``current`` (the vehicle's cursor, not content) and ``z``, which may
    lose up to one :data:`ALTITUDE_STEP_M` (the vehicle's altitude resolution) and no more,
    and ``frame`` of a command that carries no position (DO_CHANGE_SPEED), which means nothing
    there: ArduCopter answers MAV_FRAME_MISSION with MAV_FRAME_GLOBAL (0). A ``_INT`` frame
    may come back as its float twin (GLOBAL_RELATIVE_ALT_INT 6 as GLOBAL_RELATIVE_ALT 3: the
    same frame; ArduCopter does so), and a NaN param ("the vehicle's default", e.g.
    NAV_WAYPOINT's yaw) as 0 from a vehicle that does not store that param. NAV_WAYPOINT
    params outside ``waypoint_params_kept`` (the autopilot profile's) are not compared: see
    :func:`waypoint_params_lost` for what that loses."""
    if sent.command == mavlink.MAV_CMD_NAV_WAYPOINT:
        # Any: replace() cannot see that the names are only the float fields param1..param4.
        dropped: dict[str, Any] = {
            n: getattr(sent, n) for n in _PARAMS if n not in waypoint_params_kept
        }
        read = replace(read, **dropped)
    if not _has_location(sent.command) or _FRAME_OF_INT.get(sent.frame, sent.frame) == read.frame:
        read = replace(read, frame=sent.frame)
    for name in _PARAMS:
        if math.isnan(getattr(sent, name)) and getattr(read, name) == 0.0:
            nan_param: dict[str, Any] = {name: math.nan}  # Any: as `dropped` above
            read = replace(read, **nan_param)
    if abs(sent.z - read.z) < ALTITUDE_STEP_M + _ALTITUDE_FLOAT_SLACK_M or _same(sent.z, read.z):
        read = replace(read, z=sent.z)
    return sent == replace(read, current=sent.current)


def waypoint_params_lost(
    sent: Sequence[MissionItem], waypoint_params_kept: Sequence[str]
) -> list[tuple[int, str, float]]:
    """(seq, param, value) of every non-zero, non-NaN NAV_WAYPOINT param the autopilot does
    not store: what the mission meant there is lost on that vehicle unless carried otherwise."""
    out = []
    for item in sent:
        if item.command != mavlink.MAV_CMD_NAV_WAYPOINT:
            continue
        for name in _PARAMS:
            value = getattr(item, name)
            if name not in waypoint_params_kept and value != 0.0 and not math.isnan(value):
                out.append((item.seq, name, value))
    return out


@dataclass(frozen=True, eq=False)
class MissionItem:
    """One MISSION_ITEM_INT.

    Fields:
        seq: index in the mission, 0-based.
        frame: MAV_FRAME of x/y/z.
        command: MAV_CMD.
        param1..param4: command parameters (float32 values; units per MAV_CMD).
        x: latitude, degrees * 1e7 (int32), or a local x for local frames.
        y: longitude, degrees * 1e7 (int32).
        z: altitude, metres (float32), relative to home for the RELATIVE_ALT frames.
        current: 1 for the current item.
        autocontinue: 1 to go on to the next item.
        mission_type: MAV_MISSION_TYPE (0 = mission).

    Equality treats NaN params as equal to NaN (they mean "default" on the wire).
    """

    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    current: int = 0
    autocontinue: int = 1
    mission_type: int = MISSION_TYPE_MISSION

    def __post_init__(self) -> None:
        for name in _FLOAT_FIELDS:
            object.__setattr__(self, name, f32(float(getattr(self, name))))
        for name in ("seq", "frame", "command", "x", "y", "current", "autocontinue"):
            object.__setattr__(self, name, int(getattr(self, name)))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MissionItem):
            return NotImplemented
        for field in fields(self):
            a, b = getattr(self, field.name), getattr(other, field.name)
            if isinstance(a, float) and isinstance(b, float):
                if not _same(a, b):
                    return False
            elif a != b:
                return False
        return True

    def __hash__(self) -> int:
        return hash((self.seq, self.frame, self.command, self.x, self.y))

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    @property
    def command_name(self) -> str:
        entry = mavlink.enums["MAV_CMD"].get(self.command)
        return entry.name if entry is not None else f"MAV_CMD({self.command})"

    def with_seq(self, seq: int) -> MissionItem:
        """The same item at another index."""
        values = {field.name: getattr(self, field.name) for field in fields(self)}
        values["seq"] = seq
        return MissionItem(**values)

    @classmethod
    def from_message(cls, msg: Message) -> MissionItem:
        """From MISSION_ITEM_INT, or the legacy float MISSION_ITEM (lat/lon rounded to 1e-7).

        Raises ValueError naming the field when a legacy x/y is not finite or overflows int32.
        """
        kind = msg.get_type()
        msg = cast(MissionItemMessage, msg)  # both item types are; any other is refused below
        if kind == "MISSION_ITEM_INT":
            x, y = int(msg.x), int(msg.y)
        elif kind == "MISSION_ITEM":
            scale = legacy_xy_scale(int(msg.frame), int(msg.command))
            x, y = legacy_xy_int("x", float(msg.x), scale), legacy_xy_int("y", float(msg.y), scale)
        else:
            raise ValueError(f"{kind} is not a mission item")
        return cls(
            seq=int(msg.seq),
            frame=int(msg.frame),
            command=int(msg.command),
            param1=float(msg.param1),
            param2=float(msg.param2),
            param3=float(msg.param3),
            param4=float(msg.param4),
            x=x,
            y=y,
            z=float(msg.z),
            current=int(msg.current),
            autocontinue=int(msg.autocontinue),
            mission_type=int(getattr(msg, "mission_type", MISSION_TYPE_MISSION)),
        )

    def to_message(self, encoder: mavlink.MAVLink, target: tuple[int, int]) -> Message:
        """As MISSION_ITEM_INT addressed to ``target``."""
        return encoder.mission_item_int_encode(
            target[0], target[1], self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x, self.y, self.z, self.mission_type,
        )

    def to_int_message(
        self, target: tuple[int, int] = (0, 0), *, current: int | None = None
    ) -> Message:
        """MISSION_ITEM_INT addressed to ``target`` (``current`` overrides the stored flag)."""
        return mavlink.MAVLink_mission_item_int_message(
            target[0], target[1], self.seq, self.frame, self.command,
            self.current if current is None else current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4,
            self.x, self.y, self.z, self.mission_type,
        )

    def to_legacy_message(
        self, target: tuple[int, int], *, current: int | None = None
    ) -> Message:
        """The legacy MISSION_ITEM (float x/y, :func:`legacy_xy_scale`) for a tool that asked
        with MISSION_REQUEST."""
        scale = legacy_xy_scale(self.frame, self.command)
        return mavlink.MAVLink_mission_item_message(
            target[0], target[1], self.seq, self.frame, self.command,
            self.current if current is None else current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4,
            self.x / scale, self.y / scale, self.z, self.mission_type,
        )


# ---------------------------------------------------------------------- mission <-> items

_LOCAL_DECIMALS = 3  # mm: finer than the 1e-7 degree (about 1 cm) grid, so ints round-trip


def _lat_lon_e7(lat_deg: float, lon_deg: float) -> tuple[int, int]:
    return round(lat_deg * 1e7), round(lon_deg * 1e7)


def _geodetic_waypoints(mission: Mission, home: Home | None) -> list[tuple[float, float]]:
    """(lat, lon) degrees of each waypoint, through geoavoid_mav.frames."""
    if mission.frame is Frame.GLOBAL:
        return [(wp.x, wp.y) for wp in mission.waypoints]
    if home is None:
        raise ConfigError(
            f"mission {mission.name!r} is in frame {mission.frame.value}: placing it on the "
            "vehicle needs the home position"
        )
    out: list[tuple[float, float]] = []
    for x_enu, y_enu in mission.waypoints_enu_m(home):
        x_ned, y_ned, z_ned = ned_from_enu(x_enu, y_enu, 0.0)
        lat, lon, _ = geodetic_from_local_ned(x_ned, y_ned, z_ned, home.lat, home.lon, home.alt_m)
        out.append((float(lat), float(lon)))
    return out


def home_from_message(msg: Message) -> Home:
    """The home of HOME_POSITION or GPS_GLOBAL_ORIGIN (degE7, millimetres AMSL).

    ConfigError naming the field when the autopilot sent something that is not a position.
    """
    kind = msg.get_type()
    if kind not in ("HOME_POSITION", "GPS_GLOBAL_ORIGIN"):
        raise ValueError(f"{kind} carries no home position")
    msg = cast(HomePosition, msg)  # HOME_POSITION, or GPS_GLOBAL_ORIGIN with the same fields
    lat, lon, alt_m = int(msg.latitude) / 1e7, int(msg.longitude) / 1e7, int(msg.altitude) / 1e3
    if not -90.0 <= lat <= 90.0:
        raise ConfigError(f"{kind}.latitude: {lat:g} degrees out of range")
    if not -180.0 <= lon <= 180.0:
        raise ConfigError(f"{kind}.longitude: {lon:g} degrees out of range")
    if not -500.0 <= alt_m <= 9000.0:
        raise ConfigError(f"{kind}.altitude: {alt_m:g} m AMSL out of range")
    return Home(lat=lat, lon=lon, alt_m=alt_m)


def home_item(home: Home) -> MissionItem:
    """ArduPilot's seq 0: the home position, absolute altitude (MAV_FRAME_GLOBAL)."""
    x, y = _lat_lon_e7(home.lat, home.lon)
    return MissionItem(
        seq=0, frame=FRAME_GLOBAL, command=mavlink.MAV_CMD_NAV_WAYPOINT, x=x, y=y, z=home.alt_m
    )


def items_from_mission(
    mission: Mission, home: Home | None, *, with_home_item: bool = False
) -> list[MissionItem]:
    """The items of a mission (encoding in the module docstring).

    ``home`` places ``enu``/``ned`` missions (required for them) and is item 0 when
    ``with_home_item`` (ArduPilot: ``profile.home_item_at_seq0``).
    """
    points = _geodetic_waypoints(mission, home)
    radii = mission.turn_radii_m()
    items: list[MissionItem] = []
    if with_home_item:
        if home is None:
            raise ConfigError("home: an ArduPilot mission needs the home position as item 0")
        items.append(home_item(home))
    items.append(
        MissionItem(
            seq=len(items), frame=FRAME_MISSION, command=mavlink.MAV_CMD_DO_CHANGE_SPEED,
            param1=1.0, param2=mission.speed_mps, param3=-1.0, param4=0.0,
        )
    )
    last = len(points) - 1
    for index, (lat, lon) in enumerate(points):
        x, y = _lat_lon_e7(lat, lon)
        at_end = index in (0, last)
        items.append(
            MissionItem(
                seq=len(items),
                frame=FRAME_GLOBAL_RELATIVE_ALT_INT,
                command=mavlink.MAV_CMD_NAV_WAYPOINT,
                param1=0.0,
                param2=mission.final_approach_m if index == last else 0.0,
                param3=mission.turn_radius_m if at_end else radii[index],
                param4=math.nan,
                x=x,
                y=y,
                z=mission.altitude_m,
            )
        )
    x, y = _lat_lon_e7(*points[-1])
    if mission.on_arrival is OnArrival.LAND:
        arrival = MissionItem(
            seq=len(items), frame=FRAME_GLOBAL_RELATIVE_ALT_INT, command=mavlink.MAV_CMD_NAV_LAND,
            param4=math.nan, x=x, y=y, z=0.0,
        )
    else:
        arrival = MissionItem(
            seq=len(items), frame=FRAME_GLOBAL_RELATIVE_ALT_INT,
            command=mavlink.MAV_CMD_NAV_LOITER_UNLIM, param4=math.nan, x=x, y=y,
            z=mission.altitude_m,
        )
    items.append(arrival)
    return items


def _local_waypoint(lat: float, lon: float, frame: Frame, home: Home) -> tuple[float, float]:
    x_ned, y_ned, _ = local_ned_from_geodetic(lat, lon, home.alt_m, home.lat, home.lon, home.alt_m)
    if frame is Frame.NED:
        x, y = float(x_ned), float(y_ned)
    else:
        x_enu, y_enu, _ = enu_from_ned(x_ned, y_ned, 0.0)
        x, y = float(x_enu), float(y_enu)
    # +0.0 turns a rounded -0.0 into 0.0 so the file reads "0.0".
    return round(x, _LOCAL_DECIMALS) + 0.0, round(y, _LOCAL_DECIMALS) + 0.0


def mission_from_items(
    items: Sequence[MissionItem],
    home: Home | None,
    name: str,
    *,
    frame: Frame = Frame.ENU,
    with_home_item: bool = False,
) -> Mission:
    """The mission a list of items encodes (the inverse of :func:`items_from_mission`).

    ``with_home_item`` skips seq 0 (ArduPilot). Waypoints come out in ``frame``: ``global``
    keeps the items' 1e-7 degree grid exactly; ``enu``/``ned`` are metres from ``home``
    rounded to the millimetre, which encode back to the same integers. The result is validated
    as a mission file is (ConfigError naming ``items[seq]`` or the mission field otherwise).
    """
    body = list(items[1:] if with_home_item else items)
    if frame is not Frame.GLOBAL and home is None:
        raise ConfigError(f"frame {frame.value}: converting the items needs the home position")
    speed: float | None = None
    waypoints: list[MissionItem] = []
    arrival: MissionItem | None = None
    for item in body:
        where = f"items[{item.seq}]"
        if arrival is not None:
            raise ConfigError(
                f"{where}: {item.command_name} after {arrival.command_name}, which must be last"
            )
        if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if speed is not None:
                raise ConfigError(f"{where}: a second MAV_CMD_DO_CHANGE_SPEED (one speed only)")
            if item.param1 not in (0.0, 1.0):
                raise ConfigError(f"{where}.param1: speed type {item.param1:g}, expected 0 or 1")
            speed = f32_decimal(item.param2)
            continue
        if item.command not in (
            mavlink.MAV_CMD_NAV_WAYPOINT,
            mavlink.MAV_CMD_NAV_LAND,
            mavlink.MAV_CMD_NAV_LOITER_UNLIM,
        ):
            raise ConfigError(f"{where}: {item.command_name} is not used by geoavoid missions")
        if item.frame not in (FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_RELATIVE_ALT):
            raise ConfigError(
                f"{where}.frame: {item.frame}, expected MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (6)"
            )
        if item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
            waypoints.append(item)
        else:
            arrival = item
    if speed is None:
        raise ConfigError("items: no MAV_CMD_DO_CHANGE_SPEED, so the mission speed is unknown")
    if len(waypoints) < 2:
        raise ConfigError(f"items: {len(waypoints)} MAV_CMD_NAV_WAYPOINT, at least 2 needed")
    altitude_m = f32_decimal(waypoints[0].z)
    for item in waypoints[1:]:
        if f32_decimal(item.z) != altitude_m:
            raise ConfigError(
                f"items[{item.seq}].z: altitude {f32_decimal(item.z):g} m, the mission flies "
                f"at one altitude ({altitude_m:g} m, items[{waypoints[0].seq}])"
            )
    default_radius_m = f32_decimal(waypoints[0].param3)
    out_points: list[Waypoint] = []
    for index, item in enumerate(waypoints):
        if frame is Frame.GLOBAL:
            x, y = item.lat_deg, item.lon_deg
        else:
            assert home is not None  # checked above
            x, y = _local_waypoint(item.lat_deg, item.lon_deg, frame, home)
        radius_m = f32_decimal(item.param3)
        interior = 0 < index < len(waypoints) - 1
        override = radius_m if interior and radius_m != default_radius_m else None
        out_points.append(Waypoint(x=x, y=y, turn_radius_m=override))
    on_arrival = (
        OnArrival.LAND
        if arrival is not None and arrival.command == mavlink.MAV_CMD_NAV_LAND
        else OnArrival.HOLD
    )
    mission = Mission(
        name=name,
        frame=frame,
        altitude_m=altitude_m,
        speed_mps=speed,
        turn_radius_m=default_radius_m,
        final_approach_m=f32_decimal(waypoints[-1].param2),
        on_arrival=on_arrival,
        waypoints=tuple(out_points),
    )
    # Validate exactly as a file is validated: what this returns, upload takes back.
    return load_mission_text(dump_mission_yaml(mission), f"mission {name!r} from the vehicle")
