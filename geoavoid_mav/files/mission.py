"""The mission file (interface.md, "Mission file"): the reference path and how to fly it.

Waypoints are in the file's ``frame``:

- ``enu``: metres from home, x east, y north (the paper's frame);
- ``ned``: metres from home, x north, y east;
- ``global``: x is latitude and y longitude, degrees (WGS-84) -- the same order as ``ned``
  (north first), placed relative to the world's home by ``geoavoid_mav.frames``.

A waypoint is ``[x, y]`` or ``{x: .., y: .., turn_radius_m: ..}`` (a per-waypoint fillet
radius overriding ``turn_radius_m``). The first is S, the last T; fillets at interior
waypoints make the line-and-arc path of the paper's Eq. (6) (see ``geoavoid_mav.path``).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable
from enum import Enum
from pathlib import Path
from typing import Annotated, Any

import msgspec
import yaml
from msgspec import Meta

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.files.world import Home
from geoavoid_mav.files.yaml_struct import (
    MAX_FILE_BYTES,
    REJECTED,
    FieldPath,
    YamlDocument,
    enum_values,
    parse_yaml_text,
    read_yaml_file,
    validate_document,
)
from geoavoid_mav.frames import enu_from_ned, local_ned_from_geodetic
from geoavoid_mav.path import ReferencePath, fillet_problems

WHAT = "mission file"

MAX_ALTITUDE_M = 120.0  # the usual legal ceiling for small drones above ground
MAX_SPEED_MPS = 20.0
# A mission is local: its waypoints lie within this of home (enu / ned) or of S (global), so
# the tangent-plane placement of geoavoid_mav.frames stays far below a centimetre.
MAX_MISSION_RADIUS_M = 100_000.0

Positive = Annotated[float, Meta(gt=0.0)]
NonNegative = Annotated[float, Meta(ge=0.0)]
# The name becomes a directory name (geoavoid sim's default output) and a summary field.
MissionName = Annotated[
    str, Meta(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
]


class Frame(Enum):
    """The frame of a mission file's waypoints."""

    ENU = "enu"  # metres from home: x east, y north (the paper's frame)
    NED = "ned"  # metres from home: x north, y east
    GLOBAL = "global"  # x latitude, y longitude, degrees WGS-84


class OnArrival(Enum):
    """What the vehicle does once stopped at T."""

    HOLD = "hold"
    LAND = "land"


