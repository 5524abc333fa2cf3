"""The SITL's world: home point, spawn pose, cylinders, walls, boxes, wind, range sensor.

All positions are in the paper's ENU frame (x east, y north, metres from ``home``); headings
are psi, counter-clockwise from east. The world file's schema and validation belong to
``geoavoid_mav.files.load_world``; :func:`load_sim_world` adapts its result to the frozen
dataclasses here, which are what the SITL's sensors, autopilot and truth recorder read, and
:func:`world_items` does the same for the kinematic model and the scorer.

Cylinders move (:mod:`.motion`: constant velocity, patrol, route): :meth:`Cylinder.position_at`
is the one place that says where one is at world time ``t_s`` (0 when tracking starts). Walls
and boxes are fixed convex polygons (:mod:`.shapes`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from geoavoid_mav.files import load_world
from sitl.world.motion import Motion, MotionKind
from sitl.world.shapes import Block, Shape, Slab


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder obstacle (infinitely tall), ENU metres at t = 0, velocity in m/s.

    ``motion`` None means constant velocity (vx_mps, vy_mps) from (x_m, y_m); a patrol or a
    route sets it (then vx_mps, vy_mps are 0).
    """

    id: str
    x_m: float
    y_m: float
    radius_m: float
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    motion: Motion | None = None

    def __post_init__(self) -> None:
        if self.motion is None:
            object.__setattr__(
                self, "motion", Motion.constant(self.x_m, self.y_m, self.vx_mps, self.vy_mps)
            )

    @property
    def path(self) -> Motion:
        """The cylinder's motion (never None after construction)."""
        assert self.motion is not None
        return self.motion

    def position_at(self, t_s: float) -> tuple[float, float]:
        """Centre (x_m, y_m) ENU at world time ``t_s`` (seconds since tracking started)."""
        return self.path.position_at(t_s)

    def positions(self, t_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Centres (x, y) ENU at an array of world times."""
        return self.path.positions(t_s)


@dataclass(frozen=True)
class RangeSensorSpec:
    """The 2-D range sensor (OBSTACLE_DISTANCE): ``sectors`` x (360/sectors) degrees, body FRD.

    Ranges in metres; ``rate_hz`` of simulated time; ``noise_std_m`` Gaussian range noise;
    ``dropout`` probability that a sector reads unknown; ``distance_sensor`` also emits one
    DISTANCE_SENSOR per 45-degree orientation.
    """

    sectors: int = 72
    max_range_m: float = 5.0
    min_range_m: float = 0.2
    rate_hz: float = 10.0
    noise_std_m: float = 0.0
    dropout: float = 0.0
    distance_sensor: bool = False

    @property
    def increment_deg(self) -> float:
        return 360.0 / self.sectors


@dataclass(frozen=True)
class WindSpec:
    """Mean wind ``speed_mps`` blowing from ``from_deg`` (compass, clockwise from north)."""

    speed_mps: float = 0.0
    from_deg: float = 0.0
    gust_mps: float = 0.0


@dataclass(frozen=True)
class SimWorld:
    """Everything the SITL needs from a world file (see interface.md, "World file")."""

    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    start_x_m: float = 0.0
    start_y_m: float = 0.0
    start_psi_rad: float = 0.0
    obstacles: tuple[Cylinder, ...] = ()
    walls: tuple[Slab, ...] = ()
    boxes: tuple[Block, ...] = ()
    wind: WindSpec = field(default_factory=WindSpec)
    sensor: RangeSensorSpec = field(default_factory=RangeSensorSpec)
    seed: int = 0

    def obstacle_positions(self, t_s: float) -> tuple[tuple[float, float], ...]:
        """Every obstacle's centre (x_m, y_m) ENU at ``t_s``, in the world file's order."""
        return tuple(ob.position_at(t_s) for ob in self.obstacles)

    @property
    def shapes(self) -> tuple[Shape, ...]:
        """Walls then boxes, in the world file's order (fixed: the sensor's polygons)."""
        return (*self.walls, *self.boxes)


DEFAULT_WORLD = SimWorld()
"""No obstacles, home at interface.md's example point, spawn at the origin facing east."""


def _get(obj: Any, name: str, default: Any = None) -> Any:
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def _xy(point: Any) -> tuple[float, float]:
    return float(point[0]), float(point[1])


def cylinder_from(ob: Any) -> Cylinder:
    """A :class:`Cylinder` from a world file's obstacle (or any object with its fields:
    id, x, y, radius_m, optional vx, vy, patrol, route)."""
    if isinstance(ob, Cylinder):
        return ob
    x, y = float(_get(ob, "x")), float(_get(ob, "y"))
    motion = None
    for key, kind in (("patrol", MotionKind.PATROL), ("route", MotionKind.ROUTE)):
        path = _get(ob, key)
        if path is not None:
            motion = Motion(kind, x, y, waypoints=tuple(_xy(p) for p in _get(path, "waypoints")),
                            speed_mps=float(_get(path, "speed_mps")))
    return Cylinder(
        id=str(_get(ob, "id")), x_m=x, y_m=y, radius_m=float(_get(ob, "radius_m")),
        vx_mps=0.0 if motion else float(_get(ob, "vx", 0.0) or 0.0),
        vy_mps=0.0 if motion else float(_get(ob, "vy", 0.0) or 0.0),
        motion=motion,
    )


