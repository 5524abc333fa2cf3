"""MAVSDK-Python (its own C++ core, not our code) flies ``geoavoid sitl`` in both personalities.

One SITL per personality for the module (a real subprocess on UDP loopback, ``--speedup 3``:
MAVSDK's timeouts run on the wall clock, and the SITL answers every command at once). The
steps run in order on that vehicle, each judged by the motion MAVSDK's telemetry shows
(distance moved, heading reached, altitude), not only by a success code. Waits poll with
generous wall-clock deadlines, so a loaded machine is slow, not wrong.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw  # noqa: E402
from mavsdk.plugins.offboard import (  # noqa: E402
    Offboard,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

from tests.tools.net import free_udp_port  # noqa: E402
from tests.tools.processes import Process, geoavoid  # noqa: E402

pytestmark = [pytest.mark.flight, pytest.mark.slow]

WAIT_S = 60.0  # wall-clock deadline of one step (the SITL at 3x: 180 simulated seconds)
SPEEDUP = "3"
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


@pytest.fixture(scope="module", params=["ardupilot", "px4"])
def vehicle(request: pytest.FixtureRequest) -> Iterator[Vehicle]:
    port = free_udp_port()
    sitl = geoavoid("sitl", "--autopilot", request.param, "--speedup", SPEEDUP,
                    "--out", f"udpout:127.0.0.1:{port}")
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0  # SUCCESS
        system = sdk.first_autopilot(30.0)
        assert system is not None, "MAVSDK discovered no autopilot"
        v = Vehicle(request.param, sitl, sdk, Telemetry(system), Action(system),
                    Offboard(system), MissionRaw(system), Param(system))
        wait_healthy(v)
        yield v
    finally:
        sdk.destroy()
        sitl.stop()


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


def test_discovery_and_telemetry(vehicle: Vehicle) -> None:
    t = vehicle.telemetry
    assert_autopilot_type(vehicle)
    home = t.home()
    assert (home.latitude_deg, home.longitude_deg) == pytest.approx((47.397742, 8.545594),
                                                                    abs=1e-6)
    assert home.absolute_altitude_m == pytest.approx(488.0, abs=0.01)
    assert t.position().relative_altitude_m == pytest.approx(0.0, abs=0.05)
    assert t.landed_state() == LandedState.ON_GROUND
    assert not t.armed()
    assert t.gps_info().num_satellites >= 10
    assert t.health().is_armable  # SYS_STATUS says the pre-arm checks pass


def test_params_read_and_write(vehicle: Vehicle) -> None:
    p = vehicle.param
    if vehicle.autopilot == "ardupilot":
        assert p.get_param_float("GUID_TIMEOUT") == pytest.approx(3.0)
        p.set_param_int("RTL_ALT", 800)  # cm; a low return keeps the RTL step short
        assert p.get_param_int("RTL_ALT") == 800
    else:
        assert p.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
        p.set_param_float("RTL_RETURN_ALT", 8.0)
        assert p.get_param_float("RTL_RETURN_ALT") == pytest.approx(8.0)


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


def test_mission_raw_upload_and_download(vehicle: Vehicle) -> None:
    assert_mission_read_back(vehicle)


def test_takeoff_and_land(vehicle: Vehicle) -> None:
    t, a = vehicle.telemetry, vehicle.action
    a.set_takeoff_altitude(4.0)
    a.arm()
    vehicle.wait("armed", t.armed)
    a.takeoff()
    vehicle.wait("at 4 m", lambda: t.position().relative_altitude_m > 3.8)
    vehicle.wait("steady", lambda: abs(t.velocity_ned().down_m_s) < 0.1)
    assert t.position().relative_altitude_m == pytest.approx(4.0, abs=0.3)
    assert t.in_air()
    a.land()
    vehicle.wait("landed and disarmed", lambda: not t.armed())
    n, e, d = vehicle.ned()
    assert math.hypot(n, e) < 0.3  # straight down
    assert d == pytest.approx(0.0, abs=0.1)
    vehicle.wait("ON_GROUND (EXTENDED_SYS_STATE)",
                 lambda: t.landed_state() == LandedState.ON_GROUND, timeout_s=5.0)


def test_offboard_velocity_position_and_rtl(vehicle: Vehicle, record_property) -> None:
    t, a, o = vehicle.telemetry, vehicle.action, vehicle.offboard
    into_an_arming_mode(vehicle)
    a.set_takeoff_altitude(5.0)
    a.arm()
    a.takeoff()
    vehicle.wait("at 5 m", lambda: t.position().relative_altitude_m > 4.8)
    o.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    o.start()  # the setpoint stream runs first; PX4 enters OFFBOARD only with it
    vehicle.wait("in OFFBOARD", lambda: t.flight_mode() == FlightMode.OFFBOARD)

    # velocity NED + yaw angle (type_mask 0x09C7): 2 m/s north facing east
    n0, e0, d0 = vehicle.ned()
    o.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 90.0))
    vehicle.wait("10 m north", lambda: vehicle.ned()[0] - n0 > 10.0)
    vehicle.wait("facing east", lambda: abs(angle_diff_deg(vehicle.heading_deg(), 90.0)) < 3.0)
    n, e, d = vehicle.ned()
    assert abs(e - e0) < 0.5  # straight north
    assert d == pytest.approx(d0, abs=0.3)  # altitude held at vz = 0
    assert t.velocity_ned().north_m_s == pytest.approx(2.0, abs=0.15)
    record_property("velocity_ned", {"north_m": n - n0, "east_drift_m": e - e0,
                                     "down_change_m": d - d0, "heading_deg": vehicle.heading_deg(),
                                     "v_north_mps": t.velocity_ned().north_m_s})

    # velocity body + yaw speed (BODY_NED, 0x05C7): 2 m/s forward turning 30 deg/s
    h0 = vehicle.heading_deg()
    n0, e0, _ = vehicle.ned()
    o.set_velocity_body(VelocityBodyYawspeed(2.0, 0.0, 0.0, 30.0))
    vehicle.wait("turned 90 deg", lambda: angle_diff_deg(vehicle.heading_deg(), h0) > 90.0)
    rate = math.degrees(t.attitude_angular_velocity_body().yaw_rad_s)
    assert rate == pytest.approx(30.0, abs=3.0)
    n, e, d = vehicle.ned()
    assert math.hypot(n - n0, e - e0) > 4.0  # 3 s of a 2 m/s arc
    assert d == pytest.approx(d0, abs=0.3)
    record_property("velocity_body", {"yaw_rate_deg_s": rate, "moved_m": math.hypot(n - n0, e - e0),
                                      "down_change_m": d - d0})

    # position NED + yaw (0x09F8): back over home at 6 m, facing north
    o.set_position_ned(PositionNedYaw(0.0, 0.0, -6.0, 0.0))
    vehicle.wait("over home", lambda: math.dist(vehicle.ned(), (0.0, 0.0, -6.0)) < 0.3)
    vehicle.wait("facing north", lambda: abs(angle_diff_deg(vehicle.heading_deg(), 0.0)) < 3.0)
    o.set_position_ned(PositionNedYaw(8.0, -6.0, -6.0, 0.0))
    vehicle.wait("at 8 N 6 W", lambda: math.dist(vehicle.ned(), (8.0, -6.0, -6.0)) < 0.3)
    record_property("position_ned_error_m", math.dist(vehicle.ned(), (8.0, -6.0, -6.0)))
    o.stop()
    vehicle.wait("out of OFFBOARD", lambda: t.flight_mode() != FlightMode.OFFBOARD)

    # RTL: up to the 8 m return altitude, home, down, disarmed
    a.return_to_launch()
    vehicle.wait("in RTL", lambda: t.flight_mode() == FlightMode.RETURN_TO_LAUNCH)
    vehicle.wait("at the return altitude", lambda: vehicle.ned()[2] < -7.7)
    vehicle.wait("home and disarmed", lambda: not t.armed())
    n, e, d = vehicle.ned()
    assert math.hypot(n, e) < 0.5
    assert d == pytest.approx(0.0, abs=0.1)
    record_property("rtl_landed_from_home_m", math.hypot(n, e))


def test_mission_flown_in_auto(vehicle: Vehicle, record_property) -> None:
    t, a = vehicle.telemetry, vehicle.action
    vehicle.mission.upload_mission(mission_items(vehicle))
    into_an_arming_mode(vehicle)
    a.arm()
    vehicle.mission.start_mission()  # ArduPilot: AUTO + MISSION_START; PX4: AUTO.MISSION
    vehicle.wait("in AUTO / MISSION", lambda: t.flight_mode() == FlightMode.MISSION)
    top = [0.0]
    north = [0.0]

    def landed() -> bool:
        top[0] = max(top[0], t.position().relative_altitude_m)
        north[0] = max(north[0], vehicle.ned()[0])
        return not t.armed()

    vehicle.wait("flown and landed", landed, timeout_s=120.0)
    assert top[0] == pytest.approx(5.0, abs=0.4)
    assert north[0] == pytest.approx(12.0, abs=1.0)
    n, e, d = vehicle.ned()
    assert (n, e) == pytest.approx((12.0, 6.0), abs=0.6)  # NAV_LAND's point
    assert d == pytest.approx(0.0, abs=0.1)
    record_property("mission", {"top_m": top[0], "north_max_m": north[0],
                                "landed_at_ned_m": (n, e)})
    progress = vehicle.mission.mission_progress()
    assert progress.current == progress.total - 1  # the last item (NAV_LAND) current

