"""Mode tables, custom_mode packing and the OBSTACLE_DISTANCE helpers (real pymavlink bytes)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink import messages
from geoavoid_mav.mavlink.modes import (
    ARDUPILOT_MODES,
    PX4_MODES,
    FlightMode,
    px4_custom_mode,
    px4_unpack_custom_mode,
)


def test_px4_packing_puts_main_mode_in_byte_2_and_sub_mode_in_byte_3() -> None:
    assert px4_custom_mode(6) == 0x0006_0000
    assert px4_custom_mode(4, 3) == 0x0304_0000
    assert px4_unpack_custom_mode(0x0304_0000) == (4, 3)
    assert PX4_MODES.custom_mode(FlightMode.GUIDED) == 6 << 16
    assert PX4_MODES.custom_mode(FlightMode.HOLD) == (4 << 16) | (3 << 24)
    assert PX4_MODES.name(PX4_MODES.custom_mode(FlightMode.LAND)) == "AUTO.LAND"


def test_ardupilot_numbers_and_set_mode_params() -> None:
    assert ARDUPILOT_MODES.custom_mode(FlightMode.GUIDED) == 4
    assert ARDUPILOT_MODES.custom_mode(FlightMode.BRAKE) == 17
    assert ARDUPILOT_MODES.custom_mode(FlightMode.LAND) == 9
    assert ARDUPILOT_MODES.set_mode_params(FlightMode.GUIDED) == (1.0, 4.0, 0.0)
    assert PX4_MODES.set_mode_params(FlightMode.GUIDED) == (1.0, 6.0, 0.0)
    assert ARDUPILOT_MODES.flight_mode(5) is FlightMode.HOLD
    assert ARDUPILOT_MODES.flight_mode(99) is FlightMode.UNKNOWN


def test_set_mode_decoding_refuses_unknown_and_nan() -> None:
    assert PX4_MODES.custom_mode_from_set_mode(6.0, 0.0) == 6 << 16
    assert PX4_MODES.custom_mode_from_set_mode(4.0, math.nan) == PX4_MODES.custom_mode(
        FlightMode.HOLD
    )
    assert PX4_MODES.custom_mode_from_set_mode(9.0, 0.0) is None
    assert ARDUPILOT_MODES.custom_mode_from_set_mode(math.nan, 0.0) is None
    assert ARDUPILOT_MODES.custom_mode_from_set_mode(1.0, 0.0) is None  # ACRO not emulated
    assert ARDUPILOT_MODES.custom_mode_from_set_mode(9.0, math.nan) == 9


def test_type_mask_is_the_contracts() -> None:
    assert messages.TYPE_MASK_VELOCITY_YAW_RATE == 0x05C7


def test_obstacle_distance_round_trip_through_bytes() -> None:
    sectors: list[float | None] = [math.inf] * 72
    sectors[0] = 2.345
    sectors[10] = 0.05  # closer than min range: reported at min range
    sectors[20] = None
    sectors[30] = math.nan
    sectors[40] = 7.0  # beyond max range: free
    msg = messages.obstacle_distance_message(
        123_456,
        sectors,
        min_range_m=0.2,
        max_range_m=5.0,
        increment_deg=5.0,
        angle_offset_deg=0.0,
    )
    assert msg.distances[0] in (234, 235)
    assert msg.distances[10] == 20
    assert msg.distances[20] == messages.UINT16_MAX
    assert msg.distances[40] == 501
    assert msg.distances[1] == 501
    encoder = messages.new_encoder(1, 1)
    data = messages.pack(encoder, msg)
    parser = messages.new_encoder(255, 0)
    parsed = parser.parse_char(data)
    assert parsed is not None
    assert parsed.get_type() == "OBSTACLE_DISTANCE"
    scan = messages.decode_obstacle_distance(parsed)
    assert scan.frame == mavlink.MAV_FRAME_BODY_FRD
    assert scan.distances_m[0] == pytest.approx(2.345, abs=0.006)
    assert scan.distances_m[10] == pytest.approx(0.2)
    assert math.isnan(scan.distances_m[20])
    assert math.isnan(scan.distances_m[30])
    assert math.isinf(scan.distances_m[40])
    assert scan.bearings_rad[18] == pytest.approx(math.pi / 2)
    assert scan.max_range_m == 5.0
    assert scan.min_range_m == 0.2


def test_obstacle_distance_rejects_too_many_sectors() -> None:
    with pytest.raises(ValueError, match="73 sectors"):
        messages.obstacle_distance_cm([1.0] * 73, 0.2, 5.0)