def slab_from(wall: Any) -> Slab:
    """A :class:`Slab` from a world file's wall (id, start/from, end/to, thickness_m)."""
    if isinstance(wall, Slab):
        return wall
    return Slab(str(_get(wall, "id")), _xy(_get(wall, "start") or _get(wall, "from")),
                _xy(_get(wall, "end") or _get(wall, "to")), float(_get(wall, "thickness_m")))


def block_from(box: Any) -> Block:
    """A :class:`Block` from a world file's box (id, x, y, length_m, width_m, yaw_deg)."""
    if isinstance(box, Block):
        return box
    return Block(str(_get(box, "id")), float(_get(box, "x")), float(_get(box, "y")),
                 float(_get(box, "length_m")), float(_get(box, "width_m")),
                 math.radians(float(_get(box, "yaw_deg", 0.0) or 0.0)))


def world_item(item: Any) -> Cylinder | Shape:
    """One world obstacle of any kind as geometry: a wall (it has ``thickness_m``), a box
    (``length_m``) or else a cylinder."""
    if isinstance(item, Cylinder | Slab | Block):
        return item
    if _get(item, "thickness_m") is not None:
        return slab_from(item)
    if _get(item, "length_m") is not None:
        return block_from(item)
    return cylinder_from(item)


def world_items(items: Iterable[Any]) -> tuple[Cylinder | Shape, ...]:
    """:func:`world_item` of each, order kept (summary.json's order)."""
    return tuple(world_item(item) for item in items)


def obstacle_points(items: Iterable[Cylinder | Shape], t_world_s: float, x_m: float,
                    y_m: float) -> list[tuple[float, float]]:
    """Each obstacle's point that counts, seen from (x_m, y_m) at world time ``t_world_s``: a
    cylinder's centre, a wall's or a box's nearest point (what distances are measured to)."""
    out: list[tuple[float, float]] = []
    for item in items:
        if isinstance(item, Cylinder):
            out.append(item.position_at(t_world_s))
        else:
            nx, ny = item.nearest_point(x_m, y_m)
            out.append((float(nx), float(ny)))
    return out


def sim_world_from(world: Any) -> SimWorld:
    """Adapt a ``geoavoid_mav.files.World`` (already validated) to :class:`SimWorld`."""
    home = _get(world, "home")
    start = _get(world, "start")
    wind = _get(world, "wind")
    sensor = _get(world, "sensor")
    obstacles = tuple(cylinder_from(ob) for ob in (_get(world, "obstacles") or ()))
    walls = tuple(slab_from(w) for w in (_get(world, "walls") or ()))
    boxes = tuple(block_from(b) for b in (_get(world, "boxes") or ()))
    defaults = RangeSensorSpec()
    sensor_spec = defaults
    if sensor is not None:
        sensor_spec = RangeSensorSpec(
            sectors=int(_get(sensor, "sectors", defaults.sectors)),
            max_range_m=float(_get(sensor, "max_range_m", defaults.max_range_m)),
            min_range_m=float(_get(sensor, "min_range_m", defaults.min_range_m)),
            rate_hz=float(_get(sensor, "rate_hz", defaults.rate_hz)),
            noise_std_m=float(_get(sensor, "noise_std_m", defaults.noise_std_m)),
            dropout=float(_get(sensor, "dropout", defaults.dropout)),
            distance_sensor=bool(_get(sensor, "distance_sensor", defaults.distance_sensor)),
        )
    wind_spec = WindSpec()
    if wind is not None:
        wind_spec = WindSpec(
            speed_mps=float(_get(wind, "speed_mps", 0.0)),
            from_deg=float(_get(wind, "from_deg", 0.0)),
            gust_mps=float(_get(wind, "gust_mps", 0.0)),
        )
    seed = _get(world, "seed", 0)
    return SimWorld(
        home_lat_deg=float(_get(home, "lat")),
        home_lon_deg=float(_get(home, "lon")),
        home_alt_m=float(_get(home, "alt_m")),
        start_x_m=float(_get(start, "x", 0.0)),
        start_y_m=float(_get(start, "y", 0.0)),
        start_psi_rad=math.radians(float(_get(start, "yaw_deg", 0.0))),
        obstacles=obstacles,
        walls=walls,
        boxes=boxes,
        wind=wind_spec,
        sensor=sensor_spec,
        seed=int(seed or 0),
    )


def load_sim_world(path: str | Path) -> SimWorld:
    """Load and validate a world file (ConfigError naming the field when it is wrong)."""
    return sim_world_from(load_world(Path(path)))
