"""What the service tells the ground.

- :class:`Announcer`: one STATUSTEXT, the systemd status and one log line (same level) per
  event, and the event list of the stats line;
- :class:`Telemetry`: the GA_TLM_HZ gate of the periodic values below;

- STATUSTEXT on every state change (``geoavoid: FLYING``, ``geoavoid: STOPPED (position
  stale)``), severity by kind;
- NAMED_VALUE_FLOAT at ``GA_TLM_HZ`` (default 2 Hz of autopilot time, never per setpoint)
  for the tracking errors ``e1``, ``e2``, ``e3`` (Eq. 7) and, while an obstacle governs, its
  ``D_t`` (Eq. 10), ``alpha`` (Eq. 17), ``beta`` (Eq. 15), ``e`` (Eq. 24) — names at most 10
  characters (the field is char[10]);
- NAMED_VALUE_FLOAT ``GA_PHASE`` (:func:`phase_answer`): the phase's number
  (:data:`PHASE_NUMBERS`) at ``GA_TLM_HZ`` and at once on a change while no setpoint streams;
  with ``lockstep_answer`` (a lockstep simulator, docs/sitl.md) it answers every
  LOCAL_POSITION_NED instead, stamped with its time_boot_ms;
- NAMED_VALUE_FLOAT ``GA_STOP`` (:func:`stop_answer`) with each phase change: the stop
  reason's number (:data:`STOP_NUMBERS`: NONE 0 ... NO_PROGRESS 14), so a ground tool tells
  a deadlock (no progress) from a blocked target without parsing text.
"""

from __future__ import annotations

import math
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.guidance import Diagnostics
from geoavoid_mav.logsetup import get_logger
from geoavoid_mav.mavlink.messages import PHASE_ANSWER_NAME, statustext
from geoavoid_mav.service.machine import Phase, StopReason

NAMED_VALUE_MAX_LEN = 10
_log = get_logger("serve")

#: NAMED_VALUE_FLOAT names, in the order they are sent, and the Diagnostics field of each.
NAMED_VALUES: tuple[tuple[str, str], ...] = (
    ("D_t", "d_m"),
    ("alpha", "alpha_rad"),
    ("beta", "beta_rad"),
    ("e", "e_rad"),
    ("e1", "e1_m"),
    ("e2", "e2_m"),
    ("e3", "e3_rad"),
)
assert all(len(name) <= NAMED_VALUE_MAX_LEN for name, _ in NAMED_VALUES)  # table constant


#: GA_PHASE values: the phases in their declaration order (IDLE 0, LOADING 1 ... STOOD_DOWN 11,
#: HELD 12, RESUMING 13).
PHASE_NUMBERS: dict[Phase, int] = {phase: i for i, phase in enumerate(Phase)}


def _named_value(time_boot_ms: int, name: str, value: float) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_named_value_float_message(
        time_boot_ms=int(time_boot_ms) & 0xFFFFFFFF, name=name.encode("ascii"), value=value
    )


def phase_answer(time_boot_ms: int, phase: Phase) -> mavlink.MAVLink_message:
    """GA_PHASE stamped with the answered LOCAL_POSITION_NED's time_boot_ms (autopilot ms)."""
    return _named_value(time_boot_ms, PHASE_ANSWER_NAME, float(PHASE_NUMBERS[phase]))


#: NAMED_VALUE_FLOAT.name of the stop reason sent with each phase change.
STOP_ANSWER_NAME = "GA_STOP"
#: GA_STOP values: the stop reasons in their declaration order (NONE 0, ARRIVED 1, ...).
STOP_NUMBERS: dict[StopReason, int] = {reason: i for i, reason in enumerate(StopReason)}


def stop_answer(time_boot_ms: int, reason: StopReason) -> mavlink.MAVLink_message:
    """GA_STOP = the number of ``reason`` (autopilot ms of the phase change)."""
    return _named_value(time_boot_ms, STOP_ANSWER_NAME, float(STOP_NUMBERS[reason]))


#: the quantities of the governing obstacle: sent only while one governs (the budget)
OBSTACLE_VALUES: frozenset[str] = frozenset({"D_t", "alpha", "beta", "e"})


