"""MAVSDK-Python (its own C++ core, not our code) flies ``geoavoid sitl`` in both personalities.

One SITL per personality for the module (a real subprocess on UDP loopback, ``--speedup 3``:
MAVSDK's timeouts run on the wall clock, and the SITL answers every command at once). The
steps run in order on that vehicle, each judged by the motion MAVSDK's telemetry shows
(distance moved, heading reached, altitude), not only by a success code. Waits poll with
generous wall-clock deadlines, so a loaded machine is slow, not wrong.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.mission_raw import MissionRaw  # noqa: E402
from mavsdk.plugins.offboard import (  # noqa: E402
    Offboard,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

from tests.tools.mavsdk_client import (  # noqa: E402
    Vehicle,
    angle_diff_deg,
    assert_autopilot_type,
    assert_mission_read_back,
    into_an_arming_mode,
    mission_items,
    wait_healthy,
)
from tests.tools.net import free_udp_port  # noqa: E402
from tests.tools.processes import geoavoid  # noqa: E402

pytestmark = [pytest.mark.flight, pytest.mark.slow]

SPEEDUP = "3"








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

