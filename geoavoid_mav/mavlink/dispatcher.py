"""Route received messages: latest value, staleness on two clocks, rates, validity, source.

Two clocks, kept apart on purpose:

- the **autopilot clock** ``autopilot_time_s``: ``time_boot_ms`` of the newest
  LOCAL_POSITION_NED or ATTITUDE (the simulation clock of the SITL, the boot clock of a real
  autopilot). Guidance runs on it, so a flight is the same in lockstep and in real time.
- the **wall clock** (``time.monotonic`` of the caller, passed in as ``now_wall_s``): when a
  message was received. Link-loss and staleness failsafes need it, because the autopilot clock
  stops when the autopilot (or its link) does.

Source filtering: telemetry is taken only from the vehicle's system; from its autopilot
component, except the sensor messages in :data:`SENSOR_TYPES`, which any component of the
vehicle may send (a companion rangefinder, an obstacle sensor). Messages addressed to this
node (``target_system``/``target_component`` equal to ours, or 0 = broadcast) are delivered
from any source: a ground station's COMMAND_LONG to component 191 arrives through the autopilot's
routing with the ground's system id.

Validity: position and attitude messages with NaN/inf fields or values out of range are
dropped before any subscriber sees them and counted per (type, reason) in ``invalid_counts``.

Liveness: every valid message from the pinned autopilot (the vehicle's system, the autopilot
component) refreshes :meth:`Dispatcher.link_age_s`, whatever its type, out-of-order ones
included: on a lossy radio two lost HEARTBEATs in a row are common while positions still
arrive at 50 Hz, so the link is judged by its traffic, not by one message.

Order: a message of :data:`ORDERED_TYPES` whose own stamp (``time_boot_ms`` / ``time_usec``)
is older than the newest of its kind from the same sender is dropped and counted in
``out_of_order_counts`` (a radio or a busy network reorders datagrams: feeding it on would run
guidance and perception backwards); a LOCAL_POSITION_NED or ATTITUDE with the same stamp is a
duplicate and dropped too. A stamp more than ``_JUMP_S`` away from its stream's newest, either
way, is held as a *candidate*: only when ``_JUMP_CONFIRM`` messages of that stream in a row
continue it, with none of the old run between them, is the jump taken. Forward, that is the
stream back after a cut; backward on a position or attitude stream, an autopilot reboot (its
clock restarts: ``clock_resets``, every stream's newest stamp forgotten). So one datagram
delayed by seconds is dropped, never taken for a reboot, and one corrupt or forged message
stamped far ahead cannot make every true one after it look old.
"""

from __future__ import annotations

import collections
import itertools
import math
import statistics
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Literal, cast, overload

from geoavoid_mav.mavlink.messages import (
    AUTOPILOT_COMPONENT_ID,
    SERVICE_COMPONENT_ID,
    SYSTEM_ID,
    target_of,
)
from geoavoid_mav.mavlink.typed import (
    Attitude,
    EstimatorStatus,
    GlobalPositionInt,
    GpsGlobalOrigin,
    Heartbeat,
    HomePosition,
    LocalPositionNed,
    Message,
    ObstacleDistance,
)

Callback = Callable[[Message], None]

#: Sensor messages accepted from any component of the vehicle's system.
SENSOR_TYPES: frozenset[str] = frozenset({"OBSTACLE_DISTANCE", "DISTANCE_SENSOR"})

#: Messages whose time_boot_ms defines the autopilot clock.
CLOCK_TYPES: frozenset[str] = frozenset({"LOCAL_POSITION_NED", "ATTITUDE"})

#: Wildcard for :meth:`Dispatcher.subscribe`.
ALL = "*"

#: Stamped messages that are dropped when older than the newest of their kind (module
#: docstring), with the field of their stamp.
ORDERED_TYPES: frozenset[str] = frozenset(
    {"LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "OBSTACLE_DISTANCE",
     "DISTANCE_SENSOR"}
)

# A stamp this far from its stream's newest is a jump (a cut, a reboot, a corrupt field), not
# reordering (which moves datagrams by a jitter, tens to hundreds of milliseconds) ...
_JUMP_S = 2.0
# ... taken once this many messages of the stream in a row continue it.
_JUMP_CONFIRM = 3

