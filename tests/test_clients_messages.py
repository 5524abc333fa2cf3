"""The messages clients look for, in-process (real vehicle, real MAVLink bytes both ways):
each on REQUEST_MESSAGE and at a SET_MESSAGE_INTERVAL rate, with values from the truth."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.core import DEFAULT_RATES_HZ
from tests.tools.ack_results import INTERVAL_UNKNOWN_RESULT, UNKNOWN_ID_RESULT
from tests.tools.sitl_core import Rig

pytestmark = [pytest.mark.unit]
C = mavlink
ON_REQUEST = {
    "SYSTEM_TIME": C.MAVLINK_MSG_ID_SYSTEM_TIME,
    "BATTERY_STATUS": C.MAVLINK_MSG_ID_BATTERY_STATUS,
    "SCALED_IMU": C.MAVLINK_MSG_ID_SCALED_IMU,
    "HIGHRES_IMU": C.MAVLINK_MSG_ID_HIGHRES_IMU,
    "POSITION_TARGET_LOCAL_NED": C.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
    "RC_CHANNELS": C.MAVLINK_MSG_ID_RC_CHANNELS,
    "EXTENDED_SYS_STATE": C.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    "GPS_RAW_INT": C.MAVLINK_MSG_ID_GPS_RAW_INT,
    "VFR_HUD": C.MAVLINK_MSG_ID_VFR_HUD,
    "SYS_STATUS": C.MAVLINK_MSG_ID_SYS_STATUS,
    "AUTOPILOT_VERSION": C.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
}


def request(rig: Rig, name: str) -> mavlink.MAVLink_message:
    rig.wire.take(name)
    assert rig.command(C.MAV_CMD_REQUEST_MESSAGE, ON_REQUEST[name]) == C.MAV_RESULT_ACCEPTED
    [msg] = rig.wire.take(name)
    return msg


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_every_client_message_answers_a_request_with_the_truth(autopilot: str) -> None:
    rig = Rig(autopilot)
    rig.run(1.0)
    for name in ON_REQUEST:
        assert request(rig, name).get_type() == name
    version = request(rig, "AUTOPILOT_VERSION")
    caps = version.capabilities
    for bit in (C.MAV_PROTOCOL_CAPABILITY_MAVLINK2, C.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                C.MAV_PROTOCOL_CAPABILITY_COMMAND_INT, C.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
                C.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT,
                C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT):
        assert caps & bit, bit
    for bit in (C.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET, C.MAV_PROTOCOL_CAPABILITY_FTP,
                C.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE):
        assert not caps & bit, bit  # refused / NAK / not stored: not claimed
    encoding = (C.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if autopilot == "px4"
                else C.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
    assert caps & encoding
    # an id it cannot send, and PROTOCOL_VERSION (300), which pymavlink's dialects lack: each
    # personality answers what its real autopilot answers for an unknown id (measured on the
    # real ones by test_clients_real; the real PX4 sends PROTOCOL_VERSION, ours cannot)
    assert rig.command(C.MAV_CMD_REQUEST_MESSAGE, 9999) == UNKNOWN_ID_RESULT[autopilot]
    assert rig.command(C.MAV_CMD_REQUEST_MESSAGE, 300) == UNKNOWN_ID_RESULT[autopilot]
    assert rig.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 20_000) == (
        INTERVAL_UNKNOWN_RESULT[autopilot])
    t = request(rig, "SYSTEM_TIME")
    assert t.time_boot_ms == 1000
    assert t.time_unix_usec == 1_767_225_600_000_000 + 1_000_000  # boot epoch + sim clock
    battery = request(rig, "BATTERY_STATUS")
    sys_status = request(rig, "SYS_STATUS")
    assert battery.voltages[0] == sys_status.voltage_battery == 16800
    assert battery.battery_remaining == sys_status.battery_remaining == 100
    rc = request(rig, "RC_CHANNELS")
    assert rc.chancount == 0  # no transmitter: what ArduPilot's throttle rule hinges on
    assert rc.chan3_raw == 0xFFFF
    # at rest on the ground the accelerometer reads -1 g on FRD z
    assert request(rig, "SCALED_IMU").zacc == pytest.approx(-1000, abs=5)
    imu = request(rig, "HIGHRES_IMU")
    assert imu.zacc == pytest.approx(-9.81, abs=0.05)
    assert imu.pressure_alt == pytest.approx(488.0)
    assert imu.abs_pressure == pytest.approx(956.0, abs=0.2)  # ISA at 488 m
    target = request(rig, "POSITION_TARGET_LOCAL_NED")
    assert target.type_mask == 0x0FFF  # disarmed: nothing in force


def test_position_target_shows_the_setpoint_in_force_and_imu_streams_on_request() -> None:
    rig = Rig("ardupilot")
    rig.take_off(4.0)
    held = request(rig, "POSITION_TARGET_LOCAL_NED")
    assert held.z == pytest.approx(-4.0)  # the take-off's hold, NED
    assert not held.type_mask & 0x0007  # a position target
    rig.run(1.0, (1.5, -0.5, 0.0, 0.2))  # velocity N/E + yaw rate (0x05C7)
    sp = request(rig, "POSITION_TARGET_LOCAL_NED")
    assert (sp.vx, sp.vy, sp.vz) == pytest.approx((1.5, -0.5, 0.0))
    assert sp.yaw_rate == pytest.approx(0.2)
    assert sp.z == pytest.approx(-4.0, abs=0.05)  # vz = 0 holds the altitude: shown
    assert sp.type_mask & C.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    # off by default, 50 Hz when asked, off again with -1
    imu_id = C.MAVLINK_MSG_ID_HIGHRES_IMU
    assert DEFAULT_RATES_HZ["HIGHRES_IMU"] == 0.0
    rig.wire.take("HIGHRES_IMU")
    rig.run(1.0, (1.5, -0.5, 0.0, 0.2))
    assert rig.wire.take("HIGHRES_IMU") == []
    assert rig.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, imu_id, 20_000) == 0
    rig.run(1.0, (1.5, -0.5, 0.0, 0.2))
    stream = rig.wire.take("HIGHRES_IMU")
    assert len(stream) == 50
    assert math.hypot(stream[-1].xgyro, stream[-1].ygyro) < 0.05  # level, steady
    assert stream[-1].zgyro == pytest.approx(0.2, abs=0.02)  # the commanded yaw rate
    assert rig.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, imu_id, -1) == 0
    rig.run(0.5)
    assert rig.wire.take("HIGHRES_IMU") == []
    # a message with a default rate keeps it; an unknown one is refused
    assert rig.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_SYSTEM_TIME, 0) == 0
    rig.wire.take("SYSTEM_TIME")
    rig.run(2.0)
    assert len(rig.wire.take("SYSTEM_TIME")) == 2  # 1 Hz
    assert rig.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 20_000) == (
        INTERVAL_UNKNOWN_RESULT["ardupilot"])
