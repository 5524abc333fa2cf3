"""The MAVSDK-Python client steps shared by the tests that fly our SITL
(tests/test_clients_mavsdk.py) and the real autopilots (tests/test_clients_real.py) with the
same tolerances, and the COMMAND_ACK results the real autopilots give for a message they
cannot send. Import it after ``pytest.importorskip("mavsdk")``."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import mavsdk
import pytest
from mavsdk import Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
from mavsdk.plugins.offboard import (
    Offboard,
    VelocityNedYaw,
)
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import FlightMode, Telemetry

from tests.tools.processes import Process

WAIT_S = 60.0  # wall-clock deadline of one step (the SITL at 3x: 180 simulated seconds)
REL_ALT = 6  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MISSION_FRAME = 2  # MAV_FRAME_MISSION
M_PER_DEG_LAT = 111_200.0  # near 47.4 N (the check tolerances are far wider than its error)


@dataclass
class Vehicle:
    autopilot: str
    sitl: Process
    mavsdk: Mavsdk
    telemetry: Telemetry
    action: Action
    offboard: Offboard
    mission: MissionRaw
    param: Param

    def wait(self, what: str, done: Callable[[], bool], timeout_s: float = WAIT_S) -> float:
        """Poll ``done`` until true; the wall time it took. Fails naming ``what``."""
        t0 = time.monotonic()
        while not done():
            if time.monotonic() - t0 > timeout_s:
                raise AssertionError(f"{self.autopilot}: not {what} within {timeout_s} s; "
                                     f"at {self.ned()}, mode {self.telemetry.flight_mode()!r}")
            time.sleep(0.05)
        return time.monotonic() - t0

    def ned(self) -> tuple[float, float, float]:
        p = self.telemetry.position_velocity_ned().position
        return p.north_m, p.east_m, p.down_m

    def heading_deg(self) -> float:
        return self.telemetry.heading().heading_deg % 360.0


def into_an_arming_mode(v: Vehicle) -> None:
    """Leave LAND / RTL for a mode that allows arming, as a MAVSDK user does.

    MAVSDK's ``hold()`` is AUTO.LOITER on PX4 (arming allowed) but BRAKE on ArduCopter, whose
    ModeBrake::allows_arming is false; there MAVSDK's offboard start (GUIDED) is the way.
    """
    if v.autopilot == "px4":
        v.action.hold()
        v.wait("in AUTO.LOITER", lambda: v.telemetry.flight_mode() == FlightMode.HOLD)
        return
    v.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, v.heading_deg()))
    v.offboard.start()
    v.wait("in GUIDED", lambda: v.telemetry.flight_mode() == FlightMode.OFFBOARD)


def angle_diff_deg(a: float, b: float) -> float:
    return (a - b + 180.0) % 360.0 - 180.0


def wait_healthy(v: Vehicle) -> None:
    """Home and global position known (MAVSDK's health), as a user waits before flying."""
    v.wait("healthy", lambda: v.telemetry.health().is_home_position_ok
           and v.telemetry.health().is_global_position_ok)


def assert_autopilot_type(v: Vehicle) -> None:
    """MAVSDK took the vehicle for the autopilot it stands for (from HEARTBEAT.autopilot)."""
    system = v.mavsdk.get_systems()[0]
    expected = mavsdk.Autopilot.ARDUPILOT if v.autopilot == "ardupilot" else (
        mavsdk.Autopilot.PX4)
    assert system.autopilot_type() == expected


def mission_items(vehicle: Vehicle) -> list[MissionItem]:
    """Take-off to 5 m, 12 m north at 3 m/s (DO_CHANGE_SPEED), 6 m east, land there."""
    home = vehicle.telemetry.home()
    lat0, lon0 = home.latitude_deg, home.longitude_deg
    m_per_deg_lon = M_PER_DEG_LAT * math.cos(math.radians(lat0))
    north = round((lat0 + 12.0 / M_PER_DEG_LAT) * 1e7)
    east = round((lon0 + 6.0 / m_per_deg_lon) * 1e7)
    here = (round(lat0 * 1e7), round(lon0 * 1e7))
    rows: list[tuple[int, int, float, float, int, int, float]] = [
        (REL_ALT, 22, 0.0, 0.0, *here, 5.0),  # NAV_TAKEOFF here
        # DO_CHANGE_SPEED ground speed 3 m/s: a command without a position goes in
        # MAV_FRAME_MISSION (PX4 refuses it in a global frame: UNSUPPORTED)
        (MISSION_FRAME, 178, 1.0, 3.0, 0, 0, 0.0),
        (REL_ALT, 16, 1.0, 0.0, north, here[1], 5.0),  # NAV_WAYPOINT, hold 1 s
        (REL_ALT, 16, 0.0, 0.0, north, east, 5.0),
        (REL_ALT, 21, 0.0, 0.0, north, east, 0.0),  # NAV_LAND
    ]
    items = []  # MAVSDK wants exactly one current item: seq 0
    if vehicle.autopilot == "ardupilot":  # seq 0 is home on ArduPilot
        items.append(MissionItem(0, 0, 16, 1, 1, 0, 0, 0, 0, *here,
                                 vehicle.telemetry.home().absolute_altitude_m, 0))
    for frame, command, p1, p2, x, y, z in rows:
        items.append(MissionItem(len(items), frame, command, int(not items), 1, p1, p2, 0.0,
                                 0.0, x, y, z, 0))
    return items


def read_back_frame(autopilot: str, item: MissionItem) -> int:
    """The frame an autopilot sends back for ``item``: PX4 echoes it; ArduCopter keeps only a
    relative-altitude flag (GLOBAL_RELATIVE_ALT_INT 6 reads back as GLOBAL_RELATIVE_ALT 3) and
    gives a command without a location MAV_FRAME_GLOBAL (0), as the real 4.6.2 does."""
    if autopilot != "ardupilot":
        return item.frame
    if item.command == 178:  # DO_CHANGE_SPEED: no location
        return 0
    return {5: 0, 6: 3, 11: 10}.get(item.frame, item.frame)


def assert_mission_read_back(vehicle: Vehicle) -> None:
    """Upload the mission, download it: the items the autopilot stores come back."""
    items = mission_items(vehicle)
    vehicle.mission.upload_mission(items)
    down = vehicle.mission.download_mission()
    assert len(down) == len(items)
    first = 1 if vehicle.autopilot == "ardupilot" else 0  # ArduPilot's seq 0 reads back home
    for sent, got in zip(items[first:], down[first:], strict=True):
        assert (got.seq, got.frame, got.command, got.x, got.y) == (
            sent.seq, read_back_frame(vehicle.autopilot, sent), sent.command, sent.x, sent.y)
        assert (got.param1, got.param2, got.z) == pytest.approx((sent.param1, sent.param2,
                                                                  sent.z))


