"""Message helpers shared by the service, the CLI and the SITL (one way to do each).

- the project's ids and the one setpoint type mask of the contract;
- a MAVLink 2 encoder without a transport (``new_encoder``) and ``pack`` to bytes;
- time stamps from a simulation clock kept in integer microseconds;
- STATUSTEXT, a PARAM_VALUE's param_id as text, and the float32 a parameter travels as.

OBSTACLE_DISTANCE's fields are encoded and decoded in one place,
``geoavoid_mav.perception.scan.RangeScan``.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import ardupilotmega as mavlink

SYSTEM_ID = 1
AUTOPILOT_COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
SERVICE_COMPONENT_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191

# SET_POSITION_TARGET_LOCAL_NED: use vx, vy, vz and yaw_rate; ignore position (bits 0-2),
# acceleration (6-8) and yaw (10). Bit 9 (force) clear. = 0b0000_0101_1100_0111.
TYPE_MASK_VELOCITY_YAW_RATE = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
)
assert TYPE_MASK_VELOCITY_YAW_RATE == 0x05C7  # a constant of the contract, not user input

# Frames in which a velocity setpoint is accepted.
VELOCITY_SETPOINT_FRAMES: frozenset[int] = frozenset(
    {mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED}
)

#: NAMED_VALUE_FLOAT.name of the companion's answer to each LOCAL_POSITION_NED outside the
#: setpoint stream (its phase): what a lockstep simulator steps on.
PHASE_ANSWER_NAME = "GA_PHASE"


def new_encoder(source_system: int, source_component: int) -> mavlink.MAVLink:
    """A MAVLink 2 encoder/parser with no transport (``pack`` writes its bytes)."""
    encoder = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    encoder.robust_parsing = True
    return encoder


def pack(encoder: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bytes:
    """Encode one message with the encoder's ids and next sequence number."""
    return msg.pack(encoder)


def time_boot_ms(t_us: int) -> int:
    """``time_boot_ms`` (uint32, wraps after 49.7 days) from the clock in microseconds."""
    return (int(t_us) // 1000) & 0xFFFFFFFF


def target_of(msg: mavlink.MAVLink_message) -> tuple[int, int]:
    """(target_system, target_component) of a message; 0 (broadcast) for a missing field."""
    return int(getattr(msg, "target_system", 0)), int(getattr(msg, "target_component", 0))


STATUSTEXT_MAX_LEN = 50  # STATUSTEXT.text is char[50]


def statustext(text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> mavlink.MAVLink_message:
    """STATUSTEXT, cut to the 50 characters the field holds (ASCII, unknowns as '?')."""
    data = text.encode("ascii", errors="replace")[:STATUSTEXT_MAX_LEN]
    return mavlink.MAVLink_statustext_message(severity=severity, text=data)


def param_id_text(raw: str | bytes) -> str:
    """A param_id field (char[16], NUL-padded unless 16 long) as text."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]


def float32(value: float) -> float:
    """The float32 a PARAM_VALUE / PARAM_SET carries for ``value`` (OverflowError beyond it)."""
    return float(struct.unpack("<f", struct.pack("<f", value))[0])