def named_values(
    time_boot_ms: int, diagnostics: Diagnostics, *, governed_before: bool = False
) -> list[mavlink.MAVLink_message]:
    """NAMED_VALUE_FLOAT messages for vehicle 0 of ``diagnostics`` (NaN-free by contract):
    the tracking errors always, the obstacle's quantities only while an obstacle governs (with
    none they carry nothing, and the link budget of GA_TLM_HZ is worth more). The first sample
    after an obstacle stopped governing (``governed_before``) carries ``D_t`` = 0 once, so a
    ground tool holding the last value sees the episode end."""
    out: list[mavlink.MAVLink_message] = []
    governed = bool(diagnostics.obstacle_valid[0])
    if governed_before and not governed:
        out.append(_named_value(time_boot_ms, "D_t", 0.0))
    for name, field in NAMED_VALUES:
        if name in OBSTACLE_VALUES and not governed:
            continue
        value = float(getattr(diagnostics, field)[0])
        if not math.isfinite(value):
            value = 0.0
        out.append(_named_value(time_boot_ms, name, value))
    return out


#: STATUSTEXT severity -> logging level of the same line in the journal
_LOG_LEVEL_OF_SEVERITY: dict[int, int] = {
    mavlink.MAV_SEVERITY_EMERGENCY: 50,
    mavlink.MAV_SEVERITY_ALERT: 50,
    mavlink.MAV_SEVERITY_CRITICAL: 50,
    mavlink.MAV_SEVERITY_ERROR: 40,
    mavlink.MAV_SEVERITY_WARNING: 30,
    mavlink.MAV_SEVERITY_NOTICE: 20,
}


class MessageSink(Protocol):
    """Where the service's messages go (the link)."""

    def send(self, msg: mavlink.MAVLink_message) -> None: ...


class StatusSink(Protocol):
    """The systemd status line (the sd_notify client)."""

    def status(self, text: str) -> None: ...


class Announcer:
    """Says what happened: to the ground, the journal and systemd; keeps the event list."""

    def __init__(self, link: MessageSink, notifier: StatusSink | None) -> None:
        self._link = link
        self._notifier = notifier
        #: (autopilot t_s, text) of each state change, for the stats line
        self.events: list[tuple[float, str]] = []

    def say(
        self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO, *, log_key: str = ""
    ) -> None:
        """A STATUSTEXT to the ground, the systemd status and one log line (same level).

        The log line's template is the text (the rate limit tells one repeating warning from
        another), or ``log_key: text`` with one template for a family of texts."""
        full = f"geoavoid: {text}"
        self._link.send(statustext(full, severity))
        level = _LOG_LEVEL_OF_SEVERITY.get(severity, 20)
        if log_key:
            _log.log(level, f"{log_key}: %s", text)
        else:
            _log.log(level, text.replace("%", "%%"))
        if self._notifier is not None:
            self._notifier.status(full)

    def event(self, t_s: float, text: str) -> None:
        """One entry of the stats line's ``events``."""
        self.events.append((t_s, text))


class Telemetry:
    """The periodic values to the ground at GA_TLM_HZ of autopilot time (the budget)."""

    def __init__(self, link: MessageSink) -> None:
        self._link = link
        self.period_s = 0.5  # 1 / GA_TLM_HZ (set with the tuning)
        self._values_t_s = -math.inf
        self._phase_t_s = -math.inf  # autopilot s of the last GA_PHASE sent
        self._governed = False  # an obstacle governed at the last sample

    def _due(self, t_s: float, last_t_s: float) -> bool:
        return not 0.0 <= t_s - last_t_s < self.period_s - 1e-6

    def guidance(self, t_ms: int, t_s: float, diag: Diagnostics) -> None:
        """The tracking errors (and the governing obstacle's values) when due."""
        if not self._due(t_s, self._values_t_s):
            return
        self._values_t_s = t_s
        for msg in named_values(t_ms, diag, governed_before=self._governed):
            self._link.send(msg)
        self._governed = bool(diag.obstacle_valid[0])

    def phase(self, t_ms: int, t_s: float, phase: Phase, *, every_time: bool) -> None:
        """GA_PHASE while no setpoint streams: every time (lockstep's answer), else when due
        or at once after a change (:meth:`phase_changed`)."""
        if every_time or self._due(t_s, self._phase_t_s):
            self._link.send(phase_answer(t_ms, phase))
            self._phase_t_s = t_s

    def phase_changed(self, t_ms: int, reason: StopReason) -> None:
        """GA_STOP with the change; the next GA_PHASE goes at once."""
        self._link.send(stop_answer(t_ms, reason))
        self._phase_t_s = -math.inf


__all__ = [
    "NAMED_VALUES", "PHASE_ANSWER_NAME", "PHASE_NUMBERS", "STOP_ANSWER_NAME", "STOP_NUMBERS",
    "Announcer", "Telemetry", "named_values", "phase_answer", "statustext", "stop_answer",
]
