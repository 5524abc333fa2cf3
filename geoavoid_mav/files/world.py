"""The SITL's world file (interface.md, "World file"): home, start, obstacles, walls, boxes,
wind, sensor.

Positions are the paper's ENU frame in metres from ``home`` (x east, y north); ``start.yaw_deg``
is the paper's heading psi, degrees counter-clockwise from east (not a compass yaw). Times are
seconds from t = 0 of summary.json (tracking starts). How obstacles move and what walls and
boxes are: docs/sitl.md, "World file".
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated

import msgspec
from msgspec import Meta

from geoavoid_mav.files.yaml_struct import FieldPath, load_yaml_struct, load_yaml_struct_text
from geoavoid_mav.frames import wrap_pi

WHAT = "world file"

Latitude = Annotated[float, Meta(ge=-90.0, le=90.0, description="degrees, WGS-84")]
Longitude = Annotated[float, Meta(ge=-180.0, le=180.0, description="degrees, WGS-84")]
# Where a multicopter can be: below the Dead Sea shore to above the highest airfields.
AltitudeAmsl = Annotated[float, Meta(ge=-500.0, le=9000.0, description="metres above MSL")]
# Identifiers end up in summary.json and file names: keep them plain.
Identifier = Annotated[str, Meta(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_.-]+$")]
NonNegative = Annotated[float, Meta(ge=0.0)]
Positive = Annotated[float, Meta(gt=0.0)]
Degrees = Annotated[float, Meta(ge=-360.0, le=360.0)]


class Home(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The geodetic origin of the world's ENU frame (the SITL's local NED origin).

    Fields: lat, lon in degrees (WGS-84); alt_m in metres above mean sea level.
    """

    lat: Latitude
    lon: Longitude
    alt_m: AltitudeAmsl


