"""The SITL's world: home point, spawn pose, vertical-cylinder obstacles, wind, range sensor.

All positions are in the paper's ENU frame (x east, y north, metres from ``home``); headings
are psi, counter-clockwise from east. The world file's schema and validation belong to
``geoavoid_mav.files.load_world``; :func:`load_sim_world` adapts its result to the frozen
dataclasses here, which are what the SITL's sensors, autopilot and truth recorder read.
Obstacles may move at constant velocity: :meth:`Cylinder.position_at` is the one place that
says where an obstacle is at simulated time ``t_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from geoavoid_mav.files import load_world


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder obstacle (infinitely tall), ENU metres at t = 0, velocity in m/s."""

    id: str
    x_m: float
    y_m: float
    radius_m: float
    vx_mps: float = 0.0
    vy_mps: float = 0.0

    def position_at(self, t_s: float) -> tuple[float, float]:
        """Centre (x_m, y_m) ENU at simulated time ``t_s`` (constant velocity from t = 0)."""
        return self.x_m + self.vx_mps * t_s, self.y_m + self.vy_mps * t_s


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
    wind: WindSpec = field(default_factory=WindSpec)
    sensor: RangeSensorSpec = field(default_factory=RangeSensorSpec)
    seed: int = 0

    def obstacle_positions(self, t_s: float) -> tuple[tuple[float, float], ...]:
        """Every obstacle's centre (x_m, y_m) ENU at ``t_s``, in the world file's order."""
        return tuple(ob.position_at(t_s) for ob in self.obstacles)


DEFAULT_WORLD = SimWorld()
"""No obstacles, home at interface.md's example point, spawn at the origin facing east."""


def _get(obj: Any, name: str, default: Any = None) -> Any:
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def sim_world_from(world: Any) -> SimWorld:
    """Adapt a ``geoavoid_mav.files.World`` (already validated) to :class:`SimWorld`."""
    home = _get(world, "home")
    start = _get(world, "start")
    wind = _get(world, "wind")
    sensor = _get(world, "sensor")
    obstacles = tuple(
        Cylinder(
            id=str(_get(ob, "id")),
            x_m=float(_get(ob, "x")),
            y_m=float(_get(ob, "y")),
            radius_m=float(_get(ob, "radius_m")),
            vx_mps=float(_get(ob, "vx", 0.0) or 0.0),
            vy_mps=float(_get(ob, "vy", 0.0) or 0.0),
        )
        for ob in (_get(world, "obstacles") or ())
    )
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
        wind=wind_spec,
        sensor=sensor_spec,
        seed=int(seed or 0),
    )


def load_sim_world(path: str | Path) -> SimWorld:
    """Load and validate a world file (ConfigError naming the field when it is wrong)."""
    return sim_world_from(load_world(Path(path)))
