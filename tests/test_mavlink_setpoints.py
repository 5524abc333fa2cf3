"""SetpointWriter: what arrives at the autopilot's socket, decoded by its own parser."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.mavlink.setpoints import SetpointLimits, SetpointWriter
from tests.tools.standin import StandInAutopilot

Message = mavlink.MAVLink_message


@pytest.fixture
def wire() -> tuple[SetpointWriter, StandInAutopilot]:
    link = MavlinkLink.open("udpin:127.0.0.1:0")
    peer = StandInAutopilot()
    peer.dest = link.local_address
    peer.send(peer.heartbeat())
    link.wait_heartbeat(2.0)
    limits = SetpointLimits(v_max_mps=3.0, vz_max_mps=1.0, yaw_rate_max_rad_s=2.0)
    yield SetpointWriter(link, limits=limits), peer
    peer.close()
    link.close()


def _sent(peer: StandInAutopilot) -> Message:
    return peer.expect("SET_POSITION_TARGET_LOCAL_NED")


def test_paper_frame_command_arrives_in_ned(wire: tuple[SetpointWriter, StandInAutopilot]) -> None:
    writer, peer = wire
    # East 1.5 m/s, north 0.5 m/s, up 0.2 m/s, turning counter-clockwise at 0.3 rad/s.
    writer.send(1.5, 0.5, 0.3, time_boot_ms=123456, vz_enu_mps=0.2)
    msg = _sent(peer)
    assert msg.time_boot_ms == 123456
    assert (msg.target_system, msg.target_component) == (1, 1)
    assert msg.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert msg.type_mask == 0x05C7
    assert msg.vx == pytest.approx(0.5)  # north
    assert msg.vy == pytest.approx(1.5)  # east
    assert msg.vz == pytest.approx(-0.2)  # down
    assert msg.yaw_rate == pytest.approx(-0.3)  # clockwise positive on the wire
    assert (msg.x, msg.y, msg.z, msg.afx, msg.afy, msg.afz, msg.yaw) == (0,) * 7
    assert writer.stats.sent == 1
    assert writer.stats.saturated == 0


def test_horizontal_speed_is_limited_keeping_direction(
    wire: tuple[SetpointWriter, StandInAutopilot],
) -> None:
    writer, peer = wire
    writer.send(6.0, 8.0, 0.0, time_boot_ms=1)  # 10 m/s at atan2(8, 6)
    msg = _sent(peer)
    assert math.hypot(msg.vx, msg.vy) == pytest.approx(3.0, rel=1e-6)
    assert msg.vy == pytest.approx(1.8, rel=1e-6)  # east = 6 * 0.3
    assert msg.vx == pytest.approx(2.4, rel=1e-6)  # north = 8 * 0.3
    writer.send(0.0, 0.0, -5.0, time_boot_ms=2, vz_enu_mps=-4.0)
    msg = _sent(peer)
    assert msg.yaw_rate == pytest.approx(2.0)  # omega -2 (limited) -> +2 clockwise
    assert msg.vz == pytest.approx(1.0)  # 4 m/s down limited to 1
    writer.send(2.9, 0.0, 1.9, time_boot_ms=3, vz_enu_mps=0.9)  # inside every limit
    assert writer.stats.saturated == 2
    assert writer.last is not None
    assert not writer.last.saturated


@pytest.mark.parametrize(
    ("command", "replaced"),
    [
        ((math.nan, 1.0, 0.5, 0.0), 1),
        ((1.0, math.inf, 0.5, 0.0), 1),
        ((1.0, 1.0, math.nan, 0.0), 1),
        ((1.0, 1.0, 0.5, -math.inf), 1),
        ((math.nan, math.nan, math.nan, math.nan), 4),
    ],
)
def test_non_finite_values_never_reach_the_wire(
    wire: tuple[SetpointWriter, StandInAutopilot],
    command: tuple[float, float, float, float],
    replaced: int,
) -> None:
    writer, peer = wire
    vx, vy, omega, vz = command
    writer.send(vx, vy, omega, time_boot_ms=99, vz_enu_mps=vz)
    msg = _sent(peer)
    values = (msg.vx, msg.vy, msg.vz, msg.yaw_rate)
    assert all(math.isfinite(v) for v in values)
    horizontal_ok = math.isfinite(vx) and math.isfinite(vy)
    assert (msg.vx, msg.vy) == ((pytest.approx(vy), pytest.approx(vx)) if horizontal_ok else (0, 0))
    assert msg.yaw_rate == (pytest.approx(-omega) if math.isfinite(omega) else 0.0)
    assert msg.vz == (pytest.approx(-vz) if math.isfinite(vz) else 0.0)
    assert writer.stats.nan_replaced == replaced


def test_send_zero_stops_with_an_explicit_yaw_rate(
    wire: tuple[SetpointWriter, StandInAutopilot],
) -> None:
    writer, peer = wire
    writer.send_zero(time_boot_ms=4242)
    msg = _sent(peer)
    assert (msg.vx, msg.vy, msg.vz, msg.yaw_rate) == (0.0, 0.0, 0.0, 0.0)
    assert msg.type_mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE == 0
    assert msg.time_boot_ms == 4242


def test_time_stamp_and_limits_are_checked(wire: tuple[SetpointWriter, StandInAutopilot]) -> None:
    writer, _peer = wire
    for bad in (-1, 2**32):
        with pytest.raises(ValueError, match="time_boot_ms"):
            writer.send(0.0, 0.0, 0.0, time_boot_ms=bad)
    assert writer.stats.sent == 0
    with pytest.raises(ConfigError, match="v_max_mps"):
        SetpointLimits(v_max_mps=math.nan)
    with pytest.raises(ConfigError, match="yaw_rate_max_rad_s"):
        SetpointLimits(yaw_rate_max_rad_s=0.0)
