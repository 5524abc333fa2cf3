"""The SITL autopilot's parameter protocol server (mavlink.io "Parameter Protocol").

A pure state machine behind :class:`sitl.autopilot.handlers.MessageHandler`: it answers
PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET and never touches a socket or the wall
clock. The core registers its own parameters (:class:`sitl.autopilot.handlers.ParameterRegistry`)
and reads them back.

Behaviour, with the autopilot it imitates:

- PARAM_REQUEST_LIST: every parameter once, in registration order, as PARAM_VALUE with
  ``param_count`` = number of parameters and ``param_index`` = 0..count-1, to the requester only,
  paced by a token bucket on the simulation clock (``list_rate_hz``, at most ``list_burst`` in
  one tick) so a ground tool's UDP socket is not flooded. A new request from the same
  (system, component) restarts its list.
- PARAM_REQUEST_READ: ``param_index`` -1 means "by name", any other index reads by index and
  ignores the name (as PX4 and ArduPilot do). Unknown name or index: no PARAM_VALUE (there is no
  error message in the protocol) but a STATUSTEXT warning naming what was asked for, as the
  specification recommends.
- PARAM_SET: the value is decoded with the *stored* type of the parameter (the sender's
  ``param_type`` is not trusted, as on both autopilots). Accepted: stored, ``on_change`` called
  if the value changed, and PARAM_VALUE with the new value broadcast to every endpoint on the
  next tick. Refused (out of [min, max], outside the integer type, not an integer for an integer
  type, NaN/inf, or not representable on the wire): the value is kept, PARAM_VALUE with the old
  value is broadcast all the same (the specification requires an answer either way) and the
  requester gets a STATUSTEXT saying why. Unknown name: nothing changes, no PARAM_VALUE (as
  ArduPilot and PX4 do), a STATUSTEXT warning to the requester.

Integer encoding in the float ``param_value`` field (personality flag ``bytewise_encoding``):

- PX4, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE: the integer's little-endian bytes are the
  float's bytes (an INT32 of 16777217 is sent exactly).
- ArduPilot, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST: the integer is converted to float
  (exact only up to 2**24; 16777217 is sent as 16777216.0).

pymavlink carries ``param_value`` as a Python float, which quiets a signalling-NaN bit pattern;
bytewise integers whose bits are a signalling NaN (INT32 2139095041..2143289343 and
-8388607..-4194305) therefore cannot cross the wire unchanged, and the server refuses them
instead of storing a value it would misreport.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.logsetup import get_logger
from geoavoid_mav.mavlink.messages import float32, statustext
from sitl.autopilot.handlers import ParamChangeFn, SendFn

_log = get_logger("sitl")

PARAM_ID_LEN = 16
"""``param_id`` is char[16]; NUL-terminated only when shorter."""

# MAV_PARAM_TYPE -> (struct code of the little-endian integer, min, max); REAL32 handled apart.
_INTEGER_TYPES: dict[int, tuple[str, int, int]] = {
    mavlink.MAV_PARAM_TYPE_UINT8: ("<B", 0, 0xFF),
    mavlink.MAV_PARAM_TYPE_INT8: ("<b", -0x80, 0x7F),
    mavlink.MAV_PARAM_TYPE_UINT16: ("<H", 0, 0xFFFF),
    mavlink.MAV_PARAM_TYPE_INT16: ("<h", -0x8000, 0x7FFF),
    mavlink.MAV_PARAM_TYPE_UINT32: ("<I", 0, 0xFFFFFFFF),
    mavlink.MAV_PARAM_TYPE_INT32: ("<i", -0x80000000, 0x7FFFFFFF),
}
SUPPORTED_TYPES: frozenset[int] = frozenset({*_INTEGER_TYPES, mavlink.MAV_PARAM_TYPE_REAL32})
_FLOAT32_MAX = 3.4028234663852886e38


@dataclass(frozen=True)
class Parameter:
    """One registered parameter.

    ``value``: the stored value, an int for the integer MAV_PARAM_TYPEs and a float (exactly
    representable in float32) for REAL32; units are the parameter's own (the name says them,
    e.g. GUID_TIMEOUT seconds). ``min_value`` / ``max_value``: inclusive bounds or None.
    ``index``: position in PARAM_REQUEST_LIST order, 0-based.
    """

    name: str
    index: int
    param_type: int
    value: float
    default: float
    min_value: float | None
    max_value: float | None
    on_change: ParamChangeFn | None


class ParamValueError(ValueError):
    """A value the parameter cannot take; the message says why (it goes into a STATUSTEXT)."""


def encode_value(value: float, param_type: int, *, bytewise: bool) -> float:
    """The ``param_value`` float that carries ``value`` of ``param_type`` on the wire."""
    if param_type == mavlink.MAV_PARAM_TYPE_REAL32:
        return float(value)
    if bytewise:
        code = _INTEGER_TYPES[param_type][0]
        raw = struct.pack(code, int(value)).ljust(4, b"\x00")
        return struct.unpack("<f", raw)[0]
    return float(int(value))


def decode_value(wire: float, param_type: int, *, bytewise: bool) -> float:
    """The value a ``param_value`` float carries for a parameter of ``param_type``.

    Raises :class:`ParamValueError` for a float that is no value of the type (NaN, inf, a
    fraction for an integer type in C-cast encoding, out of float32 range); the type's own
    range and the parameter's bounds are checked by the server.
    """
    if param_type == mavlink.MAV_PARAM_TYPE_REAL32:
        if not math.isfinite(wire) or abs(wire) > _FLOAT32_MAX:
            raise ParamValueError(f"{wire!r} is not a finite float32")
        return float(wire)
    code = _INTEGER_TYPES[param_type][0]
    if bytewise:
        raw = struct.pack("<f", wire)
        return struct.unpack(code, raw[: struct.calcsize(code)])[0]
    if not math.isfinite(wire) or not float(wire).is_integer():
        raise ParamValueError(f"{wire!r} is not an integer")
    return int(wire)


def _param_id_bytes(name: str) -> bytes:
    return name.encode("ascii")


@dataclass(frozen=True)
class _ListStream:
    """A PARAM_REQUEST_LIST being answered: the next index to send and where to send it."""

    reply: SendFn
    next_index: int


class ParamServer:
    """Parameter protocol server; implements ``MessageHandler`` and ``ParameterRegistry``.

    ``bytewise_encoding``: True for PX4 (PARAM_ENCODE_BYTEWISE), False for ArduPilot
    (PARAM_ENCODE_C_CAST). ``list_rate_hz``: PARAM_VALUEs per simulated second while answering
    PARAM_REQUEST_LIST; ``list_burst``: at most this many in one tick.
    """

    def __init__(
        self,
        *,
        bytewise_encoding: bool,
        list_rate_hz: float = 200.0,
        list_burst: int = 10,
    ) -> None:
        if not (list_rate_hz > 0.0 and math.isfinite(list_rate_hz)):
            raise ValueError(f"list_rate_hz: expected a positive number, got {list_rate_hz!r}")
        if list_burst < 1:
            raise ValueError(f"list_burst: expected >= 1, got {list_burst!r}")
        self.bytewise_encoding = bytewise_encoding
        self.list_rate_hz = float(list_rate_hz)
        self.list_burst = int(list_burst)
        self._params: dict[str, Parameter] = {}
        self._order: list[str] = []
        self._streams: dict[tuple[int, int], _ListStream] = {}
        self._broadcast: list[str] = []
        self._tokens = float(list_burst)
        self._last_tick_s: float | None = None

    # --- ParameterRegistry -------------------------------------------------------------------

    @property
    def capability_flag(self) -> int:
        """The AUTOPILOT_VERSION.capabilities bit for this server's integer encoding."""
        if self.bytewise_encoding:
            return mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        return mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        """All registered parameters in index order."""
        return tuple(self._params[name] for name in self._order)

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
        """Add a parameter; register all before the first PARAM_REQUEST_LIST (indices are
        positions in registration order and the protocol assumes the set never changes)."""
        if not name or len(name) > PARAM_ID_LEN or not name.isascii() or "\x00" in name:
            raise ValueError(f"parameter name {name!r}: expected 1..16 ASCII characters")
        if name in self._params:
            raise ValueError(f"parameter {name!r} is already registered")
        if param_type not in SUPPORTED_TYPES:
            raise ValueError(f"parameter {name}: unsupported MAV_PARAM_TYPE {param_type}")
        draft = Parameter(
            name=name,
            index=len(self._order),
            param_type=param_type,
            value=0.0,
            default=default,
            min_value=min_value,
            max_value=max_value,
            on_change=on_change,
        )
        try:
            value = self._checked(draft, default)
        except ParamValueError as error:
            raise ValueError(f"parameter {name}: default {default!r}: {error}") from None
        self._params[name] = replace(draft, value=value, default=value)
        self._order.append(name)

    def get(self, name: str) -> float:
        """The current value (int for integer types); KeyError if never registered."""
        return self._params[name].value

    def set(self, name: str, value: float) -> None:
        """Set a parameter from inside the autopilot (same checks as PARAM_SET; ValueError when
        refused). PARAM_VALUE is broadcast on the next tick; ``on_change`` is called."""
        param = self._params[name]
        try:
            new_value = self._checked(param, value)
        except ParamValueError as error:
            raise ValueError(f"parameter {name}: {error}") from None
        self._store(param, new_value)

    # --- MessageHandler ----------------------------------------------------------------------

    def handle(self, msg: mavlink.MAVLink_message, reply: SendFn, now_s: float) -> bool:  # noqa: ARG002
        msg_id = msg.get_msgId()
        if msg_id == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            if self._order:
                key = (msg.get_srcSystem(), msg.get_srcComponent())
                self._streams[key] = _ListStream(reply=reply, next_index=0)
            return True
        if msg_id == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            self._handle_read(msg, reply)
            return True
        if msg_id == mavlink.MAVLINK_MSG_ID_PARAM_SET:
            self._handle_set(msg, reply)
            return True
        return False

    def tick(self, now_s: float, send: SendFn) -> None:
        for name in self._broadcast:
            send(self._value_message(self._params[name]))
        self._broadcast.clear()
        if self._last_tick_s is not None and now_s > self._last_tick_s:
            self._tokens = min(
                float(self.list_burst),
                self._tokens + (now_s - self._last_tick_s) * self.list_rate_hz,
            )
        self._last_tick_s = now_s
        # Round-robin over the open lists so two ground tools share the budget.
        while self._streams and self._tokens >= 1.0:
            for key in list(self._streams):
                stream = self._streams[key]
                stream.reply(self._value_message(self._params[self._order[stream.next_index]]))
                self._tokens -= 1.0
                if stream.next_index + 1 >= len(self._order):
                    del self._streams[key]
                else:
                    self._streams[key] = replace(stream, next_index=stream.next_index + 1)
                if self._tokens < 1.0:
                    break

    @property
    def list_in_progress(self) -> bool:
        """True while some PARAM_REQUEST_LIST is still being answered."""
        return bool(self._streams)

    # --- internals ---------------------------------------------------------------------------

    def _value_message(self, param: Parameter) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_param_value_message(
            _param_id_bytes(param.name),
            encode_value(param.value, param.param_type, bytewise=self.bytewise_encoding),
            param.param_type,
            len(self._order),
            param.index,
        )

    def _handle_read(self, msg: mavlink.MAVLink_message, reply: SendFn) -> None:
        index = int(msg.param_index)
        if index == -1:
            param = self._params.get(str(msg.param_id))
            if param is None:
                reply(statustext(f"unknown parameter {str(msg.param_id)[:PARAM_ID_LEN]}",
                                 mavlink.MAV_SEVERITY_WARNING))
                return
        elif 0 <= index < len(self._order):
            param = self._params[self._order[index]]
        else:
            reply(statustext(f"no parameter with index {index}", mavlink.MAV_SEVERITY_WARNING))
            return
        reply(self._value_message(param))

    def _handle_set(self, msg: mavlink.MAVLink_message, reply: SendFn) -> None:
        name = str(msg.param_id)
        param = self._params.get(name)
        if param is None:
            reply(statustext(f"PARAM_SET: unknown parameter {name[:PARAM_ID_LEN]}",
                             mavlink.MAV_SEVERITY_WARNING))
            return
        try:
            wire_value = decode_value(
                float(msg.param_value), param.param_type, bytewise=self.bytewise_encoding
            )
            new_value = self._checked(param, wire_value)
        except ParamValueError as error:
            reply(statustext(f"{name} refused: {error}", mavlink.MAV_SEVERITY_WARNING))
            self._queue_broadcast(name)
            return
        self._store(param, new_value)

    def _checked(self, param: Parameter, value: float) -> float:
        """``value`` as ``param`` would store it, or :class:`ParamValueError`."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParamValueError(f"{value!r} is not a number")
        if param.param_type == mavlink.MAV_PARAM_TYPE_REAL32:
            if not math.isfinite(value):
                raise ParamValueError(f"{value!r} is not finite")
            stored: float = float32(float(value))
        else:
            if isinstance(value, float) and (not math.isfinite(value) or not value.is_integer()):
                raise ParamValueError(f"{value!r} is not an integer")
            stored = int(value)
            _, lo, hi = _INTEGER_TYPES[param.param_type]
            if not lo <= stored <= hi:
                raise ParamValueError(f"{stored} is outside the type's range {lo}..{hi}")
        if param.min_value is not None and stored < param.min_value:
            raise ParamValueError(f"{stored:g} < min {param.min_value:g}")
        if param.max_value is not None and stored > param.max_value:
            raise ParamValueError(f"{stored:g} > max {param.max_value:g}")
        if self.bytewise_encoding and param.param_type != mavlink.MAV_PARAM_TYPE_REAL32:
            wire = encode_value(stored, param.param_type, bytewise=True)
            if decode_value(wire, param.param_type, bytewise=True) != stored:
                raise ParamValueError(f"{stored} cannot be sent bytewise through a float")
        return stored

    def _store(self, param: Parameter, value: float) -> None:
        changed = value != param.value
        self._params[param.name] = replace(param, value=value)
        self._queue_broadcast(param.name)
        if changed:
            _log.info("parameter %s = %g (was %g)", param.name, value, param.value)
            if param.on_change is not None:
                param.on_change(param.name, value)

    def _queue_broadcast(self, name: str) -> None:
        if name not in self._broadcast:
            self._broadcast.append(name)
