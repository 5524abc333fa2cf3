"""Message helpers shared by the service, the CLI and the SITL (one way to do each).

- the project's ids and the one setpoint type mask of the contract;
- a MAVLink 2 encoder without a transport (``new_encoder``) and ``pack`` to bytes;
- time stamps from a simulation clock kept in integer microseconds;
- OBSTACLE_DISTANCE (id 330) in both directions, as the MAVLink common spec defines it:
  ``distances`` uint16[72] in centimetres, UINT16_MAX = unknown / not used,
  ``max_distance + 1`` = no obstacle, ``increment_f`` (degrees, overrides ``increment``),
  ``angle_offset`` = bearing of element 0 in degrees, clockwise positive, 0 = forward in
  MAV_FRAME_BODY_FRD (12) or north in MAV_FRAME_LOCAL_NED / GLOBAL.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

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

UINT16_MAX = 0xFFFF
OBSTACLE_SECTORS = 72  # fixed length of OBSTACLE_DISTANCE.distances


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


@dataclass(frozen=True)
class ObstacleScan:
    """A decoded OBSTACLE_DISTANCE.

    ``bearings_rad``: sector centre bearings, radians clockwise, from the nose in
    MAV_FRAME_BODY_FRD (``frame`` 12) or from north otherwise; shape (n,). ``distances_m``:
    metres, ``math.inf`` where the sensor saw nothing within range, ``math.nan`` where the
    sector is unknown / not used; shape (72,) always (unused sectors are NaN).
    """

    time_usec: int
    frame: int
    min_range_m: float
    max_range_m: float
    increment_rad: float
    bearings_rad: tuple[float, ...]
    distances_m: tuple[float, ...]


def obstacle_distance_cm(
    distances_m: Sequence[float | None], min_range_m: float, max_range_m: float
) -> list[int]:
    """Sector distances in metres -> OBSTACLE_DISTANCE.distances (72 uint16 centimetres).

    ``inf`` (or a reading beyond the maximum range) -> max_distance + 1 (no obstacle);
    ``None`` or NaN -> UINT16_MAX (unknown; unknown is never free); a reading closer than the
    minimum range -> min_distance (the sensor cannot tell nearer, and nearer is the safe side).
    Missing trailing sectors (fewer than 72 given) are UINT16_MAX.
    """
    if len(distances_m) > OBSTACLE_SECTORS:
        raise ValueError(f"distances: {len(distances_m)} sectors, OBSTACLE_DISTANCE holds 72")
    min_cm = round(min_range_m * 100.0)
    max_cm = round(max_range_m * 100.0)
    if not 0 <= min_cm < max_cm < UINT16_MAX - 1:
        raise ValueError(f"range {min_range_m}..{max_range_m} m does not fit OBSTACLE_DISTANCE")
    out = [UINT16_MAX] * OBSTACLE_SECTORS
    for i, d in enumerate(distances_m):
        if d is None or math.isnan(d):
            continue
        if d > max_range_m:
            out[i] = max_cm + 1
        else:
            out[i] = max(min_cm, min(max_cm, round(d * 100.0)))
    return out


def obstacle_distance_message(
    time_usec: int,
    distances_m: Sequence[float | None],
    *,
    min_range_m: float,
    max_range_m: float,
    increment_deg: float,
    angle_offset_deg: float,
    frame: int = mavlink.MAV_FRAME_BODY_FRD,
    sensor_type: int = mavlink.MAV_DISTANCE_SENSOR_LASER,
) -> mavlink.MAVLink_obstacle_distance_message:
    """Build OBSTACLE_DISTANCE; ``angle_offset_deg`` is the centre bearing of element 0."""
    increment_int = round(increment_deg) if float(increment_deg).is_integer() else 0
    return mavlink.MAVLink_obstacle_distance_message(
        time_usec=int(time_usec),
        sensor_type=sensor_type,
        distances=obstacle_distance_cm(distances_m, min_range_m, max_range_m),
        increment=increment_int,
        min_distance=round(min_range_m * 100.0),
        max_distance=round(max_range_m * 100.0),
        increment_f=float(increment_deg),
        angle_offset=float(angle_offset_deg),
        frame=frame,
    )


def decode_obstacle_distance(msg: mavlink.MAVLink_message) -> ObstacleScan:
    """OBSTACLE_DISTANCE -> :class:`ObstacleScan` (metres, radians, inf free, NaN unknown)."""
    increment_deg = float(msg.increment_f) if msg.increment_f else float(msg.increment)
    max_cm = int(msg.max_distance)
    distances: list[float] = []
    for raw in msg.distances:
        cm = int(raw)
        if cm == UINT16_MAX:
            distances.append(math.nan)
        elif cm > max_cm:
            distances.append(math.inf)
        else:
            distances.append(cm / 100.0)
    bearings = tuple(
        math.radians(float(msg.angle_offset) + i * increment_deg) for i in range(len(distances))
    )
    return ObstacleScan(
        time_usec=int(msg.time_usec),
        frame=int(msg.frame),
        min_range_m=int(msg.min_distance) / 100.0,
        max_range_m=max_cm / 100.0,
        increment_rad=math.radians(increment_deg),
        bearings_rad=bearings,
        distances_m=tuple(distances),
    )
