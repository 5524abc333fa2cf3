"""summary.json: the score of one simulated flight (its fields: docs/sitl.md and README.md).

:func:`score_flight` turns a FlightRecord (truth time series + the guidance's episodes) into a
:class:`Summary`; the kinematic flight and the full SITL flight use the same function.

Decisions the contract leaves open, fixed here:

- ``collided`` is decided on the unrounded truth distance: any penetration of contact
  (R_ob + R_mc), even a micrometre one, is a collision. Distances are rounded to 0.1 mm and times
  to 1 ms in the file, except that a distance inside contact is never rounded up to it (it is
  rounded down instead), so the file stays self-consistent: ``collided`` iff some
  ``min_distance_m < radius_m + vehicle_radius_m``.
- ``side`` of an obstacle is the side of the avoidance episodes attributed to it (the
  guidance's own choice, latched per episode). Where those disagree (the side changed between
  episodes) the truth track decides: the angle the obstacle-to-vehicle bearing sweeps over the
  flight, clockwise (the obstacle passed on the vehicle's right) -> ``left``. Never the velocity
  at one sample: in ESCAPE it points away from the obstacle, tying the side. It is ``none``
  when no avoidance episode is attributed to that obstacle.
- An episode is attributed to the world obstacle whose centre (at the episode's start time)
  is nearest the sensed centre (for a wall or a box: its point nearest the sensed centre).
- Obstacles are scored in the order given: the world's cylinders, then its walls, then its
  boxes (``geoavoid_mav.sim.run.scenario_from_files``). A moving cylinder is measured where it
  was at each sample (``sitl.world.motion``: world time = the record's time since
  t_track_start_s, 0 before it, as the SITL moves them). A wall's ``min_distance_m`` is to its
  centre line and its ``radius_m`` half its thickness (the contract); a box's is to the box
  itself (0 inside) and its ``radius_m`` 0, so contact is still D < radius_m + R_mc
  (``sitl.world.shapes``).
- ``reached_target``: the last sample is within target_tol_m (0.2 m) of T and slower than
  stop_speed_mps (0.1 m/s). ``success`` also needs no collision and flight_time_s within the
  time limit.
- ``flight_time_s`` runs from t_track_start_s to the guidance's stop (or the record's end);
  ``path_length_m`` is the truth track's length over the same span.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from geoavoid_mav.guidance.types import Side
from geoavoid_mav.sim.record import FlightRecord
from sitl.world import Cylinder, obstacle_points, world_items
from sitl.world.motion import world_time_s

TARGET_TOL_M = 0.2
STOP_SPEED_MPS = 0.1
_DIST_DIGITS = 4
_TIME_DIGITS = 3


class ObstacleLike(Protocol):
    """A world obstacle of any kind, as ``sitl.world.world_item`` reads it: a cylinder (id, x,
    y at t = 0, radius_m, optional vx, vy, patrol, route), a wall (id, from/start, to/end,
    thickness_m) or a box (id, x, y, length_m, width_m, yaw_deg); or their sitl.world
    geometry."""

    @property
    def id(self) -> str: ...


@dataclass(frozen=True)
class ObstacleResult:
    """One world obstacle's score: least centre distance D_t [m] and the side passed."""

    id: str
    radius_m: float
    min_distance_m: float
    side: str


@dataclass(frozen=True)
class EpisodeResult:
    """One avoidance episode, attributed to a world obstacle; times from tracking start [s]."""

    obstacle: str
    side: str
    t_start_s: float
    t_end_s: float


@dataclass(frozen=True)
class Summary:
    """The fields of summary.json, in the contract's order (see the module docstring)."""

    mission: str
    autopilot: str
    success: bool
    collided: bool
    reached_target: bool
    arrival_error_m: float
    flight_time_s: float
    path_length_m: float
    vehicle_radius_m: float
    obstacles: tuple[ObstacleResult, ...]
    avoidance_episodes: tuple[EpisodeResult, ...]
    wall_time_s: float
    total_wall_time_s: float

    def to_dict(self) -> dict[str, Any]:
        """The JSON object, keys in the contract's order."""
        return {
            "mission": self.mission,
            "autopilot": self.autopilot,
            "success": self.success,
            "collided": self.collided,
            "reached_target": self.reached_target,
            "arrival_error_m": self.arrival_error_m,
            "flight_time_s": self.flight_time_s,
            "path_length_m": self.path_length_m,
            "vehicle_radius_m": self.vehicle_radius_m,
            "obstacles": [
                {"id": o.id, "radius_m": o.radius_m, "min_distance_m": o.min_distance_m,
                 "side": o.side}
                for o in self.obstacles
            ],
            "avoidance_episodes": [
                {"obstacle": e.obstacle, "side": e.side, "t_start_s": e.t_start_s,
                 "t_end_s": e.t_end_s}
                for e in self.avoidance_episodes
            ],
            "wall_time_s": self.wall_time_s,
            "total_wall_time_s": self.total_wall_time_s,
        }

    def to_json(self) -> str:
        """summary.json's text (indented, newline-terminated)."""
        return json.dumps(self.to_dict(), indent=2) + "\n"

    def with_total_wall_time(self, total_wall_time_s: float) -> Summary:
        """A copy with total_wall_time_s set (known only once the command is done)."""
        return dataclasses.replace(
            self, total_wall_time_s=round(float(total_wall_time_s), _TIME_DIGITS)
        )


def _side_name(side: Side | int) -> str:
    return {Side.LEFT: "left", Side.RIGHT: "right"}.get(Side(int(side)), "none")