class Waypoint(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """One waypoint in the mission's frame (metres, or degrees for ``global``).

    ``turn_radius_m`` (metres, >= 0) overrides the mission's fillet radius at this waypoint;
    None means "use the mission's ``turn_radius_m``".
    """

    x: float
    y: float
    turn_radius_m: NonNegative | None = None


class GuidanceOverrides(
    msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True, omit_defaults=True
):
    """Optional guidance parameters of a mission; None keeps the service's value.

    Names and units are those of ``geoavoid_mav.guidance.GuidanceParams``: k1 (1/s), k2 (m),
    k3 (m/s) of Eq. (8); k_avoid (m/s) of Eq. (30); d_active_m, d_detect_m (m) of Eq. (9),
    (23); r_mc_m, r_safe_margin_m (m) of Eq. (12)-(13); v_max_mps, omega_max_rad_s
    (saturations); k_pos_per_s (1/s) of Eq. (31); arrive_tol_m, lead_max_m, lead_ramp_m,
    avoid_exit_hysteresis_m (m); escape_speed_mps (m/s). Margins and hysteresis may be 0;
    everything else must be > 0.
    """

    k1: Positive | None = None
    k2: Positive | None = None
    k3: Positive | None = None
    k_avoid: Positive | None = None
    d_active_m: Positive | None = None
    d_detect_m: Positive | None = None
    r_mc_m: Positive | None = None
    r_safe_margin_m: NonNegative | None = None
    v_max_mps: Positive | None = None
    omega_max_rad_s: Positive | None = None
    k_pos_per_s: Positive | None = None
    arrive_tol_m: Positive | None = None
    lead_max_m: Positive | None = None
    lead_ramp_m: Positive | None = None
    avoid_exit_hysteresis_m: NonNegative | None = None
    escape_speed_mps: Positive | None = None

    def as_dict(self) -> dict[str, float]:
        """The parameters that are set, by name (for ``dataclasses.replace(params, **...)``)."""
        return {
            name: value
            for name in self.__struct_fields__
            if (value := getattr(self, name)) is not None
        }


class Mission(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A validated mission (interface.md, "Mission file").

    Fields:
        name: mission name (letters, digits, ``_ . -``; a file's stem when the file has none).
        frame: the waypoints' frame (Frame).
        altitude_m: constant flight altitude h above home, metres, (0, 120].
        speed_mps: reference speed v_r of Eq. (6), m/s, (0, 20].
        turn_radius_m: fillet radius R_ref at interior waypoints, metres, >= 0 (0: sharp).
        final_approach_m: distance to T below which Eq. (31) flies, metres, >= 0.
        on_arrival: what to do once stopped at T (OnArrival).
        waypoints: S first, T last, at least two (Waypoint).
        guidance: optional guidance parameter overrides (GuidanceOverrides) or None.
    """

    name: MissionName
    frame: Frame
    altitude_m: Annotated[float, Meta(gt=0.0, le=MAX_ALTITUDE_M)]
    speed_mps: Annotated[float, Meta(gt=0.0, le=MAX_SPEED_MPS)]
    turn_radius_m: NonNegative = 0.0
    final_approach_m: NonNegative = 2.0
    on_arrival: OnArrival = OnArrival.HOLD
    waypoints: Annotated[tuple[Waypoint, ...], Meta(min_length=2)]
    guidance: GuidanceOverrides | None = None

    def turn_radii_m(self) -> list[float]:
        """Fillet radius at each waypoint, metres: the waypoint's override, else turn_radius_m."""
        return [
            self.turn_radius_m if wp.turn_radius_m is None else wp.turn_radius_m
            for wp in self.waypoints
        ]

    def waypoints_enu_m(self, home: Home | None = None) -> list[tuple[float, float]]:
        """Waypoints in the paper's ENU frame, metres from home (x east, y north).

        ``enu`` as is; ``ned`` swapped; ``global`` projected on the tangent plane at ``home``
        (required for ``global``, ignored otherwise).
        """
        if self.frame is Frame.ENU:
            return [(wp.x, wp.y) for wp in self.waypoints]
        if self.frame is Frame.NED:
            out: list[tuple[float, float]] = []
            for wp in self.waypoints:
                x_enu, y_enu, _ = enu_from_ned(wp.x, wp.y, 0.0)
                out.append((float(x_enu), float(y_enu)))
            return out
        if home is None:
            raise ConfigError(
                f"mission {self.name!r} is in frame global: placing it needs the home position"
            )
        points = _global_to_enu(self.waypoints, home)
        for i, (x, y) in enumerate(points):
            if math.hypot(x, y) > MAX_MISSION_RADIUS_M:
                raise ConfigError(
                    f"mission {self.name!r}: waypoint {i} is {math.hypot(x, y) / 1000:.0f} km "
                    f"from home ({home.lat:g}, {home.lon:g}); a mission stays within "
                    f"{MAX_MISSION_RADIUS_M / 1000:.0f} km"
                )
        return points

    def reference_path(self, home: Home | None = None) -> ReferencePath:
        """The line-and-arc reference path (Eq. 6) through the waypoints, ENU metres."""
        return ReferencePath.from_waypoints(self.waypoints_enu_m(home), self.turn_radii_m())

    def field_problems(self) -> Iterable[tuple[FieldPath, str]]:
        """Cross-field checks: D_active <= D_detect, coordinate ranges, fillets that fit."""
        guidance = self.guidance
        if (
            guidance is not None
            and guidance.d_active_m is not None
            and guidance.d_detect_m is not None
            and guidance.d_active_m > guidance.d_detect_m
        ):
            yield (
                ("guidance", "d_active_m"),
                f"must not exceed d_detect_m ({guidance.d_detect_m:g} m), "
                f"got {guidance.d_active_m:g}",
            )
        bad = False
        if self.frame is Frame.GLOBAL:
            for i, wp in enumerate(self.waypoints):
                if not -90.0 <= wp.x <= 90.0:
                    bad = True
                    yield (
                        ("waypoints", i, "x"),
                        f"latitude must be in [-90, 90] degrees, got {wp.x:g}",
                    )
                if not -180.0 <= wp.y <= 180.0:
                    bad = True
                    yield (
                        ("waypoints", i, "y"),
                        f"longitude must be in [-180, 180] degrees, got {wp.y:g}",
                    )
            if bad:
                return
            # Fillets fit or not the same way wherever home is: use S as the origin.
            first = self.waypoints[0]
            points = _global_to_enu(self.waypoints, Home(lat=first.x, lon=first.y, alt_m=0.0))
            for i, (x, y) in enumerate(points):
                if math.hypot(x, y) > MAX_MISSION_RADIUS_M:
                    bad = True
                    yield (
                        ("waypoints", i),
                        f"{math.hypot(x, y) / 1000:.0f} km from the first waypoint; a mission "
                        f"spans at most {MAX_MISSION_RADIUS_M / 1000:.0f} km",
                    )
        else:
            points = self.waypoints_enu_m()
            for i, wp in enumerate(self.waypoints):
                for axis, value in (("x", wp.x), ("y", wp.y)):
                    if abs(value) > MAX_MISSION_RADIUS_M:
                        bad = True
                        yield (
                            ("waypoints", i, axis),
                            f"{value:g} m is more than {MAX_MISSION_RADIUS_M / 1000:.0f} km "
                            "from home; a mission is local",
                        )
        if bad:
            return
        for index, message in fillet_problems(points, self.turn_radii_m()):
            if index < 0:
                yield ("waypoints",), message
            elif self.waypoints[index].turn_radius_m is not None and "radius" in message:
                yield ("waypoints", index, "turn_radius_m"), message
            else:
                yield ("waypoints", index), message


def _global_to_enu(waypoints: Iterable[Waypoint], home: Home) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for wp in waypoints:
        x_ned, y_ned, _ = local_ned_from_geodetic(wp.x, wp.y, 0.0, home.lat, home.lon, 0.0)
        x_enu, y_enu, _ = enu_from_ned(x_ned, y_ned, 0.0)
        out.append((float(x_enu), float(y_enu)))
    return out


def _normalise(document: YamlDocument) -> YamlDocument:
    """File conveniences -> the Mission schema: ``[x, y]`` -> ``{x:, y:}``; name from the stem.

    A waypoint list of the wrong length becomes a problem of the returned document (and its
    value REJECTED), so validation still reports everything else.
    """
    data = document.data
    problems: list[str] = []
    if "name" not in data:
        # The stem, made into a valid name ("my mission.yaml" -> "my_mission").
        stem = re.sub(r"[^A-Za-z0-9_.-]", "_", Path(document.source).stem).strip("_.-")
        data["name"] = stem[:64] or "mission"
    waypoints = data.get("waypoints")
    if isinstance(waypoints, list):
        for i, item in enumerate(waypoints):
            if not isinstance(item, list):
                continue
            if len(item) != 2:
                problems.append(
                    document.problem(
                        ("waypoints", i),
                        "expected [x, y] or {x: .., y: .., turn_radius_m: ..}, "
                        f"got a list of {len(item)} item{'' if len(item) == 1 else 's'}",
                    )
                )
                waypoints[i] = REJECTED
                continue
            waypoints[i] = {"x": item[0], "y": item[1]}
            for j, axis in enumerate(("x", "y")):
                line = document.lines.get(("waypoints", i, j))
                if line is not None:
                    document.lines[("waypoints", i, axis)] = line
    return dataclasses.replace(document, problems=document.problems + tuple(problems))


def load_mission_text(text: str, source_name: str = "<mission>") -> Mission:
    """Parse and validate mission YAML text; ConfigError lists every problem with its line."""
    if len(text.encode("utf-8", errors="surrogatepass")) > MAX_FILE_BYTES:
        raise ConfigError(f"{source_name}: the {WHAT} is larger than {MAX_FILE_BYTES} bytes")
    document = _normalise(parse_yaml_text(text, source_name, what=WHAT))
    return validate_document(document, Mission, what=WHAT)


def load_mission(path: str | Path) -> Mission:
    """Load and validate a mission file (interface.md, "Mission file").

    Raises ConfigError whose ``problems`` are ``<file>:<line>: <field path>: <message>``.
    """
    return load_mission_text(read_yaml_file(path, what=WHAT), str(path))


def dump_mission_yaml(mission: Mission) -> str:
    """The mission as a mission file that ``load_mission`` reads back equal to ``mission``.

    Floats are written with ``repr`` (exact round trip); a waypoint without an override is
    written ``[x, y]``; unset guidance parameters are left out.
    """
    data: dict[str, Any] = {
        "name": mission.name,
        "frame": mission.frame.value,
        "altitude_m": mission.altitude_m,
        "speed_mps": mission.speed_mps,
        "turn_radius_m": mission.turn_radius_m,
        "final_approach_m": mission.final_approach_m,
        "on_arrival": mission.on_arrival.value,
        "waypoints": [
            [wp.x, wp.y]
            if wp.turn_radius_m is None
            else {"x": wp.x, "y": wp.y, "turn_radius_m": wp.turn_radius_m}
            for wp in mission.waypoints
        ],
    }
    if mission.guidance is not None and mission.guidance.as_dict():
        data["guidance"] = mission.guidance.as_dict()
    header = (
        f"# geoavoid mission file ({enum_values(Frame)} frames; see interface.md).\n"
        f"# waypoints are in frame {mission.frame.value}"
        + (": x latitude, y longitude (degrees)" if mission.frame is Frame.GLOBAL else " (metres)")
        + "\n"
    )
    body = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
    return header + body
