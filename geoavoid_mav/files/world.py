"""The SITL's world file (interface.md, "World file"): home, start, obstacles, wind, sensor.

Positions are the paper's ENU frame in metres from ``home`` (x east, y north); ``start.yaw_deg``
is the paper's heading psi, degrees counter-clockwise from east (not a compass yaw).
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


class Obstacle(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A vertical cylinder: centre (x, y) in ENU metres at t = 0, radius_m in metres, and a
    constant velocity (vx, vy) in ENU m/s (0 for a fixed obstacle)."""

    id: Identifier
    x: float
    y: float
    radius_m: Positive
    vx: float = 0.0
    vy: float = 0.0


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
    """A SITL world: home, start, obstacles (file order kept), wind, sensor and an optional
    random seed (for sensor noise, dropout and gusts)."""

    home: Home
    start: Start
    obstacles: tuple[Obstacle, ...] = ()
    wind: Wind = Wind()
    sensor: Sensor = Sensor()
    seed: Annotated[int, Meta(ge=0)] | None = None

    def field_problems(self) -> Iterable[tuple[FieldPath, str]]:
        """Cross-field checks: unique obstacle ids, min range below max range."""
        first_index: dict[str, int] = {}
        for i, obstacle in enumerate(self.obstacles):
            if obstacle.id in first_index:
                yield (
                    ("obstacles", i, "id"),
                    f"duplicate obstacle id {obstacle.id!r} "
                    f"(already used by obstacles[{first_index[obstacle.id]}])",
                )
            else:
                first_index[obstacle.id] = i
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
