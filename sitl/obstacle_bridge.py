"""A range-sensor emulator for a real autopilot: the world's cylinders as OBSTACLE_DISTANCE.

A real ArduCopter or PX4 SITL has no obstacles of its own. This bridge stands in for a lidar
wired to the flight controller: it talks to one of the autopilot's MAVLink links (an ArduPilot
serial port, a PX4 MAVLink instance), reads the vehicle's pose from it, ray-casts the world
file's cylinders with the SITL's own range sensor (:class:`sitl.sensors.obstacle.ObstacleSensor`,
the one ray-cast of the project) and sends OBSTACLE_DISTANCE back into that link. The autopilot
routes it on to its other links, so the service receives it as it would a real sensor's.

The world is placed from the autopilot's HOME_POSITION (asked for with
MAV_CMD_REQUEST_MESSAGE): its cylinders stand at their ENU offsets from that home, whatever home
the world file names. No scan goes out before it is known.

Pose, best first:

- ArduPilot's ``SIMSTATE`` (the simulator's truth: latitude, longitude, yaw), placed in the
  world's ENU frame from the world's home;
- otherwise ``GLOBAL_POSITION_INT`` + ``ATTITUDE`` (the autopilot's estimate), also geodetic,
  so a local frame whose origin is not at home (PX4 after boot) does not shift the obstacles.

Scans go out every ``1 / sensor.rate_hz`` of the autopilot's clock (ATTITUDE.time_boot_ms), so
a sped-up autopilot gets them at its own rate. Messages come from system 1, component
MAV_COMP_ID_PERIPHERAL (158): a component of the vehicle, which the service accepts sensor data
from.

The bridge also keeps the least centre distance to each cylinder and writes it, with the pose
source, to ``--truth FILE`` (JSON, rewritten atomically every second and at exit): the
real-autopilot tests score clearance from it.

Run: ``python -m sitl.obstacle_bridge --world W.yaml --connect udpin:127.0.0.1:PORT``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError, ExitCode
from geoavoid_mav.frames import enu_from_ned, local_ned_from_geodetic, psi_enu_from_yaw_ned
from sitl.sensors.obstacle import ObstacleSensor
from sitl.world import SimWorld, load_sim_world

LOG = logging.getLogger("sitl.obstacle_bridge")

BRIDGE_COMPONENT_ID = mavlink.MAV_COMP_ID_PERIPHERAL
#: Pose messages asked for, and at what rate (Hz of the autopilot's clock).
POSE_RATE_HZ = 25.0
REQUEST_PERIOD_S = 2.0  # wall seconds between requests until the pose arrives
TRUTH_PERIOD_S = 1.0  # wall seconds between rewrites of the truth file
#: SIMSTATE newer than this (wall) wins over the estimate.
SIMSTATE_FRESH_S = 0.5


@dataclass(frozen=True)
class Pose:
    """The vehicle's pose in the world's ENU frame (the fields NavState asks for)."""

    x_m: float
    y_m: float
    z_m: float
    psi_rad: float
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    vz_mps: float = 0.0
    phi_rad: float = 0.0
    theta_rad: float = 0.0
    phi_dot_rad_s: float = 0.0
    theta_dot_rad_s: float = 0.0
    psi_dot_rad_s: float = 0.0


def pose_from_geodetic(
    world: SimWorld, lat_deg: float, lon_deg: float, alt_m: float, yaw_ned_rad: float
) -> Pose:
    """A geodetic position and NED yaw as a world-frame ENU pose."""
    n, e, d = local_ned_from_geodetic(
        lat_deg, lon_deg, alt_m, world.home_lat_deg, world.home_lon_deg, world.home_alt_m
    )
    x, y, z = enu_from_ned(float(n), float(e), float(d))
    return Pose(x_m=x, y_m=y, z_m=z, psi_rad=float(psi_enu_from_yaw_ned(yaw_ned_rad)))


class Clearance:
    """The least centre distance to each cylinder seen so far, and where it was."""

    def __init__(self, world: SimWorld) -> None:
        self._world = world
        self.least_m = {ob.id: math.inf for ob in world.obstacles}
        self.poses = 0

    def update(self, pose: Pose, t_s: float) -> None:
        self.poses += 1
        for ob in self._world.obstacles:
            ox, oy = ob.position_at(t_s)
            d = math.hypot(pose.x_m - ox, pose.y_m - oy)
            self.least_m[ob.id] = min(self.least_m[ob.id], d)


class Bridge:
    """One autopilot link: pose in, OBSTACLE_DISTANCE out (module docstring)."""

    def __init__(self, world: SimWorld, connection: mavutil.mavfile, truth: Path | None) -> None:
        self.world = world
        self.conn = connection
        self.truth_path = truth
        self.sensor = ObstacleSensor(world, np.random.default_rng(world.seed))
        self.clearance = Clearance(world)
        self.scans = 0
        self.source = "none"
        self._period_ms = 1000.0 / world.sensor.rate_hz
        self._next_scan_ms = -math.inf
        self._boot_ms = -1
        self._simstate: Pose | None = None
        self._simstate_wall_s = -math.inf
        self._global: mavlink.MAVLink_message | None = None
        self._requested_wall_s = -math.inf
        self._truth_wall_s = -math.inf
        self.stop = False
        self.home_known = False

    def _request_pose(self, now_s: float) -> None:
        if now_s - self._requested_wall_s < REQUEST_PERIOD_S:
            return
        self._requested_wall_s = now_s
        interval_us = 1e6 / POSE_RATE_HZ
        for msg_id in (
            mavlink.MAVLINK_MSG_ID_ATTITUDE,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
            mavlink.MAVLINK_MSG_ID_SIMSTATE,
        ):
            self.conn.mav.command_long_send(
                1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us, 0, 0, 0, 0, 0
            )
        if not self.home_known:
            self.conn.mav.command_long_send(
                1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip

    def on_message(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        kind = msg.get_type()
        if msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
            return
        if kind == "HOME_POSITION":
            # The world's cylinders stand where the world file says, from the autopilot's home
            # (PX4 SIH boots at its own default home, not the world's).
            self.world = replace(
                self.world, home_lat_deg=msg.latitude / 1e7, home_lon_deg=msg.longitude / 1e7,
                home_alt_m=msg.altitude / 1000.0,
            )  # fmt: skip
            if not self.home_known:
                LOG.info("home from the autopilot: %.7f %.7f", msg.latitude / 1e7,
                         msg.longitude / 1e7)
            self.home_known = True
        elif kind == "SIMSTATE":
            self._simstate = pose_from_geodetic(
                self.world, msg.lat / 1e7, msg.lng / 1e7, self.world.home_alt_m, float(msg.yaw)
            )
            self._simstate_wall_s = now_s
        elif kind == "GLOBAL_POSITION_INT":
            self._global = msg
        elif kind == "ATTITUDE":
            self._on_clock(msg, now_s)

    def _pose(self, attitude: mavlink.MAVLink_message, now_s: float) -> Pose | None:
        if self._simstate is not None and now_s - self._simstate_wall_s < SIMSTATE_FRESH_S:
            self.source = "SIMSTATE"
            return self._simstate
        g = self._global
        if g is None:
            return None
        self.source = "GLOBAL_POSITION_INT"
        return pose_from_geodetic(
            self.world, g.lat / 1e7, g.lon / 1e7, g.alt / 1000.0, float(attitude.yaw)
        )

    def _on_clock(self, attitude: mavlink.MAVLink_message, now_s: float) -> None:
        t_ms = int(attitude.time_boot_ms)
        if t_ms + 2000 < self._boot_ms:
            self._next_scan_ms = -math.inf  # the autopilot rebooted
        self._boot_ms = t_ms
        pose = self._pose(attitude, now_s)
        if pose is None or not self.home_known:
            return  # no scan until the world can be placed: unknown is not free
        self.clearance.update(pose, t_ms / 1000.0)
        if t_ms < self._next_scan_ms:
            return
        self._next_scan_ms = max(self._next_scan_ms + self._period_ms, t_ms)
        if self._next_scan_ms <= t_ms:
            self._next_scan_ms = t_ms + self._period_ms
        t_s = t_ms / 1000.0
        where = [ob.position_at(t_s) for ob in self.world.obstacles]
        for out in self.sensor.messages(t_ms * 1000, pose, where):
            self.conn.mav.send(out)
        self.scans += 1

    def write_truth(self, now_s: float, *, force: bool = False) -> None:
        if self.truth_path is None or (not force and now_s - self._truth_wall_s < TRUTH_PERIOD_S):
            return
        self._truth_wall_s = now_s
        least = {k: (None if math.isinf(v) else round(v, 4))
                 for k, v in self.clearance.least_m.items()}
        body = {"source": self.source, "scans": self.scans, "poses": self.clearance.poses,
                "least_centre_distance_m": least}
        tmp = self.truth_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(body, indent=1))
        os.replace(tmp, self.truth_path)

    def run(self, heartbeat_timeout_s: float) -> int:
        started = time.monotonic()
        heard = False
        while not self.stop:
            now = time.monotonic()
            if not heard and now - started > heartbeat_timeout_s:
                LOG.error("no autopilot heartbeat within %.0f s", heartbeat_timeout_s)
                return int(ExitCode.NO_LINK)
            if heard and (self.clearance.poses == 0 or not self.home_known):
                self._request_pose(now)
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is not None and msg.get_type() != "BAD_DATA":
                if not heard and msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    heard = True
                    LOG.info("autopilot heard; asking for its pose")
                self.on_message(msg, time.monotonic())
            self.write_truth(time.monotonic())
        self.write_truth(time.monotonic(), force=True)
        return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sitl.obstacle_bridge", description=__doc__
                                     .split("\n\n")[0])
    parser.add_argument("--world", required=True, type=Path, help="world YAML (cylinders, sensor)")
    parser.add_argument("--connect", required=True, metavar="URL",
                        help="the autopilot link, e.g. udpin:127.0.0.1:14560")
    parser.add_argument("--truth", type=Path, help="JSON file for the least centre distances")
    parser.add_argument("--heartbeat-timeout", type=float, default=60.0, metavar="S")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="obstacle_bridge: %(message)s")
    try:
        world = load_sim_world(args.world)
    except ConfigError as error:
        print(f"obstacle_bridge: {error}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    conn = mavutil.mavlink_connection(
        args.connect, source_system=1, source_component=BRIDGE_COMPONENT_ID, dialect="ardupilotmega"
    )
    bridge = Bridge(world, conn, args.truth)

    def _stop(_signum: int, _frame: object) -> None:
        bridge.stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    return bridge.run(args.heartbeat_timeout)


if __name__ == "__main__":
    sys.exit(main())
