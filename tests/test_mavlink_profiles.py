"""PX4 / ArduPilot profiles: modes read from heartbeats, and the commands of each step."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError, LinkError
from geoavoid_mav.mavlink.modes import ARDUPILOT_MODES, PX4_MODES, FlightMode, px4_custom_mode
from geoavoid_mav.mavlink.profiles import (
    ArduPilotProfile,
    Px4Profile,
    profile_by_name,
    profile_for_autopilot,
)

Message = mavlink.MAVLink_message
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE


def heartbeat(autopilot: int, custom_mode: int, base_mode: int = CUSTOM) -> Message:
    """A HEARTBEAT as it comes off the wire (packed and parsed by pymavlink)."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, autopilot, base_mode, custom_mode, 4)
    return mavlink.MAVLink(None).parse_buffer(msg.pack(mav))[0]


PX4 = mavlink.MAV_AUTOPILOT_PX4
APM = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA


def test_profiles_by_heartbeat_and_name() -> None:
    assert isinstance(profile_for_autopilot(PX4), Px4Profile)
    assert isinstance(profile_for_autopilot(APM), ArduPilotProfile)
    assert isinstance(profile_by_name("px4"), Px4Profile)
    assert isinstance(profile_by_name("ardupilot"), ArduPilotProfile)
    with pytest.raises(LinkError, match=r"HEARTBEAT\.autopilot 0"):
        profile_for_autopilot(mavlink.MAV_AUTOPILOT_GENERIC)
    with pytest.raises(ConfigError, match="autopilot: 'inav'"):
        profile_by_name("inav")


def test_px4_modes_from_the_packed_custom_mode() -> None:
    px4 = Px4Profile()
    offboard = heartbeat(PX4, px4_custom_mode(6), CUSTOM | ARMED)
    loiter = heartbeat(PX4, px4_custom_mode(4, 3))
    mission = heartbeat(PX4, px4_custom_mode(4, 4))
    assert px4.is_offboard(offboard)
    assert px4.is_armed(offboard)
    assert px4.mode_name(offboard) == "OFFBOARD"
    assert not px4.is_hold(offboard)
    assert px4.is_hold(loiter)
    assert not px4.is_armed(loiter)
    assert px4.mode_name(loiter) == "AUTO.LOITER"
    assert not px4.is_hold(mission)
    assert not px4.is_offboard(mission)
    # The small integer 6 is ArduPilot's RTL, not a PX4 custom_mode: not offboard.
    assert not px4.is_offboard(heartbeat(PX4, 6))


def test_ardupilot_modes_are_plain_numbers() -> None:
    apm = ArduPilotProfile()
    assert apm.is_offboard(heartbeat(APM, 4))
    assert apm.is_hold(heartbeat(APM, 5))
    assert apm.is_hold(heartbeat(APM, 17))  # BRAKE holds too
    assert not apm.is_hold(heartbeat(APM, 4))
    assert apm.mode_name(heartbeat(APM, 9)) == "LAND"
    assert apm.flight_mode(heartbeat(APM, 99)) is FlightMode.UNKNOWN


def test_a_mode_counts_only_from_the_right_heartbeat() -> None:
    apm, px4 = ArduPilotProfile(), Px4Profile()
    # GUIDED's number from a PX4 heartbeat, or without CUSTOM_MODE_ENABLED, is not GUIDED.
    assert not apm.is_offboard(heartbeat(PX4, 4))
    assert not apm.is_offboard(heartbeat(APM, 4, base_mode=0))
    assert not px4.is_offboard(heartbeat(APM, px4_custom_mode(6)))
    assert apm.mode_name(heartbeat(APM, 4, base_mode=0)) == "UNKNOWN"


def test_px4_command_sequences() -> None:
    px4 = Px4Profile()
    assert not px4.mode_before_arm
    assert px4.stream_before_offboard_s == 1.0
    assert not px4.home_item_at_seq0
    (offboard,) = px4.enter_offboard()
    assert (offboard.command_id, offboard.params[:3]) == (SET_MODE, (1.0, 6.0, 0.0))
    (hold,) = px4.hold()
    assert (hold.command_id, hold.params[:3]) == (SET_MODE, (1.0, 4.0, 3.0))
    (land,) = px4.land()
    assert land.params[:3] == (1.0, 4.0, 6.0)
    (arm,) = px4.arm()
    assert (arm.command_id, arm.params[0]) == (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert px4.disarm()[0].params[0] == 0.0
    (takeoff,) = px4.takeoff(5.0)
    assert takeoff.command_id == mavlink.MAV_CMD_NAV_TAKEOFF
    assert math.isnan(takeoff.params[6])  # MIS_TAKEOFF_ALT
    (takeoff,) = px4.takeoff(5.0, home_alt_amsl_m=488.0)
    assert takeoff.params[6] == 493.0  # PX4's param7 is AMSL


def test_ardupilot_command_sequences() -> None:
    apm = ArduPilotProfile()
    assert apm.mode_before_arm
    assert apm.stream_before_offboard_s == 0.0
    assert apm.home_item_at_seq0
    assert apm.enter_offboard()[0].params[:2] == (1.0, 4.0)
    assert apm.hold()[0].params[:2] == (1.0, 17.0)  # BRAKE: holds with no RC throttle
    assert ArduPilotProfile(FlightMode.HOLD).hold()[0].params[:2] == (1.0, 5.0)  # LOITER
    assert apm.land()[0].params[:2] == (1.0, 9.0)
    (takeoff,) = apm.takeoff(5.0, home_alt_amsl_m=488.0)
    assert takeoff.params == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0)  # relative altitude
    with pytest.raises(ConfigError, match="altitude_m: -1"):
        apm.takeoff(-1.0)
    with pytest.raises(ConfigError, match="hold_mode: guided"):
        ArduPilotProfile(FlightMode.GUIDED)
    with pytest.raises(ConfigError, match="px4 has no such mode"):
        Px4Profile().set_mode(FlightMode.BRAKE)


@pytest.mark.parametrize("profile", [Px4Profile(), ArduPilotProfile()])
def test_set_mode_round_trips_through_the_mode_table(profile: Px4Profile) -> None:
    table = PX4_MODES if profile.name == "px4" else ARDUPILOT_MODES
    for mode in table.to_custom:
        spec = profile.set_mode(mode)
        word = table.custom_mode_from_set_mode(spec.params[1], spec.params[2])
        assert profile.flight_mode(heartbeat(profile.autopilot, word)) is mode
