"""What the service tells the ground, and the altitude hold of its setpoints.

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
  a deadlock (no progress) from a blocked target without parsing text;
- :func:`altitude_hold_vz_up`: the vertical velocity that holds the flight altitude h, a
  saturated P term, since the paper's laws are planar (Section 5.1: constant altitude h).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.guidance import Diagnostics
from geoavoid_mav.mavlink.messages import PHASE_ANSWER_NAME, statustext
from geoavoid_mav.service.machine import Phase, StopReason

NAMED_VALUE_MAX_LEN = 10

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


def altitude_hold_vz_up(
    z_ned_m: float, altitude_m: float, kp_per_s: float, vz_max_mps: float
) -> float:
    """vz (ENU, up positive) = kp (h - altitude), clipped to +/- vz_max; 0 if unknown.

    ``z_ned_m`` is LOCAL_POSITION_NED.z (down), ``altitude_m`` the flight altitude h above home
    (up). A NaN or infinite input gives 0 (no vertical motion), never a NaN setpoint.
    """
    error_up_m = altitude_m + z_ned_m  # h - (-z)
    if not math.isfinite(error_up_m) or not math.isfinite(kp_per_s):
        return 0.0
    return max(-vz_max_mps, min(vz_max_mps, kp_per_s * error_up_m))


__all__ = [
    "NAMED_VALUES", "PHASE_ANSWER_NAME", "PHASE_NUMBERS", "STOP_ANSWER_NAME", "STOP_NUMBERS",
    "altitude_hold_vz_up", "named_values", "phase_answer", "statustext", "stop_answer",
]
