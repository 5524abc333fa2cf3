"""The message Protocols of geoavoid_mav/mavlink/typed.py against pymavlink's own messages.

mypy takes the Protocols on trust (pymavlink has no types), so a field misspelt there would be
type-checked code reading an attribute no message has. Here every declared field is looked up
in the field list pymavlink generated from the MAVLink XML, and every declared method on the
message base class.
"""

from __future__ import annotations

import typing

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink import typed

pytestmark = [pytest.mark.unit]

#: Each Protocol with the message types it describes (all must have every declared field).
PROTOCOL_MESSAGES: dict[type, tuple[str, ...]] = {
    typed.Heartbeat: ("HEARTBEAT",),
    typed.LocalPositionNed: ("LOCAL_POSITION_NED",),
    typed.Attitude: ("ATTITUDE",),
    typed.GlobalPositionInt: ("GLOBAL_POSITION_INT",),
    typed.GpsGlobalOrigin: ("GPS_GLOBAL_ORIGIN",),
    typed.HomePosition: ("HOME_POSITION",),
    typed.EstimatorStatus: ("ESTIMATOR_STATUS",),
    typed.ObstacleDistance: ("OBSTACLE_DISTANCE",),
    typed.DistanceSensor: ("DISTANCE_SENSOR",),
    typed.CommandLong: ("COMMAND_LONG",),
    typed.CommandAck: ("COMMAND_ACK",),
    typed.ParamValue: ("PARAM_VALUE",),
    typed.ParamRequest: ("PARAM_SET", "PARAM_REQUEST_READ"),
    typed.MissionCount: ("MISSION_COUNT",),
    typed.MissionRequest: ("MISSION_REQUEST_INT", "MISSION_REQUEST"),
    typed.MissionAck: ("MISSION_ACK",),
    typed.MissionItemMessage: ("MISSION_ITEM_INT", "MISSION_ITEM"),
    typed.SetPositionTargetLocalNed: ("SET_POSITION_TARGET_LOCAL_NED",),
}


def _declared_fields(protocol: type) -> set[str]:
    """The fields a Protocol declares itself (not the methods of typed.Message)."""
    return set(typing.get_type_hints(protocol)) - set(typing.get_type_hints(typed.Message))


def _pymavlink_fields(name: str) -> set[str]:
    msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
    return set(mavlink.mavlink_map[msg_id].fieldnames)


def test_every_message_protocol_of_typed_is_checked_here() -> None:
    protocols = {
        obj for obj in vars(typed).values()
        # Protocols refuse issubclass(); the MRO says which derive from Message.
        if isinstance(obj, type) and typed.Message in obj.__mro__ and obj is not typed.Message
    }
    assert protocols == set(PROTOCOL_MESSAGES)


@pytest.mark.parametrize("protocol", list(PROTOCOL_MESSAGES), ids=lambda p: p.__name__)
def test_declared_fields_exist_in_the_pymavlink_messages(protocol: type) -> None:
    declared = _declared_fields(protocol)
    assert declared, f"{protocol.__name__} declares no field"
    for name in PROTOCOL_MESSAGES[protocol]:
        missing = declared - _pymavlink_fields(name)
        assert missing == set(), f"{protocol.__name__}: {name} has no {sorted(missing)}"


def test_message_methods_exist_on_pymavlink_messages() -> None:
    methods = {
        name for name, value in vars(typed.Message).items()
        if callable(value) and not name.startswith("_")
    }
    assert methods == {"get_type", "get_srcSystem", "get_srcComponent", "get_msgId", "pack"}
    msg = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    for name in methods:
        assert callable(getattr(msg, name)), name
