"""The reference path of the paper's Eq. (6): straight lines joined by circular fillets.

A path is built from waypoints P_0 .. P_{n-1} (the paper's ENU frame, metres) and one fillet
radius R_ref per waypoint (the first and last are ignored). At an interior corner that turns
by theta (signed, CCW positive) the two lines are joined by the circular arc of radius R_ref
tangent to both; it starts and ends R_ref tan(|theta|/2) from the corner. This is the
line-and-arc path of the paper's Table 3 / Fig. 6: on lines omega_r = 0, on arcs
omega_r = +/- v_r / R_ref (Eq. 6 with psi_r advancing at omega_r = curvature * v_r).
A radius of 0 gives a sharp corner, where psi_r jumps.

The path is parameterised by arc length s in [0, length_m]. Every segment, line or arc, is
stored the same way: start point, start heading psi_0 and signed curvature kappa (0 on lines),
so one closed form evaluates both (see ``_evaluate``).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from geoavoid_mav.errors import PathError
from geoavoid_mav.frames import TWO_PI, wrap_pi

# Beyond this a "local" coordinate is a mistake (and squaring it would lose all precision).
MAX_COORDINATE_M = 1e7
# Two consecutive waypoints closer than this are "the same point" (no heading defined).
_MIN_SEGMENT_M = 1e-6
# A corner turning by more than pi - this is a reversal: no fillet of any radius fits it and a
# sharp corner would leave psi_r ambiguous (+pi or -pi).
_REVERSAL_TOL_RAD = 1e-6
# Slack when checking that fillets fit: rounding of tan() must not reject a fillet that fits
# exactly (two tangent lengths summing to the segment length).
_FIT_TOL_M = 1e-9
# A corner turning by less than this is straight on: no arc (rounding of atan2 on collinear
# waypoints must not create a vanishing arc).
_STRAIGHT_TOL_RAD = 1e-12


class SegmentKind(Enum):
    """What a piece of the path is."""

    LINE = "line"
    ARC = "arc"


@dataclass(frozen=True)
class PathSegment:
    """One line or arc of a ReferencePath (ENU frame, metres, radians).

    Fields:
        kind: LINE (curvature 0) or ARC.
        s0_m: arc length at the segment's start, metres.
        length_m: arc length of the segment, metres (> 0).
        start_xy_m: (x, y) of the start, ENU metres.
        start_psi_rad: heading at the start, CCW from east, in (-pi, pi].
        curvature_1_m: signed curvature kappa, 1/m; + turns left (CCW), - right; 0 on lines.
        corner_index: for an arc, the index of the waypoint whose corner it rounds; for a line,
            the index of the waypoint it leaves.
    """

    kind: SegmentKind
    s0_m: float
    length_m: float
    start_xy_m: tuple[float, float]
    start_psi_rad: float
    curvature_1_m: float
    corner_index: int

    @property
    def end_s_m(self) -> float:
        """Arc length at the segment's end, metres."""
        return self.s0_m + self.length_m


@dataclass(frozen=True)
class PathPoint:
    """A point of the reference path: the paper's R(x_r, y_r) with psi_r (Eq. 6).

    Each field is a float when the arc length asked for was a float, else an array of the
    same shape as that arc length.

    Fields:
        x_m, y_m: position, ENU metres.
        psi_rad: heading psi_r, CCW from east, wrapped to (-pi, pi].
        curvature_1_m: signed curvature, 1/m (omega_r = curvature_1_m * v_r, Eq. 6).
    """

    x_m: float | NDArray[np.float64]
    y_m: float | NDArray[np.float64]
    psi_rad: float | NDArray[np.float64]
    curvature_1_m: float | NDArray[np.float64]


class WaypointPathError(PathError):
    """A PathError caused by one waypoint; ``waypoint_index`` says which (0-based)."""

    def __init__(self, waypoint_index: int, message: str) -> None:
        super().__init__(f"waypoint {waypoint_index}: {message}")
        self.waypoint_index: int = waypoint_index
        self.detail: str = message


