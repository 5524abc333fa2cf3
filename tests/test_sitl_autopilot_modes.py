"""Mode tables, custom_mode packing and the shared message constants."""

from __future__ import annotations

import math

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