def _reported_distance(least_m: float, contact_m: float) -> float:
    """The least distance as the file gives it: to 0.1 mm, a penetration never shown as contact."""
    shown = round(least_m, _DIST_DIGITS)
    if least_m < contact_m <= shown:
        shown = math.floor(least_m * 10**_DIST_DIGITS) / 10**_DIST_DIGITS
    return shown


def _side_swept(rel_x_m: np.ndarray, rel_y_m: np.ndarray) -> str:
    """``left`` / ``right`` from the angle the bearing obstacle -> vehicle sweeps over the track.

    Passing an obstacle on its left (the obstacle on the vehicle's right) turns that bearing
    clockwise: a negative sweep. ``none`` for a track too short to sweep.
    """
    if rel_x_m.size < 2:
        return "none"
    bearing = np.unwrap(np.arctan2(rel_y_m, rel_x_m))
    swept_rad = float(bearing[-1] - bearing[0])
    if swept_rad == 0.0:
        return "none"
    return "left" if swept_rad < 0.0 else "right"


def score_flight(
    record: FlightRecord,
    obstacles: Sequence[ObstacleLike],
    mission_name: str,
    *,
    vehicle_radius_m: float,
    autopilot: str,
    wall_time_s: float,
    total_wall_time_s: float,
    time_limit_s: float = math.inf,
    target_tol_m: float = TARGET_TOL_M,
    stop_speed_mps: float = STOP_SPEED_MPS,
) -> Summary:
    """Score one flight (see the module docstring for every rule).

    Args:
        record: truth time series and the guidance's episodes.
        obstacles: the world's obstacles, cylinders then walls then boxes (ObstacleLike).
        mission_name: the mission's name.
        vehicle_radius_m: R_mc [m].
        autopilot: "px4", "ardupilot", or "none" for the kinematic model.
        wall_time_s: wall-clock time of the span flight_time_s covers [s].
        total_wall_time_s: wall-clock time of the whole command [s].
        time_limit_s: a flight longer than this is not a success [s].
    """
    t = record.t_s
    x = record.x_m
    y = record.y_m
    t0 = record.t_track_start_s
    t_end = record.t_stop_s if record.t_stop_s is not None else float(t[-1])
    span = (t >= t0) & (t <= t_end)
    xs = x[span]
    ys = y[span]
    path_length = float(np.hypot(np.diff(xs), np.diff(ys)).sum()) if xs.size > 1 else 0.0
    tx, ty = record.target_xy_m
    arrival_error = math.hypot(float(x[-1]) - tx, float(y[-1]) - ty)
    final_speed = math.hypot(float(record.vx_mps[-1]), float(record.vy_mps[-1]))
    flight_time = t_end - t0

    items = world_items(obstacles)
    world_t = world_time_s(t, t0)

    episodes: list[EpisodeResult] = []
    attributed: dict[int, set[str]] = {}  # obstacle index -> sides of its episodes
    for episode in record.episodes:
        if not items:
            break
        sx, sy = episode.sensed_xy_m
        points = obstacle_points(items, float(world_time_s(episode.t_start_s, t0)), sx, sy)
        nearest = min(range(len(items)), key=lambda i: math.dist(points[i], (sx, sy)))
        side_name = _side_name(episode.side)
        attributed.setdefault(nearest, set()).add(side_name)
        episodes.append(
            EpisodeResult(
                items[nearest].id,
                side_name,
                round(episode.t_start_s - t0, _TIME_DIGITS),
                round(episode.t_end_s - t0, _TIME_DIGITS),
            )
        )

    results: list[ObstacleResult] = []
    collided = False
    for i, item in enumerate(items):
        if isinstance(item, Cylinder):
            ox, oy = item.positions(world_t)  # where it was at each sample
        else:
            ox, oy = item.nearest_point(x, y)
        dist = np.hypot(ox - x, oy - y)
        least_m = float(dist.min())
        contact_m = float(item.radius_m) + float(vehicle_radius_m)
        collided |= least_m < contact_m
        side = "none"
        if i in attributed:
            sides = attributed[i] - {"none"}
            if len(sides) == 1:
                side = next(iter(sides))
            else:  # the side changed between episodes (or none was latched): the track says
                side = _side_swept(x[span] - ox[span], y[span] - oy[span])
        results.append(
            ObstacleResult(item.id, float(item.radius_m), _reported_distance(least_m, contact_m),
                           side)
        )

    reached = arrival_error <= target_tol_m and final_speed <= stop_speed_mps
    return Summary(
        mission=mission_name,
        autopilot=autopilot,
        success=bool(reached and not collided and flight_time <= time_limit_s),
        collided=bool(collided),
        reached_target=bool(reached),
        arrival_error_m=round(arrival_error, _DIST_DIGITS),
        flight_time_s=round(flight_time, _TIME_DIGITS),
        path_length_m=round(path_length, _DIST_DIGITS),
        vehicle_radius_m=float(vehicle_radius_m),
        obstacles=tuple(results),
        avoidance_episodes=tuple(episodes),
        wall_time_s=round(float(wall_time_s), _TIME_DIGITS),
        total_wall_time_s=round(float(total_wall_time_s), _TIME_DIGITS),
    )


def write_summary(summary: Summary, out_dir: Path) -> Path:
    """Write DIR/summary.json (creating DIR) and return its path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "summary.json"
    path.write_text(summary.to_json(), encoding="utf-8")
    return path
