"""The setpoint repertoire of both personalities, in-process (real vehicle, real MAVLink bytes).

Each combination a client sends (MAVSDK's masks among them) is flown and judged by where the
vehicle went and which way it points, per the autopilots' receive rules
(``sitl.autopilot.guided``)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav import frames
from geoavoid_mav.mavlink.modes import FlightMode
from sitl.control.setpoints import Trajectory
from tests.tools.sitl_core import Rig

pytestmark = [pytest.mark.unit]

VEL_YAW = 0x09C7  # MAVSDK set_velocity_ned: velocity + yaw angle
VEL_YAW_RATE = 0x05C7  # MAVSDK set_velocity_body, the service's mask
POS_YAW = 0x09F8  # MAVSDK set_position_ned: position + yaw angle
POS_VEL_YAW = 0x09C0  # MAVSDK set_position_velocity_ned
VEL_ONLY = 0x0DC7  # velocity, yaw and yaw rate ignored
ACC_ONLY = 0x0C3F


def local(rig: Rig, mask: int, frame: int = mavlink.MAV_FRAME_LOCAL_NED, *,
          pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
          vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
          yaw: float = 0.0, yaw_rate: float = 0.0) -> None:
    rig.ap.handle(rig.wire.uplink(mavlink.MAVLink_set_position_target_local_ned_message(
        rig.ap.t_us // 1000, 1, 1, frame, mask, *pos, *vel, 0, 0, 0, yaw, yaw_rate)), 0)


def fly(rig: Rig, seconds: float, mask: int, frame: int = mavlink.MAV_FRAME_LOCAL_NED,
        **fields: object) -> None:
    """Stream one setpoint at 20 Hz (as MAVSDK does) for ``seconds`` of simulated time."""
    for _ in range(round(seconds * 200)):
        if rig.ap.clock.step % 10 == 0:
            local(rig, mask, frame, **fields)  # type: ignore[arg-type]
        rig.ap.step()


def airborne(autopilot: str) -> Rig:
    """In the air at 4 m, in GUIDED (ArduPilot) / OFFBOARD (PX4) with a zero-velocity stream."""
    rig = Rig(autopilot)
    if autopilot == "ardupilot":
        rig.take_off(4.0)
    else:
        assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert rig.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), 492.0) == 0
        rig.run(5.0)
        fly(rig, 0.5, VEL_YAW_RATE)
        assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == 0
    assert rig.ap.mode is FlightMode.GUIDED
    assert rig.vehicle.state.z_m == pytest.approx(4.0, abs=0.3)
    return rig


def yaw_ned_deg(rig: Rig) -> float:
    return math.degrees(frames.yaw_ned_from_psi_enu(rig.vehicle.state.psi_rad)) % 360.0


def ned(rig: Rig) -> tuple[float, float, float]:
    s = rig.vehicle.state
    return frames.ned_from_enu(s.x_m, s.y_m, s.z_m)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_mavsdk_velocity_ned_with_yaw_moves_and_turns(autopilot: str) -> None:
    rig = airborne(autopilot)
    n0, e0, d0 = ned(rig)
    fly(rig, 6.0, VEL_YAW, vel=(2.0, 0.0, 0.0), yaw=math.radians(90.0))
    n, e, d = ned(rig)
    assert n - n0 > 9.0  # 2 m/s north for 6 s, less the acceleration
    assert abs(e - e0) < 0.5
    assert abs(d - d0) < 0.3  # altitude held at vz = 0
    assert yaw_ned_deg(rig) == pytest.approx(90.0, abs=3.0)  # facing east while going north
    assert rig.ap.refused_setpoints == 0


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_position_ned_with_yaw_goes_there(autopilot: str) -> None:
    rig = airborne(autopilot)
    fly(rig, 12.0, POS_YAW, pos=(10.0, -5.0, -6.0), yaw=math.radians(180.0))
    assert ned(rig) == pytest.approx((10.0, -5.0, -6.0), abs=0.3)
    assert yaw_ned_deg(rig) == pytest.approx(180.0, abs=3.0)
    assert isinstance(rig.ap.last_command, Trajectory)


def test_body_frames_ardupilot_offsets_position_and_yaw_from_the_vehicle() -> None:
    rig = airborne("ardupilot")
    fly(rig, 4.0, POS_YAW, pos=(0.0, 0.0, -4.0), yaw=math.radians(90.0))  # face east
    n0, e0, _ = ned(rig)
    # BODY_OFFSET_NED: 6 m forward (= east now), yaw +90 deg relative -> south; sent once
    local(rig, POS_YAW, mavlink.MAV_FRAME_BODY_OFFSET_NED, pos=(6.0, 0.0, 0.0),
          yaw=math.radians(90.0))
    rig.run(10.0)
    n, e, _ = ned(rig)
    assert (n - n0, e - e0) == pytest.approx((0.0, 6.0), abs=0.3)
    assert yaw_ned_deg(rig) == pytest.approx(180.0, abs=3.0)
    # LOCAL_OFFSET_NED: 3 m north of here
    local(rig, POS_YAW, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, pos=(3.0, 0.0, 0.0),
          yaw=math.radians(180.0))
    rig.run(8.0)
    assert ned(rig)[0] - n == pytest.approx(3.0, abs=0.3)


def test_body_ned_velocity_on_px4_goes_along_the_heading_and_a_position_there_is_invalid() -> None:
    rig = airborne("px4")
    fly(rig, 4.0, POS_YAW, pos=(0.0, 0.0, -4.0), yaw=math.radians(-90.0))  # face west
    n0, e0, _ = ned(rig)
    fly(rig, 4.0, VEL_YAW_RATE, mavlink.MAV_FRAME_BODY_NED, vel=(2.0, 0.0, 0.0))
    n, e, _ = ned(rig)
    assert e0 - e > 5.0  # forward = west
    assert abs(n - n0) < 0.5
    assert yaw_ned_deg(rig) == pytest.approx(270.0, abs=3.0)
    refused = rig.ap.refused_setpoints
    local(rig, POS_YAW, mavlink.MAV_FRAME_BODY_NED, pos=(5.0, 0.0, 0.0))  # PX4: NaN position
    local(rig, POS_YAW, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, pos=(5.0, 0.0, 0.0))
    assert rig.ap.refused_setpoints == refused + 2
    texts = [m.text for m in rig.wire.take("STATUSTEXT")]
    assert "Setpoint refused: coordinate_frame 7" in texts


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_global_int_relative_altitude_goes_to_the_point(autopilot: str) -> None:
    rig = airborne(autopilot)
    w = rig.world
    lat, lon, _ = frames.geodetic_from_local_ned(-8.0, 6.0, 0.0, w.home_lat_deg,
                                                  w.home_lon_deg, w.home_alt_m)
    for frame, alt in ((mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 7.0),
                       (mavlink.MAV_FRAME_GLOBAL_INT, w.home_alt_m + 5.0)):
        for _ in range(round(8.0 * 200)):
            if rig.ap.clock.step % 10 == 0:
                rig.ap.handle(rig.wire.uplink(
                    mavlink.MAVLink_set_position_target_global_int_message(
                        rig.ap.t_us // 1000, 1, 1, frame, POS_YAW, round(lat * 1e7),
                        round(lon * 1e7), alt, 0, 0, 0, 0, 0, 0, 0.0, 0.0)), 0)
            rig.ap.step()
        assert ned(rig) == pytest.approx((-8.0, 6.0, w.home_alt_m - alt
                                          if frame == mavlink.MAV_FRAME_GLOBAL_INT else -alt),
                                         abs=0.3)
    assert rig.ap.refused_setpoints == 0


def test_ignored_yaw_ardupilot_faces_the_travel_px4_holds_the_heading() -> None:
    ardupilot, px4 = airborne("ardupilot"), airborne("px4")
    for rig in (ardupilot, px4):
        start = yaw_ned_deg(rig)
        fly(rig, 5.0, VEL_ONLY, vel=(0.0, -2.0, 0.0))  # west
        rig.start_yaw = start  # type: ignore[attr-defined]
    assert yaw_ned_deg(ardupilot) == pytest.approx(270.0, abs=3.0)
    assert yaw_ned_deg(px4) == pytest.approx(px4.start_yaw, abs=2.0)  # type: ignore[attr-defined]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_nan_yaw_is_not_set_the_heading_is_held(autopilot: str) -> None:
    rig = airborne(autopilot)
    start = yaw_ned_deg(rig)
    e0 = ned(rig)[1]
    fly(rig, 4.0, VEL_YAW, vel=(0.0, -2.0, 0.0), yaw=math.nan)  # MAVSDK's "no yaw"
    assert e0 - ned(rig)[1] > 6.0  # west at 2 m/s
    assert yaw_ned_deg(rig) == pytest.approx(start, abs=2.0)  # as the real ArduCopter did
    assert rig.ap.refused_setpoints == 0


def test_guid_timeout_zeroes_a_velocity_but_keeps_a_destination() -> None:
    rig = airborne("ardupilot")
    fly(rig, 2.0, VEL_YAW, vel=(3.0, 0.0, 0.0))
    rig.run(5.0)  # GUID_TIMEOUT 3 s: velocity zeroed, still GUIDED, stopped
    assert math.hypot(rig.vehicle.state.vx_mps, rig.vehicle.state.vy_mps) < 0.1
    assert rig.ap.mode is FlightMode.GUIDED
    n0, e0, _ = ned(rig)
    local(rig, POS_YAW, pos=(n0 + 15.0, e0, -4.0))  # one position target, then silence
    rig.run(12.0)
    assert ned(rig)[0] - n0 == pytest.approx(15.0, abs=0.3)  # it got there all the same


def test_px4_offboard_loss_holds_after_a_position_target_too() -> None:
    rig = airborne("px4")
    fly(rig, 2.0, POS_YAW, pos=(20.0, 0.0, -4.0))
    rig.run(1.5)  # COM_OF_LOSS_T 1 s
    assert rig.ap.mode is FlightMode.HOLD
    n, _, _ = ned(rig)
    rig.run(4.0)
    assert ned(rig)[0] == pytest.approx(n, abs=1.5)  # it brakes and holds, not on to 20 m


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_refused_combinations_are_counted_and_reported_once(autopilot: str) -> None:
    rig = airborne(autopilot)
    fly(rig, 1.0, POS_VEL_YAW, pos=(2.0, 0.0, -4.0), vel=(1.0, 0.0, 0.0))  # accepted
    assert rig.ap.refused_setpoints == 0
    rig.wire.take("STATUSTEXT")
    for _ in range(3):
        local(rig, ACC_ONLY)
        local(rig, 0x0FFF)  # everything ignored
        local(rig, VEL_YAW, mavlink.MAV_FRAME_BODY_FRD, vel=(1.0, 0.0, 0.0))
        rig.ap.handle(rig.wire.uplink(mavlink.MAVLink_set_attitude_target_message(
            rig.ap.t_us // 1000, 1, 1, 0, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5)), 0)
    assert rig.ap.refused_setpoints == 12
    texts = [m.text for m in rig.wire.take("STATUSTEXT")]
    refusals = [t for t in texts if t.startswith("Setpoint refused")]
    assert sorted(refusals) == sorted([
        "Setpoint refused: acceleration only (not emulated)",
        "Setpoint refused: no position or velocity",
        f"Setpoint refused: coordinate_frame {mavlink.MAV_FRAME_BODY_FRD}",
        "Setpoint refused: SET_ATTITUDE_TARGET not emulated",
    ])
    if autopilot == "ardupilot":  # mode_guided.init(true): stopped, holding
        assert rig.ap.setpoint is None
    else:  # PX4 drops the message: the last setpoint stays (until COM_OF_LOSS_T)
        assert rig.ap.setpoint is not None
        assert rig.ap.setpoint.x_m is not None
