"""The pieces that let the service fly real autopilots, without one: the velocity-shaping
allowance, the plain parameter read, and the obstacle bridge's pose and scan."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.param_check import CheckState, ParamCeilingCheck
from geoavoid_mav.mavlink.profiles import ArduPilotProfile, Px4Profile
from geoavoid_mav.service.params import (
    RESPONSE_LEAD_PER_TAU,
    RESPONSE_MARGIN_PER_LAG,
    ResponseAllowance,
)
from sitl.obstacle_bridge import Bridge, pose_from_geodetic
from sitl.world import Cylinder, RangeSensorSpec, SimWorld

pytestmark = [pytest.mark.unit]


def test_arducopter_shaping_time_constant_is_accel_over_jerk() -> None:
    response = ArduPilotProfile().response
    assert response is not None
    assert response.names == ("WPNAV_ACCEL", "PSC_JERK_XY")
    # ArduCopter 4.6.2 defaults: WPNAV_ACCEL 250 cm/s/s, PSC_JERK_XY 5 m/s/s/s -> 0.5 s.
    assert response.shaping_time_constant_s(250.0, 5.0) == pytest.approx(0.5)
    assert response.shaping_time_constant_s(500.0, 5.0) == pytest.approx(1.0)
    for accel, jerk in ((0.0, 5.0), (250.0, 0.0), (-1.0, 5.0), (math.nan, 5.0)):
        assert math.isnan(response.shaping_time_constant_s(accel, jerk))


def test_px4_response_time_constant_is_its_velocity_pd_loop() -> None:
    response = Px4Profile().response
    assert response is not None
    assert response.names == ("MPC_XY_VEL_P_ACC", "MPC_XY_VEL_D_ACC")
    # PX4 1.15.4 defaults: P 1.8 /s, D 0.2 -> (1 + 0.2) / 1.8 = 0.667 s.
    assert response.shaping_time_constant_s(1.8, 0.2) == pytest.approx(1.2 / 1.8)
    assert response.shaping_time_constant_s(3.6, 0.0) == pytest.approx(1.0 / 3.6)
    for gain_p, gain_d in ((0.0, 0.2), (-1.8, 0.2), (1.8, -0.1), (math.nan, 0.2), (1.8, math.inf)):
        assert math.isnan(response.shaping_time_constant_s(gain_p, gain_d))


def test_allowance_grows_with_the_shaping_and_is_zero_when_unknown() -> None:
    allowance = ResponseAllowance.of(0.5, 2.0)
    assert allowance.extra_lead_s == pytest.approx(0.5 * RESPONSE_LEAD_PER_TAU)
    assert allowance.extra_margin_m == pytest.approx(RESPONSE_MARGIN_PER_LAG * 2.0 * 0.5)
    assert ResponseAllowance.of(1.0, 2.0).extra_lead_s > allowance.extra_lead_s
    for unknown in (math.nan, 0.0, -0.5):
        none = ResponseAllowance.of(unknown, 2.0)
        assert (none.extra_lead_s, none.extra_margin_m) == (0.0, 0.0)


class _Sent:
    """A link that keeps what is sent (the check under test only sends)."""

    def __init__(self) -> None:
        self.messages: list[mavlink.MAVLink_message] = []

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.messages.append(msg)


def _param_value(name: str, value: float) -> mavlink.MAVLink_message:
    msg = mavlink.MAVLink_param_value_message(
        name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32, 900, 3
    )
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(mav)))


def test_read_only_check_reads_any_value_and_never_sets() -> None:
    link = _Sent()
    now = [0.0]
    read = ParamCeilingCheck.read_only(link, (1, 1), "WPNAV_ACCEL", clock=lambda: now[0])
    read.start()
    assert [m.get_type() for m in link.messages] == ["PARAM_REQUEST_READ"]
    assert not read.on_message(_param_value("PSC_JERK_XY", 5.0))  # not the one asked for
    assert read.on_message(_param_value("WPNAV_ACCEL", 250.0))
    assert read.state is CheckState.OK
    assert read.value == 250.0
    assert all(m.get_type() != "PARAM_SET" for m in link.messages)
    silent = ParamCeilingCheck.read_only(link, (1, 1), "NO_SUCH", retries=1, clock=lambda: now[0])
    silent.start()
    for step in range(1, 4):
        now[0] = step * 1.0
        silent.tick()
    assert silent.state is CheckState.NO_ANSWER
    assert "NO_SUCH" in silent.reason


def _world() -> SimWorld:
    return SimWorld(
        home_lat_deg=47.397742, home_lon_deg=8.545594, home_alt_m=488.0,
        start_x_m=0.0, start_y_m=0.0, start_psi_rad=0.0,
        obstacles=(Cylinder(id="O1", x_m=4.0, y_m=0.0, radius_m=1.0),),
        sensor=RangeSensorSpec(sectors=72, max_range_m=5.0, rate_hz=10.0),
    )  # fmt: skip


def test_bridge_places_the_autopilot_pose_in_the_world_frame() -> None:
    world = _world()
    # 10 m north and 5 m east of home, facing east (NED yaw 90 degrees): ENU (5, 10), psi 0.
    lat = world.home_lat_deg + math.degrees(10.0 / 6_366_000.0)
    lon = world.home_lon_deg + math.degrees(5.0 / (6_388_000.0 * math.cos(math.radians(lat))))
    pose = pose_from_geodetic(world, lat, lon, world.home_alt_m + 5.0, math.radians(90.0))
    assert pose.x_m == pytest.approx(5.0, abs=0.05)
    assert pose.y_m == pytest.approx(10.0, abs=0.05)
    assert pose.z_m == pytest.approx(5.0, abs=1e-6)
    assert pose.psi_rad == pytest.approx(0.0, abs=1e-9)


class _Conn:
    """Stands in for the pymavlink connection: keeps what the bridge sends."""

    def __init__(self) -> None:
        self.sent: list[mavlink.MAVLink_message] = []
        self.mav = self

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.sent.append(msg)


def _from_autopilot(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(mav)))


def test_bridge_scans_at_the_sensor_rate_of_the_autopilot_clock(tmp_path: Path) -> None:
    world = _world()
    conn = _Conn()
    bridge = Bridge(world, conn, tmp_path / "truth.json")  # type: ignore[arg-type]
    # SIMSTATE at home facing east (yaw 90 deg NED): O1 is 4 m dead ahead, 3 m to its surface.
    simstate = _from_autopilot(mavlink.MAVLink_simstate_message(
        0, 0, math.radians(90.0), 0, 0, 0, 0, 0, 0, int(world.home_lat_deg * 1e7),
        int(world.home_lon_deg * 1e7),
    ))  # fmt: skip
    attitude = _from_autopilot(mavlink.MAVLink_attitude_message(0, 0, 0, 1.57, 0, 0, 0))
    bridge.on_message(attitude, now_s=0.0)
    assert conn.sent == []  # no scan before the autopilot's home places the world
    bridge.on_message(_from_autopilot(mavlink.MAVLink_home_position_message(
        int(world.home_lat_deg * 1e7), int(world.home_lon_deg * 1e7),
        int(world.home_alt_m * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0,
    )), now_s=0.0)  # fmt: skip
    for t_ms in range(0, 1000, 20):  # ATTITUDE at 50 Hz for one second of autopilot time
        bridge.on_message(simstate, now_s=t_ms / 1000.0)
        attitude = _from_autopilot(mavlink.MAVLink_attitude_message(t_ms, 0, 0, 1.57, 0, 0, 0))
        bridge.on_message(attitude, now_s=t_ms / 1000.0)
    scans = [m for m in conn.sent if m.get_type() == "OBSTACLE_DISTANCE"]
    assert len(scans) == 10  # 10 Hz of the autopilot's clock
    ahead = scans[-1].distances[0]  # sector 0: the nose (MAV_FRAME_BODY_FRD)
    assert ahead == pytest.approx(300, abs=2)  # centimetres
    assert bridge.source == "SIMSTATE"
    assert bridge.clearance.least_m["O1"] == pytest.approx(4.0, abs=0.01)
    bridge.write_truth(0.0, force=True)
    assert '"O1": 4.0' in (tmp_path / "truth.json").read_text()

