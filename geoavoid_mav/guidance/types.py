"""Inputs, outputs and state of the guidance core. Paper frame throughout: ENU metres, psi CCW
from east (radians), omega positive CCW. Shapes: N vehicles -> (N,), M obstacles -> (N, M).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


class Mode(IntEnum):
    """Movement strategy (Eq. 32-33) plus the answers to what the paper leaves open."""

    TRACK = 0  # Eq. (8): tracking law
    AVOID = 1  # Eq. (30): avoidance law, side latched for the episode
    ESCAPE = 2  # inside the risk circle: straight away from the centre
    APPROACH = 3  # Eq. (31): P controller to T
    ARRIVED = 4  # within arrive_tol of T: zero velocity (latched)
    BLOCKED = 5  # T inside a risk circle: zero velocity (latched)


class Side(IntEnum):
    """Avoidance side (Definition 4): LEFT means alpha tracks beta+ (alpha >= 0)."""

    LEFT = 1
    RIGHT = -1
    NONE = 0


class StopReason(IntEnum):
    """Why a command is zero (NONE while flying)."""

    NONE = 0
    ARRIVED = 1  # stopped at T
    TARGET_BLOCKED = 2  # T lies inside a sensed obstacle's risk circle
    INVALID_STATE = 3  # the vehicle state (or target) is not finite
    NO_PROGRESS = 4  # no progress toward T for no_progress_s (stalled, deadlocked, circling)


class PathSample(Protocol):
    """A reference point of Eq. (6): arrays or floats, ENU."""

    x_m: ArrayLike
    y_m: ArrayLike
    psi_rad: ArrayLike
    curvature_1_m: ArrayLike


class Reference(Protocol):
    """A reference path parameterised by arc length (geoavoid_mav.path.ReferencePath)."""

    length_m: float

    def sample(self, s_m: FloatArray) -> PathSample: ...


@dataclass(frozen=True)
class VehicleState:
    """Vehicle state, shape (N,) each.

    x_m, y_m: position, ENU metres. psi_rad: heading psi, CCW from east.
    vx_mps, vy_mps: ENU ground velocity (used for Eq. 11 only).
    """

    x_m: FloatArray
    y_m: FloatArray
    psi_rad: FloatArray
    vx_mps: FloatArray
    vy_mps: FloatArray

    @classmethod
    def of(
        cls,
        x_m: ArrayLike,
        y_m: ArrayLike,
        psi_rad: ArrayLike,
        vx_mps: ArrayLike = 0.0,
        vy_mps: ArrayLike = 0.0,
    ) -> VehicleState:
        """Build from scalars or arrays, broadcast to a common (N,) shape (a scalar -> N = 1)."""
        values = (x_m, y_m, psi_rad, vx_mps, vy_mps)
        if all(type(v) is float for v in values):
            # The service's one vehicle: one (5,) array, (1,) views of it (broadcasting five
            # scalars cost ~10 us).
            row = np.array(values, dtype=np.float64)
            return cls(row[0:1], row[1:2], row[2:3], row[3:4], row[4:5])
        arrays = np.broadcast_arrays(
            *(np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (x_m, y_m, psi_rad,
                                                                       vx_mps, vy_mps))
        )
        return cls(*(np.array(a, dtype=np.float64) for a in arrays))


@dataclass(frozen=True)
class Obstacles:
    """Sensed obstacles, shape (N, M) each (M may be 0).

    x_m, y_m: centre, ENU metres. radius_m: R_ob. valid: False slots are ignored (as are NaN or
    negative-radius entries and obstacles farther than D_detect).
    """

    x_m: FloatArray
    y_m: FloatArray
    radius_m: FloatArray
    valid: NDArray[np.bool_]

    @classmethod
    def of(
        cls,
        x_m: ArrayLike,
        y_m: ArrayLike,
        radius_m: ArrayLike,
        valid: ArrayLike = True,
        n: int = 1,
    ) -> Obstacles:
        """Build from (M,) or (N, M) arrays; an (M,) input is shared by all n vehicles."""
        arrays = [np.asarray(a, dtype=np.float64) for a in (x_m, y_m, radius_m)]
        shape = np.broadcast_shapes(*(a.shape for a in arrays), np.shape(valid))
        if len(shape) < 2:
            shape = (n, *(shape if shape else (1,)))
        return cls(
            *(np.array(np.broadcast_to(a, shape), dtype=np.float64) for a in arrays),
            np.array(np.broadcast_to(np.asarray(valid, dtype=bool), shape)),
        )

    @classmethod
    def none(cls, n: int = 1) -> Obstacles:
        """No obstacles for n vehicles (M = 0)."""
        empty = np.zeros((n, 0))
        return cls(empty, empty.copy(), empty.copy(), np.zeros((n, 0), dtype=bool))


@dataclass(frozen=True)
class GuidanceState:
    """What the guidance core carries from one step to the next, shape (N,) each.

    mode: Mode values. side: Side values, latched for an avoidance episode. governing: index
    into the M obstacles of the one that governs (-1 none). s_m: reference arc length [m].
    episodes: avoidance episodes started so far. stop: StopReason values.
    best_to_go_m: least distance still to go so far, to_go = (reference length left) + ||ref -
    M|| (||T - M|| once the reference has ended), updated in steps of progress_step_m [m] (inf
    before the first step). stalled_s: time since to_go last fell progress_step_m below
    best_to_go_m [s] (the no-progress rules, docs/guidance.md).
    """

    mode: NDArray[np.int8]
    side: NDArray[np.int8]
    governing: NDArray[np.int64]
    s_m: FloatArray
    episodes: NDArray[np.int64]
    stop: NDArray[np.int8]
    best_to_go_m: FloatArray
    stalled_s: FloatArray

    @classmethod
    def initial(cls, n: int = 1, s_m: float = 0.0) -> GuidanceState:
        """TRACK, no side, no governing obstacle, reference at s_m."""
        return cls(
            mode=np.full(n, Mode.TRACK, dtype=np.int8),
            side=np.zeros(n, dtype=np.int8),
            governing=np.full(n, -1, dtype=np.int64),
            s_m=np.full(n, float(s_m)),
            episodes=np.zeros(n, dtype=np.int64),
            stop=np.zeros(n, dtype=np.int8),
            best_to_go_m=np.full(n, np.inf),
            stalled_s=np.zeros(n),
        )


@dataclass(frozen=True)
class Command:
    """Setpoint, shape (N,) each, always finite and saturated.

    vx_mps, vy_mps: ENU velocity, |v| <= v_max. speed_mps: v_m along the heading in TRACK and
    AVOID (Eq. 8/30), else |v|. omega_rad_s: heading rate, |omega| <= omega_max. mode: Mode.
    """

    vx_mps: FloatArray
    vy_mps: FloatArray
    speed_mps: FloatArray
    omega_rad_s: FloatArray
    mode: NDArray[np.int8]


@dataclass(frozen=True)
class Diagnostics:
    """Quantities for NAMED_VALUE_FLOAT and plots, shape (N,) each, NaN-free.

    e1_m, e2_m, e3_rad: Eq. (7). lead_m: along-path lead of the reference. v_r_mps, omega_r_rad_s:
    the (time-scaled) reference rates fed to Eq. (8). Of the governing obstacle (zeros when
    obstacle_valid is False): d_m = ||D_t||, d_rate_mps (Eq. 11), r_m = R, alpha_rad, beta_rad
    (beta+ or beta- of the latched side), e_rad = beta - alpha. omega_tracking_rad_s and
    omega_avoid_rad_s: the two laws before saturation (avoid: 0 when no obstacle).
    avoid_law: True where omega came from Eq. (30). saturated: True where omega was clipped.
    """

    e1_m: FloatArray
    e2_m: FloatArray
    e3_rad: FloatArray
    lead_m: FloatArray
    v_r_mps: FloatArray
    omega_r_rad_s: FloatArray
    d_m: FloatArray
    d_rate_mps: FloatArray
    r_m: FloatArray
    alpha_rad: FloatArray
    beta_rad: FloatArray
    e_rad: FloatArray
    obstacle_valid: NDArray[np.bool_]
    omega_tracking_rad_s: FloatArray
    omega_avoid_rad_s: FloatArray
    avoid_law: NDArray[np.bool_]
    saturated: NDArray[np.bool_]

