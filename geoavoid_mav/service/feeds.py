"""The service's two data sources besides the autopilot's telemetry.

- :class:`PerceptionFeed`: OBSTACLE_DISTANCE / DISTANCE_SENSOR into tracked obstacles, through
  the perception module (:class:`geoavoid_mav.perception.Perception`), with the vehicle pose
  of the scan's time; obstacles come out as the guidance core's arrays (ENU, N = 1).
- :class:`MavlinkMissionSource`: downloads the autopilot's mission with the MAVLink engineer's
  non-blocking :class:`~geoavoid_mav.mavlink.mission_client.MissionDownload` and turns it into
  a :class:`~geoavoid_mav.service.ports.LoadedMission` (reference path of Eq. 6 in ENU metres
  from the local origin = the autopilot's GPS_GLOBAL_ORIGIN).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import cast

import numpy as np

from geoavoid_mav.errors import GeoavoidError
from geoavoid_mav.files import Home
from geoavoid_mav.files.mission import Frame
from geoavoid_mav.guidance import Obstacles
from geoavoid_mav.mavlink.link import MessageLink
from geoavoid_mav.mavlink.mission_client import MissionDownload, TransferState
from geoavoid_mav.mavlink.mission_items import mission_from_items
from geoavoid_mav.mavlink.typed import DistanceSensor, GpsGlobalOrigin, Message, ObstacleDistance
from geoavoid_mav.perception import (
    Perception,
    PerceptionConfig,
    PoseEnu,
)
from geoavoid_mav.service.machine import MissionStatus
from geoavoid_mav.service.ports import LoadedMission

PATH_SAMPLE_STEP_M = 0.25  # the drawn path's resolution


class PerceptionFeed:
    """:class:`~geoavoid_mav.service.ports.ObstacleFeed` over the perception tracker."""

    def __init__(self, config: PerceptionConfig | None = None) -> None:
        self._config = config
        self._perception = Perception(config)
        self._last_scan_wall_s = -math.inf
        self._last_scan_t_s = -math.inf
        self._t_s = math.nan
        self.rejected = 0

    def on_scan(
        self, msg: Message, t_s: float, x_m: float, y_m: float, psi_rad: float, wall_s: float
    ) -> bool:
        """Take one scan seen from the pose (ENU) at autopilot time ``t_s``."""
        pose = PoseEnu(t_s=t_s, x_m=x_m, y_m=y_m, psi_rad=psi_rad)
        source = msg.get_srcSystem() * 256 + msg.get_srcComponent()
        # The casts: the type name is checked here; ScanQueue holds only the two scan types.
        if msg.get_type() == "OBSTACLE_DISTANCE":
            msg = cast(ObstacleDistance, msg)
            reason = self._perception.add_obstacle_distance(
                pose,
                list(msg.distances),
                int(msg.increment),
                float(msg.increment_f),
                float(msg.angle_offset),
                int(msg.min_distance),
                int(msg.max_distance),
                int(msg.frame),
                t_s,
                source,
            )
        else:
            msg = cast(DistanceSensor, msg)
            reason = self._perception.add_distance_sensor(
                pose,
                int(msg.current_distance),
                int(msg.min_distance),
                int(msg.max_distance),
                int(msg.orientation),
                t_s,
                float(getattr(msg, "horizontal_fov", 0.0)),
                int(getattr(msg, "signal_quality", 0)),
                source,
            )
        if reason is not None:
            self.rejected += 1
            return False
        self._last_scan_wall_s = wall_s
        self._last_scan_t_s = t_s
        self._t_s = t_s
        return True

    def obstacles(self, t_s: float, x_m: float, y_m: float) -> Obstacles:
        """The tracks nearest to the vehicle at (``x_m``, ``y_m``) ENU, as guidance arrays."""
        pose = PoseEnu(t_s=t_s, x_m=x_m, y_m=y_m, psi_rad=math.nan)  # the cut needs no heading
        return self._perception.guidance_obstacles(t_s, pose)

    def last_scan_wall_s(self) -> float:
        return self._last_scan_wall_s

    def last_scan_t_s(self) -> float:
        return self._last_scan_t_s

    def blind_in_direction(self, direction_rad: float, half_width_rad: float) -> bool:
        if math.isnan(self._t_s):
            return True  # no scan yet: unknown is not free
        return self._perception.blind_in_direction(direction_rad, half_width_rad, self._t_s)

    def reset(self) -> None:
        """Keep scans (coverage) but forget nothing: tracks time out on their own."""


def home_from_origin(origin: GpsGlobalOrigin) -> Home:
    """GPS_GLOBAL_ORIGIN (1e-7 degrees, millimetres AMSL) -> the files module's Home."""
    return Home(
        lat=int(origin.latitude) / 1e7,
        lon=int(origin.longitude) / 1e7,
        alt_m=int(origin.altitude) / 1000.0,
    )


