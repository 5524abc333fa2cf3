"""SITL sensor messages: navigation from the true state, OBSTACLE_DISTANCE from the ray-cast.

In-process tests pack every message with pymavlink and parse the bytes back; the last test
flies the SITL subprocess over UDP and yaws it in front of a cylinder.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav import frames
from geoavoid_mav.mavlink.messages import new_encoder
from sitl.dynamics.state import VehicleState
from sitl.sensors import nav
from sitl.sensors.obstacle import ObstacleSensor
from sitl.world import Cylinder, RangeSensorSpec, SimWorld
from tests.tools.ground_client import running_sitl, takeoff

WORLD = SimWorld(obstacles=(Cylinder("C1", 3.0, 0.0, 0.5),))


def wire(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    """Through real MAVLink 2 bytes and back."""
    parsed = new_encoder(255, 0).parse_buffer(msg.pack(new_encoder(1, 1)))
    assert parsed is not None
    assert len(parsed) == 1
    return parsed[0]


def state(x: float = 0.0, y: float = 0.0, z: float = 0.0, psi: float = 0.0,
          v: tuple[float, float, float] = (0.0, 0.0, 0.0),
          angles: tuple[float, float] = (0.0, 0.0), psi_dot: float = 0.0) -> VehicleState:
    return VehicleState(x, y, z, *v, angles[0], angles[1], psi, 0.0, 0.0, psi_dot,
                        (0.0, 0.0, 0.0, 0.0))


def test_local_position_and_attitude_are_ned_on_the_wire() -> None:
    s = state(x=2.0, y=7.0, z=5.0, psi=math.radians(30.0), v=(1.0, -0.5, 0.25),
              angles=(0.1, 0.2), psi_dot=0.3)
    lpn = wire(nav.local_position_ned(1_234_567, s))
    assert lpn.time_boot_ms == 1234
    assert (lpn.x, lpn.y, lpn.z) == pytest.approx((7.0, 2.0, -5.0))
    assert (lpn.vx, lpn.vy, lpn.vz) == pytest.approx((-0.5, 1.0, -0.25))
    att = wire(nav.attitude(1_234_567, s))
    assert att.yaw == pytest.approx(math.radians(60.0), abs=1e-6)  # 30 deg CCW of east
    assert att.roll == pytest.approx(0.1)
    assert att.pitch == pytest.approx(-0.2)  # paper theta nose-down -> MAVLink nose-up
    assert att.yawspeed == pytest.approx(-0.3)  # CCW -> clockwise-positive


def test_global_position_from_home() -> None:
    s = state(x=0.0, y=100.0, z=10.0, v=(0.0, 2.0, 0.0), psi=math.pi / 2)
    gpi = wire(nav.global_position_int(5_000_000, WORLD, s))
    lat, lon, alt = frames.geodetic_from_local_ned(100.0, 0.0, -10.0, WORLD.home_lat_deg,
                                                   WORLD.home_lon_deg, WORLD.home_alt_m)
    assert gpi.lat == round(lat * 1e7)
    assert gpi.lat - round(WORLD.home_lat_deg * 1e7) == pytest.approx(8993, abs=3)  # ~100 m
    assert gpi.lon == round(lon * 1e7)
    assert gpi.alt == round(alt * 1000)
    assert gpi.relative_alt == 10_000
    assert gpi.vx == 200  # cm/s north
    assert gpi.hdg == 0  # facing north
    raw = wire(nav.gps_raw_int(5_000_000, WORLD, s))
    assert raw.fix_type >= mavlink.GPS_FIX_TYPE_3D_FIX
    assert raw.time_usec == 5_000_000
    assert raw.cog == 0
    assert raw.vel == 200


def test_obstacle_distance_sectors_in_body_frame() -> None:
    sensor = ObstacleSensor(WORLD, np.random.default_rng(0))
    # facing east: the cylinder (3 m east, radius 0.5) is dead ahead, 2.5 m to its surface
    [od] = [wire(m) for m in sensor.messages(2_000_000, state(psi=0.0), [(3.0, 0.0)])]
    assert od.get_type() == "OBSTACLE_DISTANCE"
    assert od.frame == mavlink.MAV_FRAME_BODY_FRD
    assert od.time_usec == 2_000_000
    assert (od.min_distance, od.max_distance) == (20, 500)
    assert od.increment_f == pytest.approx(5.0)
    assert od.angle_offset == pytest.approx(0.0)
    assert od.distances[0] == 250
    half_width_deg = math.degrees(math.asin(0.5 / 3.0))  # 9.6 deg
    for i, d in enumerate(od.distances):
        bearing = (i * 5.0 + 180.0) % 360.0 - 180.0
        if abs(bearing) > half_width_deg + 2.5:
            assert d == 501, (i, d)  # max_distance + 1: free
        else:
            assert 250 <= d <= 300, (i, d)
    # facing north: the same cylinder is 90 degrees to the right (clockwise from the nose)
    [od] = [wire(m) for m in sensor.messages(0, state(psi=math.pi / 2), [(3.0, 0.0)])]
    assert od.distances[18] == 250
    assert od.distances[0] == 501
    # facing west: behind
    [od] = [wire(m) for m in sensor.messages(0, state(psi=math.pi), [(3.0, 0.0)])]
    assert od.distances[36] == 250
    assert od.distances[0] == 501


def test_dropout_reads_unknown_and_distance_sensor_optional() -> None:
    world = SimWorld(obstacles=WORLD.obstacles,
                     sensor=RangeSensorSpec(dropout=1.0, distance_sensor=True))
    msgs = ObstacleSensor(world, np.random.default_rng(1)).messages(0, state(), [(3.0, 0.0)])
    od = wire(msgs[0])
    assert set(od.distances) == {0xFFFF}  # unknown, never free
    assert len(msgs) == 1  # no DISTANCE_SENSOR when every reading is unknown
    world = SimWorld(obstacles=WORLD.obstacles, sensor=RangeSensorSpec(distance_sensor=True))
    msgs = [wire(m) for m in
            ObstacleSensor(world, np.random.default_rng(1)).messages(0, state(), [(3.0, 0.0)])]
    sensors = {m.orientation: m for m in msgs if m.get_type() == "DISTANCE_SENSOR"}
    assert sorted(sensors) == list(range(8))
    assert sensors[0].current_distance == 250
    assert sensors[2].current_distance == 501  # right: nothing within range


def test_moving_obstacle_position_at() -> None:
    ob = Cylinder("M", 1.0, 2.0, 0.5, vx_mps=0.5, vy_mps=-1.0)
    assert ob.position_at(4.0) == pytest.approx((3.0, -2.0))


def test_cylinder_seen_before_and_after_the_vehicle_yaws(tmp_path: Path) -> None:
    world = tmp_path / "w.yaml"
    world.write_text(
        "home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}\n"
        "start: {x: 0.0, y: 0.0, yaw_deg: 0.0}\n"  # facing east
        "obstacles:\n  - {id: C1, x: 3.0, y: 0.0, radius_m: 0.5}\n"
        "sensor: {sectors: 72, max_range_m: 5.0, rate_hz: 10.0}\n"
    )

    def expected_sector(lpn: mavlink.MAVLink_message,
                        att: mavlink.MAVLink_message) -> tuple[int, float]:
        north, east = 0.0 - lpn.x, 3.0 - lpn.y
        bearing = frames.body_frd_from_bearing_ned(math.atan2(east, north), att.yaw)
        return round(math.degrees(bearing) / 5.0) % 72, math.hypot(north, east) - 0.5

    with running_sitl("--world", str(world)) as (client, _):
        od = client.wait("OBSTACLE_DISTANCE")
        assert od.get_srcComponent() == 1
        assert od.time_usec % 100_000 == 0  # 10 Hz of simulated time
        assert od.distances[0] == 250
        assert od.distances[54] == 501
        at_alt = takeoff(client, "ardupilot", alt_m=2.0)
        # yaw clockwise at 0.5 rad/s until facing south (NED yaw 180 deg)
        client.fly(lambda _m: abs(frames.wrap_pi(client.last["ATTITUDE"].yaw - math.pi)) < 0.05,
                   (0.0, 0.0, 0.0, 0.5), timeout_s=30.0)
        t_stop = client.fly(lambda _m: True).time_boot_ms
        client.fly(lambda m: m.time_boot_ms >= t_stop + 1500, (0.0, 0.0, 0.0, 0.0))
        od = client.wait("OBSTACLE_DISTANCE")
        lpn, att = client.last["LOCAL_POSITION_NED"], client.last["ATTITUDE"]
        sector, distance_m = expected_sector(lpn, att)
        assert abs(att.yaw) > math.radians(170)  # facing south now
        # the cylinder is now on the left (270 deg = sector 54); the client stops the yaw at
        # 0.05 rad and its zero yaw rate lands a few 20 ms periods later on a loaded machine
        # (10x real time), so the heading may overshoot into the next 5 deg sector
        assert abs(sector - 54) <= 1
        assert od.distances[sector] == pytest.approx(distance_m * 100.0, abs=3)
        assert od.distances[0] == 501
        assert abs(lpn.x - at_alt.x) < 0.3  # yawed in place
