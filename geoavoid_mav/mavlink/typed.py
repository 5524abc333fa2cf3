"""Static types of the pymavlink messages the project reads (for the type checker only).

pymavlink builds each message class with its fields as plain instance attributes and ships no
type information, so to mypy every message is ``Any``. The Protocols below name what the code
really reads: :class:`Message` the methods every message has, and one Protocol per message type
with the fields read from it (units as on the wire, MAVLink common.xml). Nothing here runs: no
value is converted or checked, a pymavlink message simply *is* one of these structurally.

How code gets a typed message:

- :meth:`geoavoid_mav.mavlink.dispatcher.Dispatcher.latest` is overloaded on the message type
  name (``latest("LOCAL_POSITION_NED")`` is a :class:`LocalPositionNed` or None);
- where code has a plain :class:`Message` and has checked ``msg.get_type()`` itself, it uses
  ``typing.cast`` to the Protocol of that type, next to the check (the type name is the proof).

Add a field here when code starts reading it; a field read that is not declared is a type error.
tests/test_mavlink_typed.py checks every declared field against pymavlink's own field lists.
"""

from __future__ import annotations

from typing import Any, Protocol


class Message(Protocol):
    """What every pymavlink ``MAVLink_message`` offers that the project calls."""

    def get_type(self) -> str:
        """The message name, e.g. ``"HEARTBEAT"`` (``"BAD_DATA"`` for an undecodable frame)."""
        ...

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's name
        """MAVLink system id of the sender."""
        ...

    def get_srcComponent(self) -> int:  # noqa: N802 - pymavlink's name
        """MAVLink component id of the sender."""
        ...

    def get_msgId(self) -> int:  # noqa: N802 - pymavlink's name
        """The numeric message id."""
        ...

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        """Encode with an encoder's ids and sequence (``mav`` is a ``mavlink.MAVLink``)."""
        ...


class Heartbeat(Message, Protocol):
    """HEARTBEAT (#0)."""

    type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int


class LocalPositionNed(Message, Protocol):
    """LOCAL_POSITION_NED (#32): metres and m/s in the local NED frame."""

    time_boot_ms: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float


class Attitude(Message, Protocol):
    """ATTITUDE (#30): radians and rad/s."""

    time_boot_ms: int
    roll: float
    pitch: float
    yaw: float
    rollspeed: float
    pitchspeed: float
    yawspeed: float


class GlobalPositionInt(Message, Protocol):
    """GLOBAL_POSITION_INT (#33): degE7, millimetres."""

    time_boot_ms: int
    lat: int
    lon: int
    alt: int
    relative_alt: int


class GpsGlobalOrigin(Message, Protocol):
    """GPS_GLOBAL_ORIGIN (#49): degE7, millimetres AMSL."""

    latitude: int
    longitude: int
    altitude: int


class HomePosition(Message, Protocol):
    """HOME_POSITION (#242): degE7, millimetres AMSL; x, y, z metres in the local NED frame."""

    x: float
    y: float
    z: float
    latitude: int
    longitude: int
    altitude: int


class EstimatorStatus(Message, Protocol):
    """ESTIMATOR_STATUS (#230): accuracies in metres."""

    time_usec: int
    flags: int
    pos_horiz_accuracy: float


class ObstacleDistance(Message, Protocol):
    """OBSTACLE_DISTANCE (#330): distances in centimetres, angles in degrees."""

    time_usec: int
    distances: list[int]
    increment: int
    increment_f: float
    angle_offset: float
    min_distance: int
    max_distance: int
    frame: int


class DistanceSensor(Message, Protocol):
    """DISTANCE_SENSOR (#132): centimetres; horizontal_fov and signal_quality are MAVLink 2
    extensions (read with a default where a sender may omit them)."""

    time_boot_ms: int
    current_distance: int
    min_distance: int
    max_distance: int
    orientation: int
    id: int


class CommandLong(Message, Protocol):
    """COMMAND_LONG (#76)."""

    target_system: int
    target_component: int
    command: int
    confirmation: int
    param1: float
    param2: float
    param3: float
    param4: float
    param5: float
    param6: float
    param7: float


class CommandAck(Message, Protocol):
    """COMMAND_ACK (#77)."""

    command: int
    result: int


class ParamValue(Message, Protocol):
    """PARAM_VALUE (#22): ``param_id`` is char[16] (str from pymavlink, bytes when built)."""

    param_id: str | bytes
    param_value: float
    param_type: int
    param_count: int
    param_index: int


class ParamRequest(Message, Protocol):
    """PARAM_SET (#23), PARAM_REQUEST_READ (#20), PARAM_REQUEST_LIST (#21): the fields the
    service's parameter protocol reads (not all exist in each)."""

    target_system: int
    target_component: int
    param_id: str | bytes


class MissionCount(Message, Protocol):
    """MISSION_COUNT (#44)."""

    count: int
    mission_type: int


class MissionRequest(Message, Protocol):
    """MISSION_REQUEST_INT (#51) / MISSION_REQUEST (#40)."""

    seq: int
    mission_type: int


class MissionAck(Message, Protocol):
    """MISSION_ACK (#47): ``type`` is a MAV_MISSION_RESULT."""

    type: int
    mission_type: int


class MissionItemMessage(Message, Protocol):
    """MISSION_ITEM_INT (#73) or the legacy MISSION_ITEM (#39): x, y are int32 (degE7 for global
    frames) in the first, float (degrees) in the second; the code converts either way."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float
    mission_type: int


class SetPositionTargetLocalNed(Message, Protocol):
    """SET_POSITION_TARGET_LOCAL_NED (#84) as the service sends it (velocities, yaw rate)."""

    time_boot_ms: int
    coordinate_frame: int
    type_mask: int
    vx: float
    vy: float
    vz: float
    yaw_rate: float
