"""The SITL's one simulation clock and the schedule of its periodic messages.

Time is kept as an integer number of fixed steps (the control period), so ``time_boot_ms``
stamps, message periods and truth rows are exact and repeatable; floats appear only when a
consumer asks for seconds. Every periodic message has a period that is a whole number of steps;
rates that are not an integer divisor of the step rate are refused at construction
(ConfigError naming the field) and MAV_CMD_SET_MESSAGE_INTERVAL intervals are rounded to whole
steps (the nearest, at least one step), which MESSAGE_INTERVAL then reports.
"""

from __future__ import annotations

from dataclasses import dataclass

from geoavoid_mav.errors import ConfigError

US_PER_S = 1_000_000


@dataclass
class SimClock:
    """Simulated time since SITL boot: ``step`` steps of ``step_us`` microseconds each."""

    step_us: int
    step: int = 0

    @classmethod
    def at_rate(cls, rate_hz: float, *, what: str = "control_rate_hz") -> SimClock:
        step_us = US_PER_S / rate_hz if rate_hz > 0 else 0.0
        if not rate_hz > 0 or abs(step_us - round(step_us)) > 1e-9:
            raise ConfigError(
                f"{what}: {rate_hz!r} Hz does not give a whole number of microseconds per step"
            )
        return cls(step_us=round(step_us))

    @property
    def t_us(self) -> int:
        return self.step * self.step_us

    @property
    def t_s(self) -> float:
        return self.t_us / US_PER_S

    @property
    def rate_hz(self) -> float:
        return US_PER_S / self.step_us

    def advance(self) -> None:
        self.step += 1


def steps_for_rate(rate_hz: float, step_rate_hz: float, *, what: str) -> int:
    """Steps per message period for ``rate_hz``; ConfigError unless an integer divisor."""
    if not rate_hz > 0:
        raise ConfigError(f"{what}: expected a positive rate in Hz, got {rate_hz!r}")
    ratio = step_rate_hz / rate_hz
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        raise ConfigError(
            f"{what}: {rate_hz:g} Hz is not an integer divisor of the {step_rate_hz:g} Hz "
            "control rate"
        )
    return round(ratio)


class MessageSchedule:
    """Periods (in steps) of the periodic messages, by message id; 0 = not sent."""

    def __init__(self, clock: SimClock, default_rates_hz: dict[int, tuple[float, str]]) -> None:
        self._clock = clock
        # a default rate of 0 Hz: streamable on request (SET_MESSAGE_INTERVAL), off by default
        self._default: dict[int, int] = {
            msg_id: 0 if rate_hz == 0.0 else steps_for_rate(rate_hz, clock.rate_hz, what=what)
            for msg_id, (rate_hz, what) in default_rates_hz.items()
        }
        self._period: dict[int, int] = dict(self._default)
        self._due_step = -1  # due() of this step, asked several times a step: computed once
        self._due: list[int] = []

    def streamable(self, msg_id: int) -> bool:
        return msg_id in self._default

    def due(self, step: int) -> list[int]:
        """Message ids due at ``step`` (each period counts from step 0). Do not modify it."""
        if step != self._due_step:
            self._due = [m for m, p in self._period.items() if p and step % p == 0]
            self._due_step = step
        return self._due

    def set_interval_us(self, msg_id: int, interval_us: float) -> int:
        """Apply MAV_CMD_SET_MESSAGE_INTERVAL; return the period in steps (0 = disabled).

        -1 disables, 0 restores the default (off for a message off by default), > 0 is rounded
        to whole steps (at least one).
        KeyError when the message is not one this SITL streams.
        """
        default = self._default[msg_id]
        if interval_us < 0:
            period = 0
        elif interval_us == 0:
            period = default
        else:
            period = max(1, round(interval_us / self._clock.step_us))
        self._period[msg_id] = period
        self._due_step = -1
        return period

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL.interval_us: -1 when disabled (KeyError when not streamable)."""
        period = self._period[msg_id]
        return period * self._clock.step_us if period else -1