class Start(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Where the vehicle is spawned: x, y in ENU metres; yaw_deg the paper's psi (CCW from east)."""

    x: float
    y: float
    yaw_deg: Degrees = 0.0

    @property
    def psi_rad(self) -> float:
        """The start heading psi in radians, CCW from east, wrapped to (-pi, pi]."""
        return float(wrap_pi(math.radians(self.yaw_deg)))


#: An ENU point [x, y] in metres, as a two-element list in the file.
Point = Annotated[tuple[float, float], Meta(description="[x, y] ENU metres")]
#: Obstacle speeds: a walking person to a fast multicopter.
Speed = Annotated[float, Meta(gt=0.0, le=30.0, description="m/s")]


class PathMotion(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A cylinder's path: from its (x, y) through ``waypoints`` (ENU metres) at ``speed_mps``.

    As ``patrol`` the cylinder goes back and forth along that polyline for ever; as ``route``
    (a second vehicle flying its own line) it flies it once and then hovers at its end.
    """

    waypoints: Annotated[tuple[Point, ...], Meta(min_length=1, max_length=64)]
    speed_mps: Speed


class Obstacle(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A vertical cylinder: centre (x, y) in ENU metres at t = 0, radius_m in metres.

    Its motion, one of: a constant velocity (vx, vy) in ENU m/s (0 for a fixed obstacle); a
    ``patrol`` back and forth along a polyline; a ``route`` flown once (a second vehicle).
    """

    id: Identifier
    x: float
    y: float
    radius_m: Positive
    vx: float = 0.0
    vy: float = 0.0
    patrol: PathMotion | None = None
    route: PathMotion | None = None

    def field_problems(self) -> Iterable[tuple[FieldPath, str]]:
        """One motion per obstacle; no zero-length leg on a path."""
        moving = [name for name in ("patrol", "route") if getattr(self, name) is not None]
        if self.vx != 0.0 or self.vy != 0.0:
            moving.insert(0, "vx/vy")
        if len(moving) > 1:
            got = " and ".join(moving)
            yield ((moving[1],), f"one motion per obstacle, got {got}")
        for name in ("patrol", "route"):
            motion: PathMotion | None = getattr(self, name)
            if motion is None:
                continue
            previous = (self.x, self.y)
            for i, point in enumerate(motion.waypoints):
                if math.dist(previous, point) < 1e-6:
                    yield ((name, "waypoints", i), f"repeats the point before it {list(point)}")
                previous = point


class Wall(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A straight wall: a vertical slab from ``from`` to ``to`` (ENU metres, its centre line)
    ``thickness_m`` thick (metres), fixed."""

    id: Identifier
    start: Point = msgspec.field(name="from")
    end: Point = msgspec.field(name="to")
    thickness_m: Annotated[float, Meta(gt=0.0, le=50.0)]

    def field_problems(self) -> Iterable[tuple[FieldPath, str]]:
        """A wall has a length."""
        if math.dist(self.start, self.end) < 1e-6:
            yield (("to",), f"equals from {list(self.start)}: a wall needs a length")


class Box(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A fixed rectangular block: centre (x, y) in ENU metres, ``length_m`` along its own axis,
    ``width_m`` across it, the axis at ``yaw_deg`` counter-clockwise from east (like psi)."""

    id: Identifier
    x: float
    y: float
    length_m: Annotated[float, Meta(gt=0.0, le=1000.0)]
    width_m: Annotated[float, Meta(gt=0.0, le=1000.0)]
    yaw_deg: Degrees = 0.0


class Wind(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Mean wind speed_mps (m/s), the direction it blows FROM in degrees clockwise from north
    (meteorological convention), and gust_mps, the amplitude of gusts (m/s)."""

    speed_mps: Annotated[float, Meta(ge=0.0, le=30.0)] = 0.0
    from_deg: Degrees = 0.0
    gust_mps: Annotated[float, Meta(ge=0.0, le=30.0)] = 0.0


class Sensor(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """The horizontal range sensor (OBSTACLE_DISTANCE, up to 72 sectors over 360 degrees).

    Fields: sectors (count, 1..72); max_range_m, min_range_m (metres); rate_hz (Hz);
    noise_std_m (metres, Gaussian on each reading); dropout (probability, 0..1, that a sector
    reads unknown); distance_sensor (also emit DISTANCE_SENSOR messages).
    """

    sectors: Annotated[int, Meta(ge=1, le=72)] = 72
    max_range_m: Annotated[float, Meta(gt=0.0, le=100.0)] = 5.0
    min_range_m: NonNegative = 0.2
    rate_hz: Annotated[float, Meta(gt=0.0, le=100.0)] = 10.0
    noise_std_m: NonNegative = 0.0
    dropout: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.0
    distance_sensor: bool = False


class World(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A SITL world: home, start, obstacles (cylinders), walls and boxes (file order kept),
    wind, sensor and an optional random seed (for sensor noise, dropout and gusts)."""

    home: Home
    start: Start
    obstacles: tuple[Obstacle, ...] = ()
    walls: tuple[Wall, ...] = ()
    boxes: tuple[Box, ...] = ()
    wind: Wind = Wind()
    sensor: Sensor = Sensor()
    seed: Annotated[int, Meta(ge=0)] | None = None

    def field_problems(self) -> Iterable[tuple[FieldPath, str]]:
        """Cross-field checks: ids unique over obstacles, walls and boxes (they share
        summary.json's list), each item's own checks, min range below max range."""
        first: dict[str, str] = {}
        items: list[tuple[str, int, Obstacle | Wall | Box]] = [
            *(("obstacles", i, o) for i, o in enumerate(self.obstacles)),
            *(("walls", i, w) for i, w in enumerate(self.walls)),
            *(("boxes", i, b) for i, b in enumerate(self.boxes)),
        ]
        for key, i, item in items:
            if item.id in first:
                yield (
                    (key, i, "id"),
                    f"duplicate obstacle id {item.id!r} (already used by {first[item.id]})",
                )
            else:
                first[item.id] = f"{key}[{i}]"
            if isinstance(item, Obstacle | Wall):
                for path, message in item.field_problems():
                    yield ((key, i, *path), message)
        if self.sensor.min_range_m >= self.sensor.max_range_m:
            yield (
                ("sensor", "min_range_m"),
                f"must be below max_range_m ({self.sensor.max_range_m:g} m), "
                f"got {self.sensor.min_range_m:g}",
            )


def load_world(path: str | Path) -> World:
    """Load and validate a world file; ConfigError lists every problem with field and line."""
    return load_yaml_struct(path, World, what=WHAT)


def load_world_text(text: str, source_name: str = "<world>") -> World:
    """``load_world`` for text already in memory."""
    return load_yaml_struct_text(text, World, source_name, what=WHAT)
