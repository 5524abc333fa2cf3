"""What a simulated flight leaves behind: truth time series and avoidance episodes.

The same FlightRecord is filled by the kinematic flight (this package) and, later, by the full
SITL flight, so one scorer (geoavoid_mav.sim.summary.score_flight) serves both.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.guidance.types import Mode, Side

FloatArray = NDArray[np.float64]


SERIES_NAMES: tuple[str, ...] = (
    "e1_m", "e2_m", "e3_rad", "d_m", "r_m", "alpha_rad", "beta_rad", "e_rad",
    "speed_mps", "omega_rad_s", "avoid_law",
)


class StopCause(Enum):
    """Why a flight's record ends."""

    ARRIVED = "arrived"  # the guidance stopped at T
    BLOCKED = "blocked"  # the guidance refused to fly into an obstacle around T
    TIMEOUT = "timeout"  # the time limit ran out first
    INVALID_STATE = "invalid_state"  # the vehicle state became non-finite


@dataclass(frozen=True)
class EpisodeRecord:
    """One avoidance episode as the guidance saw it.

    sensed_xy_m: ENU centre of the sensed governing obstacle at the episode's start.
    side: the side latched by the guidance (Side.LEFT / Side.RIGHT).
    t_start_s, t_end_s: simulated time (the record's clock) of the first and last AVOID step.
    """

    sensed_xy_m: tuple[float, float]
    side: Side
    t_start_s: float
    t_end_s: float


@dataclass(frozen=True)
class FlightRecord:
    """Truth time series of one vehicle, shape (K,) each, simulated time ascending.

    t_s: simulated time [s] (the world clock that moves obstacles: O(t) = O(0) + v t).
    x_m, y_m: ENU position [m]. vx_mps, vy_mps: ENU ground velocity [m/s]. psi_rad: heading.
    mode: guidance Mode per sample (-1 where unknown, e.g. before tracking starts).
    t_track_start_s: when the vehicle, at altitude over S, started tracking (summary times
    count from here). t_stop_s: when the guidance stopped the vehicle (ARRIVED or BLOCKED),
    None if it never did. target_xy_m: T. episodes: in order of start.
    series: optional guidance diagnostics per sample, same length (names as in
    SERIES_NAMES: Eq. 7 errors, the governing obstacle's D_t, R, alpha, beta, e, the commanded
    speed and omega, and 1.0 where omega came from the avoidance law); may be empty.
    """

    t_s: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    vx_mps: FloatArray
    vy_mps: FloatArray
    psi_rad: FloatArray
    mode: NDArray[np.int8]
    t_track_start_s: float
    t_stop_s: float | None
    target_xy_m: tuple[float, float]
    episodes: tuple[EpisodeRecord, ...]
    stop_cause: StopCause
    series: Mapping[str, FloatArray] = field(default_factory=dict)


class EpisodeTracker:
    """Turns the per-step (mode, governing obstacle, side) of one vehicle into EpisodeRecords.

    An episode starts on a step whose mode is AVOID (or ESCAPE from the governing obstacle)
    with a governing obstacle different from the previous step's, and ends on its last step.
    """

    def __init__(self) -> None:
        self._episodes: list[EpisodeRecord] = []
        self._open: tuple[int, tuple[float, float], Side, float] | None = None
        self._last_t_s = 0.0

    def update(
        self, t_s: float, mode: int, governing: int, side: int, sensed_xy_m: tuple[float, float]
    ) -> None:
        """Feed one step: the mode and governing index the guidance returned at time t_s."""
        avoiding = mode in (Mode.AVOID, Mode.ESCAPE) and governing >= 0
        if self._open is not None and (not avoiding or governing != self._open[0]):
            self._close()
        if avoiding and self._open is None:
            self._open = (governing, sensed_xy_m, Side(side), t_s)
        self._last_t_s = t_s

    def _close(self) -> None:
        if self._open is None:
            return
        _, xy, side, t0 = self._open
        self._episodes.append(EpisodeRecord(xy, side, t0, self._last_t_s))
        self._open = None

    def finish(self) -> tuple[EpisodeRecord, ...]:
        """Close any open episode and return all of them."""
        self._close()
        return tuple(self._episodes)