def _evaluate(
    x0: NDArray[np.float64],
    y0: NDArray[np.float64],
    psi0: NDArray[np.float64],
    kappa: NDArray[np.float64],
    ds: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Integrate Eq. (6) over ds at constant curvature, in closed form.

    With dpsi = kappa ds the chord is ds * sinc(dpsi / 2) long and points along the mean
    heading psi0 + dpsi / 2; the same expression is exact on lines (kappa = 0, sinc = 1), so
    lines and arcs need no branch.
    """
    dpsi = kappa * ds
    mid = psi0 + 0.5 * dpsi
    chord = ds * np.sinc(dpsi / TWO_PI)  # np.sinc(x) = sin(pi x) / (pi x)
    return x0 + chord * np.cos(mid), y0 + chord * np.sin(mid), wrap_pi(psi0 + dpsi)


def _evaluate_scalar(
    x0: float, y0: float, psi0: float, kappa: float, ds: float
) -> tuple[float, float, float]:
    """``_evaluate`` for one sample in plain floats (numpy's per-call overhead dominates for
    one point; tests hold both to the same numbers)."""
    dpsi = kappa * ds
    half = 0.5 * dpsi
    mid = psi0 + half
    chord = ds * (math.sin(half) / half) if half != 0.0 else ds
    return x0 + chord * math.cos(mid), y0 + chord * math.sin(mid), wrap_pi(psi0 + dpsi)


def fillet_problems(
    points_xy_m: Sequence[tuple[float, float]], turn_radii_m: Sequence[float]
) -> list[tuple[int, str]]:
    """Every reason the waypoints cannot make a path, as (waypoint index, message).

    Checks, in this order: fewer than two points, radius list length, non-finite or absurdly
    large (> MAX_COORDINATE_M) coordinates,
    a waypoint that repeats its predecessor, a negative or non-finite radius at an interior
    waypoint, a 180-degree reversal, and fillets whose tangent lengths R tan(theta/2) do not
    fit in the segments between consecutive corners. An empty list means the path can be
    built. Index -1 marks a problem of the whole list.
    """
    problems: list[tuple[int, str]] = []
    n = len(points_xy_m)
    if n < 2:
        return [(-1, f"a path needs at least two waypoints, got {n}")]
    if len(turn_radii_m) != n:
        return [(-1, f"{len(turn_radii_m)} turn radii given for {n} waypoints (need one each)")]
    pts = np.asarray(points_xy_m, dtype=np.float64).reshape(n, 2)
    radii = np.asarray(turn_radii_m, dtype=np.float64).reshape(n)
    finite = np.all(np.isfinite(pts), axis=1)
    for bad in np.flatnonzero(~finite):
        problems.append((int(bad), f"coordinates must be finite numbers, got {tuple(pts[bad])}"))
    far = finite & np.any(np.abs(pts) > MAX_COORDINATE_M, axis=1)
    for bad in np.flatnonzero(far):
        problems.append(
            (int(bad), f"coordinates must be within {MAX_COORDINATE_M:.0e} m of the origin, "
             f"got ({pts[bad, 0]:g}, {pts[bad, 1]:g})")
        )
    if problems:
        return problems
    seg = np.diff(pts, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    for dup in np.flatnonzero(seg_len < _MIN_SEGMENT_M):
        problems.append((int(dup) + 1, f"is the same point as waypoint {int(dup)}"))
    for i in range(1, n - 1):
        if not math.isfinite(radii[i]) or radii[i] < 0.0:
            problems.append((i, f"turn radius must be >= 0 m, got {radii[i]:g}"))
    if problems:
        return problems
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    theta = wrap_pi(np.diff(heading))  # turn at interior waypoint i is theta[i - 1]
    tangent = np.zeros(n)
    for i in range(1, n - 1):
        turn = float(theta[i - 1])
        if abs(turn) > math.pi - _REVERSAL_TOL_RAD:
            problems.append((i, "the path reverses by 180 degrees here; no turn fits"))
            continue
        tangent[i] = radii[i] * math.tan(0.5 * abs(turn))
    if problems:
        return problems
    for j in range(n - 1):
        need = tangent[j] + tangent[j + 1]
        if need <= seg_len[j] + _FIT_TOL_M:
            continue
        # Name the corner whose fillet overruns the segment; when both share it, the larger.
        culprit = j + 1 if tangent[j + 1] >= tangent[j] else j
        other = j if culprit == j + 1 else j + 1
        if any(index == culprit for index, _ in problems):
            continue  # one message per corner, even when it overruns both of its segments
        turn_deg = math.degrees(abs(float(theta[culprit - 1])))
        message = (
            f"fillet radius {radii[culprit]:g} m at a {turn_deg:.1f} degree turn needs "
            f"{tangent[culprit]:.3f} m of straight line, but the segment between waypoints "
            f"{j} and {j + 1} is {seg_len[j]:.3f} m long"
        )
        if tangent[other] > 0.0:
            message += f" and waypoint {other}'s fillet takes {tangent[other]:.3f} m of it"
        problems.append((culprit, message))
    return problems


@dataclass(frozen=True)
class ReferencePath:
    """A line-and-arc reference path parameterised by arc length (ENU frame, metres).

    Build it with ``from_waypoints``. Fields:
        waypoints_xy_m: the waypoints it was built from, ENU metres, shape (n, 2) as tuples.
        turn_radii_m: the fillet radius at each waypoint, metres (ends ignored).
        segments: the lines and arcs, in order of arc length.
        length_m: total arc length, metres.
        start_xy_m, end_xy_m: S and T, ENU metres.
        start_heading_rad: psi_r at s = 0, CCW from east, (-pi, pi].
    """

    waypoints_xy_m: tuple[tuple[float, float], ...]
    turn_radii_m: tuple[float, ...]
    segments: tuple[PathSegment, ...]
    length_m: float
    start_xy_m: tuple[float, float]
    end_xy_m: tuple[float, float]
    start_heading_rad: float
    # Per-segment columns for vectorised evaluation; derived from ``segments``.
    _s0: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _len: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _x0: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _y0: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _psi0: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _kappa: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    # The same columns as Python floats, for the one-sample fast path.
    _rows: tuple[tuple[float, float, float, float, float, float], ...] = field(
        init=False, repr=False, compare=False
    )
    _s0_list: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.segments:
            raise PathError("a path needs at least one segment")
        columns = {
            "_s0": [seg.s0_m for seg in self.segments],
            "_len": [seg.length_m for seg in self.segments],
            "_x0": [seg.start_xy_m[0] for seg in self.segments],
            "_y0": [seg.start_xy_m[1] for seg in self.segments],
            "_psi0": [seg.start_psi_rad for seg in self.segments],
            "_kappa": [seg.curvature_1_m for seg in self.segments],
        }
        for name, values in columns.items():
            array = np.asarray(values, dtype=np.float64)
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        rows = tuple(
            (seg.s0_m, seg.length_m, seg.start_xy_m[0], seg.start_xy_m[1], seg.start_psi_rad,
             seg.curvature_1_m)
            for seg in self.segments
        )
        object.__setattr__(self, "_rows", rows)
        object.__setattr__(self, "_s0_list", tuple(row[0] for row in rows))

    @classmethod
    def from_waypoints(
        cls, points_xy_m: Sequence[tuple[float, float]], turn_radii_m: Sequence[float]
    ) -> ReferencePath:
        """Build the path through ``points_xy_m`` (ENU metres) with fillets of ``turn_radii_m``.

        One radius per waypoint; the first and last are ignored; 0 is a sharp corner (psi_r
        jumps there). Raises WaypointPathError (a PathError) naming the first waypoint that
        makes the path impossible (see ``fillet_problems``).
        """
        problems = fillet_problems(points_xy_m, turn_radii_m)
        if problems:
            index, message = problems[0]
            if index < 0:
                raise PathError(message)
            raise WaypointPathError(index, message)
        n = len(points_xy_m)
        pts = np.asarray(points_xy_m, dtype=np.float64).reshape(n, 2)
        radii = np.asarray(turn_radii_m, dtype=np.float64).reshape(n)
        seg = np.diff(pts, axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        direction = seg / seg_len[:, None]
        heading = np.arctan2(seg[:, 1], seg[:, 0])
        theta = np.concatenate(([0.0], wrap_pi(np.diff(heading)), [0.0]))
        has_fillet = (radii > 0.0) & (np.abs(theta) > _STRAIGHT_TOL_RAD)
        has_fillet[0] = has_fillet[-1] = False
        tangent = np.where(has_fillet, radii * np.tan(0.5 * np.abs(theta)), 0.0)

        segments: list[PathSegment] = []
        s_m = 0.0
        for j in range(n - 1):
            line_len = float(seg_len[j] - tangent[j] - tangent[j + 1])
            line_start = pts[j] + direction[j] * tangent[j]
            psi = float(heading[j])
            if line_len > _FIT_TOL_M:
                segments.append(
                    PathSegment(
                        SegmentKind.LINE,
                        s_m,
                        line_len,
                        (float(line_start[0]), float(line_start[1])),
                        psi,
                        0.0,
                        j,
                    )
                )
                s_m += line_len
            corner = j + 1
            if has_fillet[corner]:
                arc_start = pts[corner] - direction[j] * tangent[corner]
                arc_len = float(radii[corner] * abs(theta[corner]))
                segments.append(
                    PathSegment(
                        SegmentKind.ARC,
                        s_m,
                        arc_len,
                        (float(arc_start[0]), float(arc_start[1])),
                        psi,
                        float(math.copysign(1.0 / radii[corner], theta[corner])),
                        corner,
                    )
                )
                s_m += arc_len
        return cls(
            waypoints_xy_m=tuple((float(x), float(y)) for x, y in pts),
            turn_radii_m=tuple(float(r) for r in radii),
            segments=tuple(segments),
            length_m=s_m,
            start_xy_m=(float(pts[0, 0]), float(pts[0, 1])),
            end_xy_m=(float(pts[-1, 0]), float(pts[-1, 1])),
            start_heading_rad=float(wrap_pi(float(heading[0]))),
        )

    def _segment_index(self, s: NDArray[np.float64]) -> NDArray[np.intp]:
        # side="right": at a joint, the segment that starts there (psi_r after a sharp corner).
        index = np.searchsorted(self._s0, s, side="right") - 1
        return np.minimum(np.maximum(index, 0), len(self.segments) - 1)

    @overload
    def sample(self, s_m: float) -> PathPoint: ...
    @overload
    def sample(self, s_m: NDArray[np.floating]) -> PathPoint: ...

    def sample(self, s_m: float | ArrayLike) -> PathPoint:
        """The reference point R(s): position, psi_r and curvature at arc length ``s_m``.

        ``s_m`` is clamped to [0, length_m]; a float gives floats, an array of any shape gives
        arrays of that shape. At a sharp corner the heading after the corner is returned.
        Raises ValueError for a non-finite arc length (NaN must never reach a setpoint).
        """
        if isinstance(s_m, float | int):
            return PathPoint(*self._sample_one(float(s_m)))
        s = np.asarray(s_m, dtype=np.float64)
        if s.size == 1:
            x, y, psi, kappa = self._sample_one(float(s.reshape(())))
            if s.ndim == 0:
                return PathPoint(x, y, psi, kappa)
            return PathPoint(
                np.full(s.shape, x), np.full(s.shape, y), np.full(s.shape, psi),
                np.full(s.shape, kappa),
            )
        if not np.all(np.isfinite(s)):
            raise ValueError("ReferencePath.sample: arc length s_m must be finite")
        s = np.minimum(np.maximum(s, 0.0), self.length_m)
        index = self._segment_index(s)
        ds = np.minimum(np.maximum(s - self._s0[index], 0.0), self._len[index])
        kappas = self._kappa[index]
        xs, ys, psis = _evaluate(self._x0[index], self._y0[index], self._psi0[index], kappas, ds)
        return PathPoint(xs, ys, psis, kappas)

    def _sample_one(self, s: float) -> tuple[float, float, float, float]:
        """``sample`` for one arc length, in plain floats: the same clamp, segment choice and
        closed form as the vectorised path."""
        if not math.isfinite(s):
            raise ValueError("ReferencePath.sample: arc length s_m must be finite")
        s = min(max(s, 0.0), self.length_m)
        index = min(max(bisect.bisect_right(self._s0_list, s) - 1, 0), len(self._rows) - 1)
        s0, length, x0, y0, psi0, kappa = self._rows[index]
        ds = min(max(s - s0, 0.0), length)
        x, y, psi = _evaluate_scalar(x0, y0, psi0, kappa, ds)
        return x, y, psi, kappa

    def sample_time(self, t_s: float | ArrayLike, speed_mps: float) -> PathPoint:
        """The reference point after ``t_s`` seconds at constant speed v_r: ``sample(v_r t)``."""
        if not math.isfinite(speed_mps) or speed_mps < 0.0:
            raise ValueError(f"ReferencePath.sample_time: speed_mps must be >= 0, got {speed_mps}")
        return self.sample(np.multiply(t_s, speed_mps))

    def closest_s(
        self,
        x_m: float | ArrayLike,
        y_m: float | ArrayLike,
        *,
        s_min_m: float = 0.0,
        s_max_m: float | None = None,
    ) -> float | NDArray[np.float64]:
        """Arc length of the path point nearest to (x_m, y_m) (ENU metres).

        Vectorised: x_m and y_m broadcast; a float pair gives a float. ``s_min_m`` /
        ``s_max_m`` restrict the search to a window of arc length (progress tracking on a
        path that comes back near itself). On a tie the smaller arc length wins.
        """
        lo = max(0.0, float(s_min_m))
        hi = self.length_m if s_max_m is None else min(self.length_m, float(s_max_m))
        if not hi >= lo:
            raise ValueError(f"ReferencePath.closest_s: empty window [{s_min_m}, {s_max_m}]")
        if isinstance(x_m, float | int) and isinstance(y_m, float | int):
            return self._closest_one(float(x_m), float(y_m), lo, hi)
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError("ReferencePath.closest_s: x_m and y_m must be finite")
        if x.ndim == 0 and y.ndim == 0:
            return self._closest_one(float(x), float(y), lo, hi)
        qx = x[..., None]
        qy = y[..., None]
        # The window in each segment's own arc length; segments outside it are excluded.
        ds_lo = np.minimum(np.maximum(lo - self._s0, 0.0), self._len)
        ds_hi = np.minimum(np.maximum(hi - self._s0, 0.0), self._len)
        inside = (self._s0 <= hi) & (self._s0 + self._len >= lo)

        cos0, sin0 = np.cos(self._psi0), np.sin(self._psi0)
        # Lines: the projection onto the direction, clamped to the window.
        along = (qx - self._x0) * cos0 + (qy - self._y0) * sin0
        ds_line = np.minimum(np.maximum(along, ds_lo), ds_hi)
        # Arcs: the angle swept from the start to the query's radial, measured in the turning
        # direction; outside the window, whichever window end is angularly nearer.
        is_arc = self._kappa != 0.0
        safe_kappa = np.where(is_arc, self._kappa, 1.0)
        radius = 1.0 / np.abs(safe_kappa)
        turn = np.sign(safe_kappa)
        cx = self._x0 - sin0 / safe_kappa
        cy = self._y0 + cos0 / safe_kappa
        phi0 = np.arctan2(self._y0 - cy, self._x0 - cx)
        phi_q = np.arctan2(qy - cy, qx - cx)
        u = np.mod(turn * (phi_q - phi0), TWO_PI)
        a, b = ds_lo / radius, ds_hi / radius
        to_a = np.mod(a - u, TWO_PI)
        to_b = np.mod(u - b, TWO_PI)
        u_clamped = np.where((u >= a) & (u <= b), u, np.where(to_a < to_b, a, b))
        ds_arc = u_clamped * radius
        ds = np.where(is_arc, ds_arc, ds_line)

        px, py, _ = _evaluate(self._x0, self._y0, self._psi0, self._kappa, ds)
        dist2 = np.where(inside, (px - qx) ** 2 + (py - qy) ** 2, np.inf)
        best = np.argmin(dist2, axis=-1)
        s = self._s0[best] + np.take_along_axis(ds, best[..., None], axis=-1)[..., 0]
        if s.ndim == 0:
            return float(s)
        return s

    def _closest_one(self, x: float, y: float, lo: float, hi: float) -> float:
        """``closest_s`` for one point, in plain floats: the same per-segment projection and
        window rule as the vectorised path, segment by segment."""
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError("ReferencePath.closest_s: x_m and y_m must be finite")
        best_d2 = math.inf
        best_s = lo
        for s0, length, x0, y0, psi0, kappa in self._rows:
            if s0 > hi or s0 + length < lo:
                continue
            ds_lo = min(max(lo - s0, 0.0), length)
            ds_hi = min(max(hi - s0, 0.0), length)
            cos0, sin0 = math.cos(psi0), math.sin(psi0)
            if kappa == 0.0:
                along = (x - x0) * cos0 + (y - y0) * sin0
                ds = min(max(along, ds_lo), ds_hi)
            else:
                radius = 1.0 / abs(kappa)
                cx = x0 - sin0 / kappa
                cy = y0 + cos0 / kappa
                phi0 = math.atan2(y0 - cy, x0 - cx)
                u = math.copysign(1.0, kappa) * (math.atan2(y - cy, x - cx) - phi0) % TWO_PI
                a, b = ds_lo / radius, ds_hi / radius
                if not a <= u <= b:
                    u = a if (a - u) % TWO_PI < (u - b) % TWO_PI else b
                ds = u * radius
            px, py, _ = _evaluate_scalar(x0, y0, psi0, kappa, ds)
            d2 = (px - x) ** 2 + (py - y) ** 2
            if d2 < best_d2:
                best_d2, best_s = d2, s0 + ds
        return best_s
