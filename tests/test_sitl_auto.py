"""AUTO / MISSION and RTL in-process: the uploaded mission flown item by item in both
personalities (real mission server, vehicle and MAVLink bytes), judged by where the vehicle
went, the MISSION_ITEM_REACHED sequence and the end state."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav import frames
from geoavoid_mav.mavlink.mission_items import MissionItem
from geoavoid_mav.mavlink.modes import FlightMode
from sitl.autopilot.clock import SimClock
from sitl.autopilot.core import Autopilot
from sitl.autopilot.mission_server import MissionServer
from sitl.autopilot.param_server import ParamServer
from sitl.autopilot.personality import PERSONALITIES, Phase
from sitl.sensors.obstacle import ObstacleSensor
from sitl.vehicle import SimVehicle
from sitl.world import SimWorld
from tests.tools.sitl_core import VEHICLE, Wire

pytestmark = [pytest.mark.unit]
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
C = mavlink


class AutoRig:
    def __init__(self, autopilot: str) -> None:
        self.world = SimWorld()
        personality = PERSONALITIES[autopilot]()
        self.params = ParamServer(bytewise_encoding=personality.bytewise_param_encoding)
        self.mission = MissionServer(home_item=personality.mission_home_item)
        w = self.world
        self.mission.set_home(round(w.home_lat_deg * 1e7), round(w.home_lon_deg * 1e7),
                              w.home_alt_m)
        self.vehicle = SimVehicle(VEHICLE, (w.start_x_m, w.start_y_m), w.start_psi_rad)
        self.wire = Wire()
        self.ap = Autopilot(personality, self.vehicle, w, SimClock.at_rate(200), self.wire,
                            params=self.params, handlers=(self.params, self.mission),
                            mission=self.mission,
                            range_sensor=ObstacleSensor(w, np.random.default_rng(0)))
        self.ap.start()
        self.home_item = personality.mission_home_item
        self.reached: list[int] = []

    def command(self, command: int, *params: float) -> int:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.ap.handle(self.wire.uplink(mavlink.MAVLink_command_long_message(
            1, 1, command, 0, *p)), 0)
        [ack] = self.wire.take("COMMAND_ACK")
        return int(ack.result)

    def item(self, seq: int, command: int, north: float = 0.0, east: float = 0.0,
             alt: float = 0.0, p1: float = 0.0, p2: float = 0.0) -> MissionItem:
        w = self.world
        lat, lon, _ = frames.geodetic_from_local_ned(north, east, 0.0, w.home_lat_deg,
                                                      w.home_lon_deg, w.home_alt_m)
        xy = (round(lat * 1e7), round(lon * 1e7)) if (north or east) else (0, 0)
        return MissionItem(seq, REL, command, p1, p2, 0.0, 0.0, *xy, alt)

    def load(self, rows: list[tuple]) -> None:
        items = [self.item(0, C.MAV_CMD_NAV_WAYPOINT)] if self.home_item else []
        first = len(items)
        items += [self.item(first + i, *row) for i, row in enumerate(rows)]
        self.mission._commit(tuple(items))  # the protocol itself is tested in test_sitl_mission

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds * 200)):
            self.ap.step()
        # keep only what the tests read (the list would grow, and each take scans it all)
        self.reached += [int(m.seq) for m in self.wire.received
                         if m.get_type() == "MISSION_ITEM_REACHED"]
        self.wire.received.clear()

    def run_until(self, done, max_s: float) -> float:
        """Step until ``done()`` (judged on the simulated clock); the time it took."""
        t0 = self.ap.t_s
        while not done():
            assert self.ap.t_s - t0 < max_s, f"not done in {max_s} s at {self.ned()}"
            self.run(0.05)
        return self.ap.t_s - t0

    def ned(self) -> tuple[float, float, float]:
        s = self.vehicle.state
        return frames.ned_from_enu(s.x_m, s.y_m, s.z_m)


def start(rig: AutoRig, autopilot: str) -> None:
    if autopilot == "ardupilot":  # GUIDED, arm, AUTO, MISSION_START (no RC throttle)
        assert rig.command(C.MAV_CMD_DO_SET_MODE, 1, 4) == 0
        assert rig.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert rig.command(C.MAV_CMD_MISSION_START) == 0
    else:  # MISSION, arm: PX4 takes off at once
        assert rig.command(C.MAV_CMD_DO_SET_MODE, 1, 4, 4) == 0
        assert rig.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_mission_flies_to_its_end_and_lands(autopilot: str) -> None:
    rig = AutoRig(autopilot)
    assert rig.command(C.MAV_CMD_DO_SET_MODE, 1, 3 if autopilot == "ardupilot" else 4, 4) == (
        C.MAV_RESULT_DENIED)  # no mission yet
    rig.load([
        (C.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 5.0),
        (C.MAV_CMD_DO_CHANGE_SPEED, 0.0, 0.0, 0.0, 1.0, 3.0),
        (C.MAV_CMD_NAV_WAYPOINT, 15.0, 0.0, 5.0, 2.0),  # hold 2 s
        (C.MAV_CMD_NAV_LOITER_TIME, 15.0, 10.0, 6.0, 3.0),
        (C.MAV_CMD_NAV_LAND, 5.0, 10.0),
    ])
    first = 1 if rig.home_item else 0
    start(rig, autopilot)
    rig.run_until(lambda: rig.reached == [first], 10.0)  # the take-off
    assert rig.ned()[2] == pytest.approx(-5.0, abs=0.3)
    leg_s = rig.run_until(lambda: len(rig.reached) == 2, 20.0)
    assert rig.reached == [first, first + 2]  # no REACHED for DO_CHANGE_SPEED
    n, e, _ = rig.ned()
    assert (n, e) == pytest.approx((15.0, 0.0), abs=0.5)  # held there 2 s: well inside 2 m
    assert leg_s > 13.0 / 3.0 + 2.0  # to 2 m off at the 3 m/s of DO_CHANGE_SPEED, the hold
    loiter_s = rig.run_until(lambda: len(rig.reached) == 3, 20.0)
    assert loiter_s > 8.0 / 3.0 + 3.0  # 10 m east (to 2 m off), then NAV_LOITER_TIME 3 s
    assert rig.ned()[2] == pytest.approx(-6.0, abs=0.3)
    rig.run_until(lambda: not rig.ap.armed, 30.0)
    assert not rig.ap.armed  # landed and disarmed at the NAV_LAND point
    assert rig.ned()[:2] == pytest.approx((5.0, 10.0), abs=0.5)
    assert rig.ap.phase is Phase.ON_GROUND


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_do_jump_repeats_and_the_end_holds_or_loiters(autopilot: str) -> None:
    rig = AutoRig(autopilot)
    first = 1 if rig.home_item else 0
    rig.load([
        (C.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 4.0),
        (C.MAV_CMD_NAV_WAYPOINT, 6.0, 0.0, 4.0),
        (C.MAV_CMD_NAV_WAYPOINT, 0.0, 6.0, 4.0),
        (C.MAV_CMD_DO_JUMP, 0.0, 0.0, 0.0, first + 1, 1.0),  # once more round
    ])
    start(rig, autopilot)
    rig.run_until(lambda: len(rig.reached) == 5, 60.0)
    rig.run(4.0)
    assert rig.reached == [first, first + 1, first + 2, first + 1, first + 2]
    assert rig.ned()[:2] == pytest.approx((0.0, 6.0), abs=0.5)
    assert rig.ap.armed
    expected = FlightMode.MISSION if autopilot == "ardupilot" else FlightMode.HOLD
    assert rig.ap.mode is expected
    # DO_SET_MISSION_CURRENT restarts at an item: back to the first waypoint
    assert rig.command(C.MAV_CMD_DO_SET_MISSION_CURRENT, first + 1) == 0
    if autopilot == "px4":
        assert rig.command(C.MAV_CMD_MISSION_START) == 0
    rig.reached.clear()
    rig.run_until(lambda: rig.reached == [first + 1], 20.0)
    assert rig.ned()[:2] == pytest.approx((6.0, 0.0), abs=2.1)  # WPNAV_RADIUS / NAV_ACC_RAD


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_rtl_climbs_returns_and_lands(autopilot: str) -> None:
    rig = AutoRig(autopilot)
    param, value = ("RTL_ALT", 800.0) if autopilot == "ardupilot" else ("RTL_RETURN_ALT", 8.0)
    rig.params.set(param, value)
    rig.load([(C.MAV_CMD_NAV_TAKEOFF, 0.0, 0.0, 4.0),
              (C.MAV_CMD_NAV_WAYPOINT, 12.0, -6.0, 4.0),
              (C.MAV_CMD_NAV_RETURN_TO_LAUNCH,)])
    start(rig, autopilot)
    rig.run_until(lambda: len(rig.reached) == 2, 30.0)
    top = rig.run_until(lambda: rig.ned()[2] < -7.7, 10.0)  # climbs to the return altitude
    assert top < 5.0
    assert rig.ned()[:2] == pytest.approx((12.0, -6.0), abs=2.5)  # before it turns home
    rig.run_until(lambda: not rig.ap.armed, 60.0)
    assert rig.ned() == pytest.approx((0.0, 0.0, 0.0), abs=0.5)
    assert rig.ap.phase is Phase.ON_GROUND


def test_rtl_mode_from_a_guided_hover() -> None:
    rig = AutoRig("ardupilot")
    assert rig.command(C.MAV_CMD_DO_SET_MODE, 1, 4) == 0
    assert rig.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    rig.params.set("RTL_ALT", 500.0)  # cm
    assert rig.command(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 6.0) == 0
    rig.run_until(lambda: rig.ned()[2] < -5.5, 30.0)
    assert rig.command(C.MAV_CMD_NAV_RETURN_TO_LAUNCH) == 0
    assert rig.ap.mode is FlightMode.RTL
    rig.run_until(lambda: not rig.ap.armed, 30.0)  # above RTL_ALT: no climb, down
    assert rig.ned() == pytest.approx((0.0, 0.0, 0.0), abs=0.5)
