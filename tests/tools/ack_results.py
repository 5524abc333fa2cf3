"""COMMAND_ACK results of the real autopilots (measured by tests/test_clients_real.py) for a
message id they cannot send (REQUEST_MESSAGE) or stream (SET_MESSAGE_INTERVAL): what our
personalities answer too (tests/test_clients_messages.py)."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

UNKNOWN_ID_RESULT = {"ardupilot": mavlink.MAV_RESULT_FAILED, "px4": mavlink.MAV_RESULT_DENIED}
INTERVAL_UNKNOWN_RESULT = {
    "ardupilot": mavlink.MAV_RESULT_DENIED, "px4": mavlink.MAV_RESULT_FAILED,
}
