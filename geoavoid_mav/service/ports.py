"""What the service's pipeline is given from outside: its interfaces to perception, the
mission download and systemd, and the mission it flies (ENU metres, seconds)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from geoavoid_mav.guidance import Obstacles
from geoavoid_mav.mavlink.typed import Message
from geoavoid_mav.path import ReferencePath
from geoavoid_mav.service.machine import MissionStatus, OnArrival


class Notifier(Protocol):
    """The sd_notify client (geoavoid_mav/service/sdnotify.py) as the loop uses it."""

    def ready(self, status: str = "") -> None: ...
    def status(self, text: str) -> None: ...
    def watchdog_if_due(self) -> bool: ...
    def stopping(self) -> None: ...


class ObstacleFeed(Protocol):
    """Perception as the service uses it (ENU frame, seconds of autopilot time).

    ``on_scan`` takes OBSTACLE_DISTANCE / DISTANCE_SENSOR with the pose at the scan's time and
    returns False (counted by the feed) for a scan it rejected; ``obstacles`` gives the tracked
    obstacles nearest to the vehicle at (``x_m``, ``y_m``) as the guidance core's arrays
    (N = 1); ``last_scan_wall_s`` / ``last_scan_t_s``
    the wall / autopilot time of the newest accepted scan (-inf before any);
    ``blind_in_direction`` whether unknown sectors cover the cone of half-width
    ``half_width_rad`` around ENU direction ``direction_rad``.
    """

    def on_scan(
        self, msg: Message, t_s: float, x_m: float, y_m: float, psi_rad: float, wall_s: float
    ) -> bool: ...
    def obstacles(self, t_s: float, x_m: float, y_m: float) -> Obstacles: ...
    def last_scan_wall_s(self) -> float: ...
    def last_scan_t_s(self) -> float: ...
    def blind_in_direction(self, direction_rad: float, half_width_rad: float) -> bool: ...
    def reset(self) -> None: ...


@dataclass(frozen=True)
class LoadedMission:
    """What the flight needs of a downloaded mission (ENU metres, m/s, metres up).

    ``reference``: the path of Eq. (6), ``target_xy_m``: T,
    ``altitude_m``: h, ``speed_mps``: v_r, ``final_approach_m`` (Eq. 31), ``on_arrival``.
    """

    reference: ReferencePath
    target_xy_m: tuple[float, float]
    altitude_m: float
    speed_mps: float
    final_approach_m: float
    on_arrival: OnArrival
    path_xy_m: tuple[tuple[float, float], ...]


class MissionSource(Protocol):
    """Downloads the autopilot's mission without blocking (see :mod:`.feeds`)."""

    def start(self, now_wall_s: float) -> None: ...
    def on_message(self, msg: Message) -> bool: ...
    def tick(self, now_wall_s: float) -> None: ...
    @property
    def status(self) -> MissionStatus: ...
    @property
    def error(self) -> str: ...
    def mission(self) -> LoadedMission: ...