# Bounds of plausible values: beyond them a field is corrupt, whatever the vehicle does.
_MAX_LOCAL_POSITION_M = 1.0e6
_MAX_SPEED_MPS = 200.0
_MAX_ANGLE_RAD = math.pi + 1e-3
_MAX_RATE_RAD_S = 100.0


class Clock(Enum):
    """Which clock a rate or age is measured on."""

    WALL = "wall"
    AUTOPILOT = "autopilot"


def _non_finite(msg: Message, fields: tuple[str, ...]) -> str | None:
    for name in fields:
        if not math.isfinite(float(getattr(msg, name))):
            return f"{name} not finite"
    return None


def _check_local_position(msg: Message) -> str | None:
    reason = _non_finite(msg, ("x", "y", "z", "vx", "vy", "vz"))
    if reason is not None:
        return reason
    for name in ("x", "y", "z"):
        if abs(float(getattr(msg, name))) > _MAX_LOCAL_POSITION_M:
            return f"{name} out of range"
    for name in ("vx", "vy", "vz"):
        if abs(float(getattr(msg, name))) > _MAX_SPEED_MPS:
            return f"{name} out of range"
    return None


def _check_attitude(msg: Message) -> str | None:
    reason = _non_finite(msg, ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"))
    if reason is not None:
        return reason
    for name in ("roll", "pitch", "yaw"):
        if abs(float(getattr(msg, name))) > _MAX_ANGLE_RAD:
            return f"{name} out of range"
    for name in ("rollspeed", "pitchspeed", "yawspeed"):
        if abs(float(getattr(msg, name))) > _MAX_RATE_RAD_S:
            return f"{name} out of range"
    return None


def _check_global_position(msg: Message) -> str | None:
    msg = cast(GlobalPositionInt, msg)  # _VALIDATORS calls it for this type only
    if not -900_000_000 <= int(msg.lat) <= 900_000_000:
        return "lat out of range"
    if not -1_800_000_000 <= int(msg.lon) <= 1_800_000_000:
        return "lon out of range"
    return None


def _check_obstacle_distance(msg: Message) -> str | None:
    msg = cast(ObstacleDistance, msg)  # _VALIDATORS calls it for this type only
    if int(msg.max_distance) <= int(msg.min_distance):
        return "max_distance <= min_distance"
    increment = float(msg.increment_f) if msg.increment_f else float(msg.increment)
    if not math.isfinite(increment) or increment <= 0.0:
        return "increment not positive"
    if not math.isfinite(float(msg.angle_offset)):
        return "angle_offset not finite"
    return None


_VALIDATORS: dict[str, Callable[[Message], str | None]] = {
    "LOCAL_POSITION_NED": _check_local_position,
    "ATTITUDE": _check_attitude,
    "GLOBAL_POSITION_INT": _check_global_position,
    "OBSTACLE_DISTANCE": _check_obstacle_distance,
}


def message_stamp_s(msg: Message) -> float | None:
    """The message's own autopilot-clock time stamp in seconds (time_boot_ms or time_usec)."""
    if hasattr(msg, "time_boot_ms"):
        return int(msg.time_boot_ms) / 1000.0
    if hasattr(msg, "time_usec"):
        return int(msg.time_usec) / 1e6
    return None


@dataclass(frozen=True)
class Received:
    """The newest accepted message of one type.

    Fields:
        msg: the message.
        wall_s: wall-clock receipt time (the caller's ``now_wall_s``, seconds, monotonic).
        autopilot_s: its own stamp (time_boot_ms / time_usec, seconds of autopilot clock), or
            for unstamped messages the autopilot clock when it arrived; NaN if unknown.
    """

    msg: Message
    wall_s: float
    autopilot_s: float


class Dispatcher:
    """Feed it every received message with :meth:`handle`; read latest values, ages, rates.

    Subscribers are called synchronously from :meth:`handle` in subscription order; their
    exceptions propagate (a bug should show, not be swallowed).
    """

    def __init__(
        self,
        *,
        vehicle_system: int = SYSTEM_ID,
        autopilot_component: int = AUTOPILOT_COMPONENT_ID,
        own_system: int = SYSTEM_ID,
        own_component: int = SERVICE_COMPONENT_ID,
        rate_window_s: float = 2.0,
    ) -> None:
        self.vehicle_system = vehicle_system
        self.autopilot_component = autopilot_component
        self.own_system = own_system
        self.own_component = own_component
        self._rate_window_s = rate_window_s
        self._subscribers: dict[str, list[Callback]] = collections.defaultdict(list)
        self._latest: dict[str, Received] = {}
        self._arrivals: dict[str, collections.deque[tuple[float, float]]] = {}
        self._invalid: collections.Counter[tuple[str, str]] = collections.Counter()
        self._foreign: collections.Counter[str] = collections.Counter()
        self._accepted: collections.Counter[str] = collections.Counter()
        self._autopilot_time_s = math.nan
        self._clock_resets = 0
        self._autopilot_wall_s = -math.inf
        #: newest stamp (s) per ordered stream: (type, system, component, sensor id)
        self._newest_stamp: dict[tuple[str, int, int, int], float] = {}
        self._out_of_order: collections.Counter[str] = collections.Counter()
        #: per stream, the stamps of a jump not yet confirmed
        self._jump_candidates: dict[tuple[str, int, int, int], list[float]] = {}
        self._jumping = False  # the last message dropped was held as a jump candidate

    # ------------------------------------------------------------------ wiring

    def subscribe(self, msg_type: str, callback: Callback) -> None:
        """Call ``callback(msg)`` for each accepted message of ``msg_type`` (``"*"``: all)."""
        self._subscribers[msg_type].append(callback)

    def handle(self, msg: Message, now_wall_s: float) -> bool:
        """Filter, validate, record and deliver one message; True if it was accepted."""
        kind = msg.get_type()
        if not self._from_allowed_source(msg, kind):
            self._foreign[kind] += 1
            return False
        validator = _VALIDATORS.get(kind)
        if validator is not None:
            reason = validator(msg)
            if reason is not None:
                self._invalid[(kind, reason)] += 1
                return False
        if (msg.get_srcSystem() == self.vehicle_system
                and msg.get_srcComponent() == self.autopilot_component):
            self._autopilot_wall_s = now_wall_s  # liveness: any valid message of the autopilot
        stamp_s = message_stamp_s(msg)
        if stamp_s is not None and kind in ORDERED_TYPES and not self._in_order(msg, kind, stamp_s):
            if not self._jumping:
                # Late, but it came: it counts for the rates (its stamp says when it was sent).
                self._arrival(kind, now_wall_s, stamp_s)
            return False
        clock = self._autopilot_time_s
        if kind in CLOCK_TYPES and stamp_s is not None and (math.isnan(clock) or stamp_s > clock):
            self._autopilot_time_s = stamp_s
        autopilot_s = stamp_s if stamp_s is not None else self._autopilot_time_s
        self._latest[kind] = Received(msg, now_wall_s, autopilot_s)
        self._arrival(kind, now_wall_s, autopilot_s)
        self._accepted[kind] += 1
        for callback in self._subscribers.get(kind, ()):
            callback(msg)
        for callback in self._subscribers.get(ALL, ()):
            callback(msg)
        return True

    def _arrival(self, kind: str, wall_s: float, autopilot_s: float) -> None:
        arrivals = self._arrivals.get(kind)
        if arrivals is None:
            arrivals = collections.deque(maxlen=512)
            self._arrivals[kind] = arrivals
        arrivals.append((wall_s, autopilot_s))

    def handle_all(self, msgs: list[Message], now_wall_s: float) -> int:
        """:meth:`handle` each; returns how many were accepted."""
        return sum(self.handle(msg, now_wall_s) for msg in msgs)

    def _from_allowed_source(self, msg: Message, kind: str) -> bool:
        target_system, target_component = target_of(msg)
        if (
            hasattr(msg, "target_system")
            and target_system in (0, self.own_system)
            and target_component in (0, self.own_component)
        ):
            return True
        if msg.get_srcSystem() != self.vehicle_system:
            return False
        if kind in SENSOR_TYPES:
            return True
        return msg.get_srcComponent() == self.autopilot_component

    def _in_order(self, msg: Message, kind: str, stamp_s: float) -> bool:
        """Whether a stamped message is newer than the newest of its stream (module docstring:
        older ones and clock duplicates are counted and dropped; jumps wait for confirmation)."""
        self._jumping = False
        sensor = int(getattr(msg, "id", 0)) if kind == "DISTANCE_SENSOR" else 0
        key = (kind, msg.get_srcSystem(), msg.get_srcComponent(), sensor)
        newest = self._newest_stamp.get(key)
        if newest is None:
            self._newest_stamp[key] = stamp_s
            return True
        if abs(stamp_s - newest) > _JUMP_S:
            return self._jump(key, kind, msg, stamp_s, backwards=stamp_s < newest)
        self._jump_candidates.pop(key, None)  # the stream goes on: no jump
        clock = kind in CLOCK_TYPES
        if stamp_s < newest or (clock and stamp_s == newest):
            self._out_of_order[kind] += 1
            return False
        self._newest_stamp[key] = stamp_s
        return True

    def _jump(
        self, key: tuple[str, int, int, int], kind: str, msg: Message, stamp_s: float,
        *, backwards: bool,
    ) -> bool:
        """A stamp far from its stream's newest: taken once confirmed, else dropped."""
        candidate = self._jump_candidates.setdefault(key, [])
        if candidate and not candidate[-1] <= stamp_s <= candidate[-1] + _JUMP_S:
            candidate.clear()  # not a continuing run: a stray datagram, start again
        candidate.append(stamp_s)
        if len(candidate) < _JUMP_CONFIRM:
            self._jumping = True
            self._out_of_order[f"{kind} jump"] += 1
            return False
        self._jump_candidates.pop(key, None)
        if backwards and kind in CLOCK_TYPES and msg.get_srcSystem() == self.vehicle_system:
            # The autopilot rebooted (or time_boot_ms wrapped): its clock starts again.
            self._autopilot_time_s = math.nan
            self._clock_resets += 1
            self._newest_stamp.clear()
            self._jump_candidates.clear()
            for arrivals in self._arrivals.values():
                arrivals.clear()
        self._newest_stamp[key] = stamp_s
        return True

    # ------------------------------------------------------------------ reading

    @property
    def autopilot_time_s(self) -> float:
        """time_boot_ms of the newest LOCAL_POSITION_NED/ATTITUDE, seconds (NaN before any)."""
        return self._autopilot_time_s

    @property
    def clock_resets(self) -> int:
        """How often the autopilot clock jumped back (autopilot reboots)."""
        return self._clock_resets

    def link_age_s(self, now_wall_s: float) -> float:
        """Wall seconds since the newest valid message of the pinned autopilot (inf if none)."""
        return now_wall_s - self._autopilot_wall_s

    @property
    def out_of_order_counts(self) -> dict[str, int]:
        """Messages dropped per type for arriving older than the newest of their stream
        (``<type> jump``: far from it, held as a jump candidate and dropped)."""
        return dict(self._out_of_order)

    @property
    def out_of_order_total(self) -> int:
        return sum(self._out_of_order.values())

    # The message types the code reads fields of, typed by name (geoavoid_mav/mavlink/typed.py):
    # the dispatcher keys the newest message by its get_type(), so the name is its type.
    @overload
    def latest(self, msg_type: Literal["HEARTBEAT"]) -> Heartbeat | None: ...
    @overload
    def latest(self, msg_type: Literal["LOCAL_POSITION_NED"]) -> LocalPositionNed | None: ...
    @overload
    def latest(self, msg_type: Literal["ATTITUDE"]) -> Attitude | None: ...
    @overload
    def latest(self, msg_type: Literal["GLOBAL_POSITION_INT"]) -> GlobalPositionInt | None: ...
    @overload
    def latest(self, msg_type: Literal["HOME_POSITION"]) -> HomePosition | None: ...
    @overload
    def latest(self, msg_type: Literal["GPS_GLOBAL_ORIGIN"]) -> GpsGlobalOrigin | None: ...
    @overload
    def latest(self, msg_type: Literal["ESTIMATOR_STATUS"]) -> EstimatorStatus | None: ...
    @overload
    def latest(self, msg_type: str) -> Message | None: ...

    def latest(self, msg_type: str) -> Message | None:
        """The newest accepted message of a type, or None."""
        entry = self._latest.get(msg_type)
        return None if entry is None else entry.msg

    def received(self, msg_type: str) -> Received | None:
        """The newest accepted message of a type with its receipt times, or None."""
        return self._latest.get(msg_type)

    def age_s(self, msg_type: str, now_wall_s: float) -> float:
        """Wall-clock seconds since the newest accepted message of a type (inf if none)."""
        entry = self._latest.get(msg_type)
        return math.inf if entry is None else now_wall_s - entry.wall_s

    def autopilot_age_s(self, msg_type: str) -> float:
        """Autopilot-clock seconds between the newest message of a type and the clock now.

        inf if there is none or the clock is unknown; stamps ahead of the clock count as 0.
        """
        entry = self._latest.get(msg_type)
        if entry is None or math.isnan(entry.autopilot_s) or math.isnan(self._autopilot_time_s):
            return math.inf
        return max(0.0, self._autopilot_time_s - entry.autopilot_s)

    def rate_hz(self, msg_type: str, clock: Clock = Clock.WALL) -> float:
        """Arrival rate over the last ``rate_window_s`` of the chosen clock (0 if < 2 samples).

        On the autopilot clock the message's own stamps are used, so in lockstep the figure is
        the simulated rate whatever the wall-clock speed.
        """
        arrivals = self._arrivals.get(msg_type)
        if not arrivals or len(arrivals) < 2:
            return 0.0
        index = 0 if clock is Clock.WALL else 1
        newest = arrivals[-1][index]
        if math.isnan(newest):
            return 0.0
        count = 0
        oldest = newest
        for sample in reversed(arrivals):
            t = sample[index]
            if math.isnan(t) or newest - t > self._rate_window_s:
                break
            oldest = t
            count += 1
        span = newest - oldest
        return (count - 1) / span if count >= 2 and span > 0.0 else 0.0

    def sent_rate_hz(self, msg_type: str) -> float:
        """The rate the autopilot sends a stamped type at: 1 / the median spacing of the stamps
        received over the last ``rate_window_s`` of its clock (0 if fewer than 2). A lossy
        link leaves gaps of two or three periods but the median stays one period while under
        half the messages are lost, so loss on the link is not taken for a slow stream (the
        freshness limits judge the link)."""
        arrivals = self._arrivals.get(msg_type)
        if not arrivals or len(arrivals) < 2:
            return 0.0
        newest = arrivals[-1][1]
        if math.isnan(newest):
            return 0.0
        stamps = sorted({t for _, t in arrivals if newest - t <= self._rate_window_s})
        if len(stamps) < 2:
            return 0.0
        median = statistics.median(b - a for a, b in itertools.pairwise(stamps))
        return 1.0 / median if median > 0.0 else 0.0

    def rate_problems(
        self, expected_hz: Mapping[str, float], *, tolerance: float = 0.2,
        clock: Clock = Clock.AUTOPILOT,
    ) -> tuple[str, ...]:
        """Check that each type comes at its rate within ``tolerance`` (fraction, below only):
        on the autopilot clock the rate it is sent at (:meth:`sent_rate_hz`), on the wall clock
        the arrival rate (:meth:`rate_hz`).

        Returns one line per shortfall (``LOCAL_POSITION_NED: 12.0 Hz, expected 50 Hz``);
        empty when all is well. Faster than asked is fine.
        """
        problems: list[str] = []
        for msg_type, want_hz in expected_hz.items():
            if clock is Clock.AUTOPILOT:
                have_hz = self.sent_rate_hz(msg_type)
            else:
                have_hz = self.rate_hz(msg_type, clock)
            if have_hz < want_hz * (1.0 - tolerance):
                problems.append(f"{msg_type}: {have_hz:.1f} Hz, expected {want_hz:g} Hz")
        return tuple(problems)

    @property
    def invalid_counts(self) -> dict[tuple[str, str], int]:
        """Dropped invalid messages per (type, reason)."""
        return dict(self._invalid)

    @property
    def invalid_total(self) -> int:
        return sum(self._invalid.values())

    @property
    def foreign_counts(self) -> dict[str, int]:
        """Messages dropped per type because their source was not the vehicle."""
        return dict(self._foreign)

    def count(self, msg_type: str) -> int:
        """Accepted messages of a type so far."""
        return self._accepted[msg_type]
