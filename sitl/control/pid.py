"""A reusable PID for the inner loops, written once for both backends of ``geoavoid_mav.util.ops``.

    u = kp e + I - kd d(measurement)/dt,   u_applied = clip(u, -out_limit, out_limit)
    dI/dt = ki e, except 0 while u is saturated and e pushes further into the limit;
    I clipped to [-i_limit, i_limit]

- derivative on the measurement, so a set-point step gives no derivative kick; the first call
  after a reset has no derivative; an optional first-order filter of cut-off ``d_cutoff_hz``;
- anti-windup twice over: the integral clamp ``i_limit`` and conditional integration (the
  integral freezes while the output is saturated in the direction the error pushes), judged
  against the caller's own limit when the caller saturates the output itself (``compute`` then
  ``integrate``, as the tilt cap does). Back-calculation was tried and dropped: while the P
  term alone exceeds the limit it drives the integral negative, which slowed a tilt-limited
  10 m/s step to 3.9 s (t90) against 2 s;
- ``dt_s`` is injected on every call (the controller's fixed step); no clock is read here.

State (``integral``, previous measurement, filtered derivative) is a float for the scalar path
or an array of shape (N,) for the batch path.
"""

from __future__ import annotations

import math

import msgspec

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.util.ops import Num, Ops
from sitl.dynamics.params import FieldProblem


class PidGains(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Gains of one loop; units follow the loop (e.g. velocity loop: kp 1/s, ki 1/s^2)."""

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    i_limit: float = 0.0  # |I| bound, in the output's unit
    d_cutoff_hz: float = 0.0  # 0: unfiltered derivative


def gains_problems(gains: PidGains) -> list[FieldProblem]:
    """Problems with one loop's gains, as (field path, message)."""
    problems: list[FieldProblem] = []
    for name in ("kp", "ki", "kd", "i_limit", "d_cutoff_hz"):
        value = getattr(gains, name)
        if not (math.isfinite(value) and value >= 0.0):
            problems.append(((name,), f"must be a finite number >= 0, got {value!r}"))
    return problems


class Pid:
    """One PID loop (see the module docstring for the law)."""

    __slots__ = (
        "_clip", "_d_alpha", "_d_filtered", "_dt_s", "_i_limit", "_kd", "_ki", "_kp",
        "_out_limit", "_prev", "_primed", "integral",
    )

    def __init__(
        self, gains: PidGains, out_limit: float, dt_s: float, ops: Ops, zero: Num = 0.0
    ) -> None:
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ConfigError(f"pid dt_s: must be a finite number > 0, got {dt_s!r}")
        self._kp, self._ki, self._kd = gains.kp, gains.ki, gains.kd
        self._i_limit = gains.i_limit
        self._out_limit = out_limit
        self._dt_s = dt_s
        self._clip = ops.clip
        if gains.d_cutoff_hz > 0.0:
            tau_s = 1.0 / (2.0 * math.pi * gains.d_cutoff_hz)
            self._d_alpha = dt_s / (dt_s + tau_s)
        else:
            self._d_alpha = 1.0
        self.integral: Num = zero * 0.0
        self._prev: Num = zero * 0.0
        self._d_filtered: Num = zero * 0.0
        self._primed: Num = zero * 0.0  # 0 until one measurement is known (per vehicle)

    def reset(self, keep: Num = 0.0) -> None:
        """Forget the integral and the derivative history (``keep`` 1.0 spares a vehicle)."""
        self.integral = self.integral * keep
        self._d_filtered = self._d_filtered * keep
        self._primed = self._primed * keep

    def compute(self, error: Num, measurement: Num) -> Num:
        """The unsaturated output kp e + I - kd dm/dt; advances the derivative state."""
        rate = self._primed * (measurement - self._prev) / self._dt_s
        self._prev = measurement
        self._primed = self._primed * 0.0 + 1.0
        self._d_filtered = self._d_filtered + self._d_alpha * (rate - self._d_filtered)
        return self._kp * error + self.integral - self._kd * self._d_filtered

    def integrate(self, error: Num, unsaturated: Num, applied: Num) -> None:
        """Advance the integral by one step unless the output saturates the way e pushes."""
        # (bool) * float is 0.0 or 1.0 for floats and for arrays alike: no branch, no call.
        free = 1.0 - ((unsaturated - applied) * error > 0.0)
        self.integral = self._clip(
            self.integral + self._ki * self._dt_s * error * free, -self._i_limit, self._i_limit
        )

    def update(self, error: Num, measurement: Num) -> Num:
        """compute, saturate at +/- out_limit, integrate; returns the saturated output."""
        unsaturated = self.compute(error, measurement)
        applied = self._clip(unsaturated, -self._out_limit, self._out_limit)
        self.integrate(error, unsaturated, applied)
        return applied
