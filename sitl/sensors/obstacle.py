"""The range sensor's messages: OBSTACLE_DISTANCE (and optionally DISTANCE_SENSOR).

The ray-cast is ``sitl.sensors.range`` (nearest return per sector, body FRD bearings
clockwise from the nose, metres, ``inf`` free, ``nan`` unknown); the field encoding is
``geoavoid_mav.perception.scan.RangeScan.to_obstacle_distance_fields`` (centimetres,
UINT16_MAX unknown, max_distance + 1 free, increment / increment_f, angle_offset = bearing of
element 0, MAV_FRAME_BODY_FRD), the one encoder of the project. Messages come from the
autopilot component (system 1, component 1) as the contract fixes, stamped on the SITL clock.

DISTANCE_SENSOR (when the world's ``sensor.distance_sensor`` is true): eight messages per scan,
one per MAV_SENSOR_ROTATION_YAW_0..315 (orientation 0..7, 45 degrees apart), each the nearest
reading of the sectors within +/- 22.5 degrees of its direction, ``horizontal_fov`` 45 degrees.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.messages import time_boot_ms
from sitl.sensors.nav import NavState
from sitl.sensors.range import RangeSensor, RangeSensorConfig
from sitl.world import SimWorld

_FOV_RAD = math.radians(45.0)


class ObstacleSensor:
    """The world's range sensor as MAVLink messages (see the module docstring)."""

    def __init__(self, world: SimWorld, rng: np.random.Generator) -> None:
        spec = world.sensor
        self.world = world
        self.sensor = RangeSensor(
            RangeSensorConfig(
                sectors=spec.sectors,
                increment_deg=spec.increment_deg,
                min_range_m=spec.min_range_m,
                max_range_m=spec.max_range_m,
                rate_hz=spec.rate_hz,
                noise_std_m=spec.noise_std_m,
                dropout_prob=spec.dropout,
            ),
            rng,
        )
        self.distance_sensor = spec.distance_sensor
        self._radii = np.array([ob.radius_m for ob in world.obstacles], dtype=np.float64)
        # Walls and boxes are fixed: their polygons once, (K, 4, 2) ENU metres.
        self._polygons = np.array([shape.corners_m for shape in world.shapes],
                                  dtype=np.float64).reshape(-1, 4, 2)
        bearings = self.sensor.bearings_rad
        self._octants = [
            np.abs(np.angle(np.exp(1j * (bearings - k * math.pi / 4.0)))) <= _FOV_RAD / 2 + 1e-9
            for k in range(8)
        ]

    def messages(
        self, t_us: int, state: NavState, obstacles_xy: Sequence[tuple[float, float]]
    ) -> list[mavlink.MAVLink_message]:
        """One scan at ``t_us`` from ``state`` against the cylinders where they are now
        (``obstacles_xy``, the world's order) and the world's walls and boxes."""
        ox = np.array([p[0] for p in obstacles_xy], dtype=np.float64)
        oy = np.array([p[1] for p in obstacles_xy], dtype=np.float64)
        scan = self.sensor.scan(t_us / 1e6, state.x_m, state.y_m, state.psi_rad, ox, oy,
                                self._radii, polygons_m=self._polygons)
        f = scan.to_obstacle_distance_fields(time_usec=int(t_us))
        out: list[mavlink.MAVLink_message] = [
            mavlink.MAVLink_obstacle_distance_message(
                f.time_usec, mavlink.MAV_DISTANCE_SENSOR_LASER, list(f.distances_cm),
                f.increment_deg, f.min_distance_cm, f.max_distance_cm, f.increment_f_deg,
                f.angle_offset_deg, f.frame,
            )
        ]
        if self.distance_sensor:
            out.extend(self._distance_sensors(t_us, np.asarray(scan.distances_m)))
        return out

    def _distance_sensors(
        self, t_us: int, distances_m: np.ndarray
    ) -> list[mavlink.MAVLink_distance_sensor_message]:
        spec = self.world.sensor
        min_cm = round(spec.min_range_m * 100.0)
        max_cm = round(spec.max_range_m * 100.0)
        out = []
        for k, in_octant in enumerate(self._octants):
            readings = distances_m[in_octant]
            known = readings[~np.isnan(readings)]
            if known.size == 0:
                continue  # all unknown: no message rather than a made-up reading
            nearest = float(known.min())
            cm = max_cm + 1 if math.isinf(nearest) else max(min_cm, round(nearest * 100.0))
            out.append(mavlink.MAVLink_distance_sensor_message(
                time_boot_ms(t_us), min_cm, max_cm, min(cm, 0xFFFF),
                mavlink.MAV_DISTANCE_SENSOR_LASER, k, k, 0, _FOV_RAD, _FOV_RAD,
                [0.0, 0.0, 0.0, 0.0], 0,
            ))
        return out