class MavlinkMissionSource:
    """:class:`~geoavoid_mav.service.ports.MissionSource` over the MAVLink mission protocol."""

    def __init__(
        self,
        link: MessageLink,
        *,
        target: tuple[int, int],
        home: Callable[[], Home | None],
        with_home_item: Callable[[], bool],
        timeout_s: float = 1.0,
        retries: int = 5,
    ) -> None:
        self._link = link
        self._target = target
        self._home = home
        self._with_home_item = with_home_item
        self._timeout_s = timeout_s
        self._retries = retries
        self._download: MissionDownload | None = None
        self._status = MissionStatus.NONE
        self._error = ""
        self._mission: LoadedMission | None = None

    @property
    def status(self) -> MissionStatus:
        return self._status

    @property
    def error(self) -> str:
        return self._error

    def start(self, now_wall_s: float) -> None:
        self._mission = None
        self._error = ""
        self._download = MissionDownload(
            self._link, target=self._target, timeout_s=self._timeout_s, retries=self._retries
        )
        self._download.start(now_wall_s)
        self._status = MissionStatus.LOADING

    def on_message(self, msg: Message) -> bool:
        download = self._download
        if download is None or self._status is not MissionStatus.LOADING:
            return False
        taken = download.on_message(msg)
        self._finish()
        return taken

    def tick(self, now_wall_s: float) -> None:
        download = self._download
        if download is None or self._status is not MissionStatus.LOADING:
            return
        download.tick(now_wall_s)
        self._finish()

    def _finish(self) -> None:
        download = self._download
        if download is None:
            return
        if download.state is TransferState.FAILED:
            self._status = MissionStatus.FAILED
            self._error = str(download.error)
        elif download.state is TransferState.DONE:
            try:
                self._mission = self._convert(download)
                self._status = MissionStatus.READY
            except GeoavoidError as error:
                self._status = MissionStatus.FAILED
                self._error = str(error)

    def _convert(self, download: MissionDownload) -> LoadedMission:
        home = self._home()
        if home is None:
            raise GeoavoidError("mission: no GPS_GLOBAL_ORIGIN yet, cannot place the waypoints")
        mission = mission_from_items(
            download.items,
            home,
            "vehicle",
            frame=Frame.ENU,
            with_home_item=self._with_home_item(),
        )
        reference = mission.reference_path(home)
        s = np.linspace(
            0.0, reference.length_m, max(2, int(reference.length_m / PATH_SAMPLE_STEP_M))
        )
        sample = reference.sample(s)
        path = tuple(
            (float(x), float(y))
            for x, y in zip(np.asarray(sample.x_m), np.asarray(sample.y_m), strict=True)
        )
        end = mission.waypoints_enu_m(home)[-1]
        return LoadedMission(
            reference=reference,
            target_xy_m=(float(end[0]), float(end[1])),
            altitude_m=float(mission.altitude_m),
            speed_mps=float(mission.speed_mps),
            final_approach_m=float(mission.final_approach_m),
            on_arrival=mission.on_arrival,
            path_xy_m=path,
        )

    def mission(self) -> LoadedMission:
        if self._mission is None:
            raise GeoavoidError(f"mission not loaded ({self._status.value}): {self._error}")
        return self._mission
