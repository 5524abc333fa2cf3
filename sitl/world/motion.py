"""Where a world cylinder is at world time t: the one motion model of the project.

World time is summary.json's clock: t = 0 when the vehicle, at altitude over S, starts tracking
(the kinematic model's first step; in the SITL the companion's ``geoavoid: FLYING``, see
``sitl.autopilot.core``). Three motions, all piecewise linear in t:

- ``CONSTANT``: O(t) = O(0) + v t (v = 0 for a fixed cylinder);
- ``PATROL``: along the polyline O(0), W1 ... Wn at ``speed_mps``, back and forth for ever
  (at Wn it turns round, at O(0) again);
- ``ROUTE``: a second vehicle flying its own line: the same polyline once, then it hovers at
  Wn.

World time is never negative: before tracking starts the obstacles wait at O(0)
(:func:`world_time_s`).

Every function takes scalars or numpy arrays of t (the scorer evaluates whole records at once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


class MotionKind(Enum):
    """How a cylinder moves (see the module docstring)."""

    CONSTANT = "constant"
    PATROL = "patrol"
    ROUTE = "route"


@dataclass(frozen=True)
class Motion:
    """A cylinder's motion: start (x0_m, y0_m) at t = 0 [m, ENU], then per ``kind``.

    CONSTANT uses (vx_mps, vy_mps) [m/s]; PATROL and ROUTE use ``waypoints`` [m, ENU] after the
    start and ``speed_mps`` [m/s] along the polyline.
    """

    kind: MotionKind
    x0_m: float
    y0_m: float
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    waypoints: tuple[tuple[float, float], ...] = ()
    speed_mps: float = 0.0

    def __post_init__(self) -> None:
        if self.kind is not MotionKind.CONSTANT:
            if not self.waypoints or not self.speed_mps > 0.0:
                raise ValueError(f"{self.kind.value}: needs waypoints and a positive speed")
            if self.length_m <= 0.0:
                raise ValueError(f"{self.kind.value}: the path has no length")

    @classmethod
    def constant(cls, x0_m: float, y0_m: float, vx_mps: float = 0.0,
                 vy_mps: float = 0.0) -> Motion:
        """O(t) = O(0) + v t."""
        return cls(MotionKind.CONSTANT, float(x0_m), float(y0_m), float(vx_mps), float(vy_mps))

    @property
    def _xs(self) -> FloatArray:
        return np.array([self.x0_m, *(p[0] for p in self.waypoints)], dtype=np.float64)

    @property
    def _ys(self) -> FloatArray:
        return np.array([self.y0_m, *(p[1] for p in self.waypoints)], dtype=np.float64)

    @property
    def _arc_m(self) -> FloatArray:
        """Arc length at each vertex of the polyline, from O(0)."""
        return np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(self._xs), np.diff(self._ys)))))

    @property
    def length_m(self) -> float:
        """The polyline's length [m] (0 for CONSTANT)."""
        return float(self._arc_m[-1]) if self.waypoints else 0.0

    @property
    def moves(self) -> bool:
        """False for a fixed cylinder."""
        return self.kind is not MotionKind.CONSTANT or self.vx_mps != 0.0 or self.vy_mps != 0.0

    def positions(self, t_s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Centre (x, y) [m, ENU] at world times ``t_s`` (any shape; arrays of that shape)."""
        t = np.asarray(t_s, dtype=np.float64)
        if self.kind is MotionKind.CONSTANT:
            return self.x0_m + self.vx_mps * t, self.y0_m + self.vy_mps * t
        length = self.length_m
        travelled = self.speed_mps * t
        if self.kind is MotionKind.PATROL:
            phase = np.mod(travelled, 2.0 * length)  # one lap out and back
            s = np.where(phase > length, 2.0 * length - phase, phase)
        else:
            s = np.clip(travelled, 0.0, length)
        arc = self._arc_m
        return np.interp(s, arc, self._xs), np.interp(s, arc, self._ys)

    def position_at(self, t_s: float) -> tuple[float, float]:
        """Centre (x, y) [m, ENU] at world time ``t_s`` (floats)."""
        if self.kind is MotionKind.CONSTANT:  # the hot path of every scan: no arrays
            return self.x0_m + self.vx_mps * t_s, self.y0_m + self.vy_mps * t_s
        x, y = self.positions(t_s)
        return float(x), float(y)

    def velocity_at(self, t_s: float) -> tuple[float, float]:
        """Velocity (vx, vy) [m/s, ENU] at ``t_s`` (a central difference over 1 ms)."""
        if self.kind is MotionKind.CONSTANT:
            return self.vx_mps, self.vy_mps
        h = 5e-4
        x, y = self.positions(np.array([t_s - h, t_s + h]))
        return float((x[1] - x[0]) / (2 * h)), float((y[1] - y[0]) / (2 * h))


def world_time_s(t_s: ArrayLike, t_track_start_s: float) -> FloatArray:
    """World time of a record's clock ``t_s``: seconds since tracking started, and 0 before it.

    The SITL cannot know when tracking will start, so its obstacles wait at their t = 0 places
    until then; the scorer and the kinematic model use the same rule (the latter starts at 0).
    """
    t0 = float(t_track_start_s) if math.isfinite(t_track_start_s) else 0.0
    return np.maximum(np.asarray(t_s, dtype=np.float64) - t0, 0.0)
