"""Loop rates and their integer ratios, checked once when a loop is built.

Every fixed-step loop of the project (physics, inner cascade, autopilot step, guidance tick,
sensor scan) runs a whole number of steps of the loop inside it; a rate that does not divide
would make one loop drift against the other. These two checks are the only place that rule is
written, for the SITL, the batch simulator and the service alike.
"""

from __future__ import annotations

import math

from geoavoid_mav.errors import ConfigError


def positive_rate_hz(name: str, rate_hz: object) -> int:
    """``rate_hz`` as an int, or ConfigError naming ``name`` unless it is a positive integer (Hz).

    bool is refused although it is an int: ``True`` Hz is a bug upstream, not a rate."""
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, int) or rate_hz <= 0:
        raise ConfigError(f"{name}: must be a positive integer (Hz), got {rate_hz!r}")
    return rate_hz


def steps_per(fast_name: str, fast_hz: float, slow_name: str, slow_hz: float) -> int:
    """How many steps of the fast loop make one step of the slow loop (an integer >= 1).

    ConfigError, naming ``slow_name`` (the rate that would have to change), unless both are
    finite and positive and ``fast_hz / slow_hz`` is a whole number to 1e-9. Floats are
    accepted so that a configured guidance rate of 50.0 Hz divides a 500 Hz step."""
    for name, value in ((fast_name, fast_hz), (slow_name, slow_hz)):
        if isinstance(value, bool) or not (math.isfinite(value) and value > 0.0):
            raise ConfigError(f"{name}: must be a positive finite rate (Hz), got {value!r}")
    ratio = fast_hz / slow_hz
    whole = round(ratio)
    if whole < 1 or abs(ratio - whole) > 1e-9 * max(1.0, ratio):
        raise ConfigError(
            f"{slow_name}: {slow_hz:g} Hz does not divide {fast_name} {fast_hz:g} Hz; "
            "loop rates must be integer ratios"
        )
    return int(whole)


__all__ = ["positive_rate_hz", "steps_per"]
