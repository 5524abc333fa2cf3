"""The interface between the SITL autopilot core and its protocol servers.

The core (``sitl.autopilot.core``) owns the UDP endpoints, the simulation clock and the MAVLink
encoder (system 1, component 1, MAVLink 2). Protocol servers (mission, parameters, MAVFTP) are
pure state machines: they never touch sockets or wall time. The core hands every received
message addressed to the autopilot (target_system 1 or 0, target_component 1 or 0, or a message
without targets) to each handler in turn until one returns True.

Conventions (kept stable; both sides build on them):

- Messages are pymavlink message objects (``MAVLink_message`` subclasses, e.g.
  ``mavlink.MAVLink_param_value_message(...)``) built by the handler; the core packs them with its
  own encoder, so handlers never set source ids, sequence numbers or signing.
- ``reply`` sends to the endpoint the request came from only; ``send`` (given to ``tick``) sends
  to every endpoint (use it for broadcasts such as PARAM_VALUE after a change, MISSION_CURRENT).
  A handler that must broadcast because of a request queues it and emits it on the next ``tick``,
  which the core calls once per control period (at most 1/control_rate_hz of simulated time
  later).
- ``now_s`` is simulated seconds since SITL boot (the one SITL clock; the same clock stamps
  ``time_boot_ms``). Timeouts and retry timers run on it, never on ``time.monotonic()``.
- Handlers must not raise on malformed input: they answer as the protocol defines (NACK, ACK with
  an error) or ignore the message. Any exception that escapes is a bug in the handler.

Constructor agreement (the core builds the servers like this):

- ``ParamServer(*, bytewise_encoding: bool)`` — PX4 True (PARAM_ENCODE_BYTEWISE), ArduPilot
  False (PARAM_ENCODE_C_CAST). Implements both :class:`MessageHandler` and
  :class:`ParameterRegistry`.
- ``MissionServer(*, home_item: bool)`` — ArduPilot True (seq 0 = home), PX4 False. Implements
  :class:`MessageHandler` and :class:`MissionStore`.
- ``FtpServer()`` in ``sitl.autopilot.ftp`` — answers FILE_TRANSFER_PROTOCOL with NAKs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

from pymavlink.dialects.v20.ardupilotmega import MAVLink_message

from geoavoid_mav.mavlink.mission_items import MissionItem

SendFn = Callable[[MAVLink_message], None]
"""Queue one message for sending (the core packs it as system 1, component 1)."""

ParamChangeFn = Callable[[str, float], None]
"""Called with (name, new value) after a PARAM_SET changed a registered parameter."""


class MessageHandler(Protocol):
    """A protocol server driven by received messages and the simulation clock."""

    def handle(self, msg: MAVLink_message, reply: SendFn, now_s: float) -> bool:
        """Process one received message; return True when it was consumed (stop routing)."""
        ...

    def tick(self, now_s: float, send: SendFn) -> None:
        """Advance timers (retries, pacing, periodic messages) to ``now_s``; ``send`` broadcasts."""
        ...


class ParameterRegistry(Protocol):
    """The core's view of the parameter server: register its own parameters, read them back."""

    def register(
        self,
        name: str,
        default: float,
        *,
        param_type: int,
        min_value: float | None = None,
        max_value: float | None = None,
        on_change: ParamChangeFn | None = None,
    ) -> None:
        """Add a parameter (name <= 16 chars, ``param_type`` a MAV_PARAM_TYPE value)."""
        ...

    def get(self, name: str) -> float:
        """The current value of a registered parameter (KeyError if it was never registered)."""
        ...


class MissionStore(Protocol):
    """The core's view of the mission server."""

    @property
    def items(self) -> tuple[MAVLink_message, ...]:
        """The stored mission, MISSION_ITEM_INT messages verbatim, in seq order."""
        ...

    @property
    def records(self) -> tuple[MissionItem, ...]:
        """The same mission as frozen records."""
        ...

    @property
    def current_seq(self) -> int:
        """The current item's seq (MISSION_CURRENT)."""
        ...

    def item_reached(self, seq: int) -> None:
        """Tell the server the vehicle reached item ``seq`` (it sends MISSION_ITEM_REACHED)."""
        ...

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item; False when it is not a flyable item."""
        ...

    def set_active(self, active: bool) -> None:
        """Whether the vehicle is flying the mission (AUTO / MISSION)."""
        ...
