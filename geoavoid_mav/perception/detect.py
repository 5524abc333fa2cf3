"""One scan -> obstacle detections (circles in the local ENU frame).

Steps, all on one scan seen from the vehicle pose at the scan's time:

1. **Sectors to world directions.** Bearings (clockwise, from the nose or from north) become
   ENU direction angles through :mod:`geoavoid_mav.frames`.
2. **Clusters.** Runs of adjacent hit sectors (wrapping round a full-circle scan). A run is split
   where the range jumps by more than ``jump_m``, and at every interior range peak more
   prominent than ``split_prominence_m``: seen from outside, one circle's ranges fall to a
   single minimum and rise again, so a second minimum is a second obstacle (two cylinders side
   by side at the same range would not show a jump, but they do show two minima).
3. **Points on the circle.** A sector reads the nearest return within its width (see
   :mod:`sitl.sensors.range`); away from the cluster's nearest sector that return lies on the
   sector's *inner* edge (the one towards the nearest sector), so ``(range, inner edge)`` is a
   point exactly on the obstacle's boundary. The nearest sector's reading is the obstacle's
   nearest range ``r_min = ||D_t|| - R_ob``, at an unknown bearing inside that sector.
4. **Centre and radius**, two methods (``CentreMethod``):

   - ``ARC``: the angular half-width ``phi`` of the cluster (its width minus one sector, over
     two: on average each end overshoots by half a sector) and ``r_min`` give
     ``R = r_min sin(phi) / (1 - sin(phi))``, centre at ``r_min + R`` along the cluster's middle
     bearing (the circle seen from the sensor: the geometry of Eq. (15),
     ``sin(phi) = R_ob / ||D_t||``, with the obstacle's own radius R_ob of Eq. (12) and
     ``||D_t||`` of Eq. (10)).
   - ``FIT``: Gauss-Newton on (``theta``, ``R``) with the centre constrained to
     ``s + (r_min + R) u(theta)``, minimising the distances of the inner-edge points to the
     circle; seeded by ``ARC``; falls back to ``ARC`` with fewer than two edge points or when
     it does not converge.

   ``FIT`` is the default: on the ray-cast of true cylinders (72 sectors of 5 degrees, 3 m,
   centimetre fields) its worst centre error is 0.018 m for R = 1 m and 0.13 m for R = 0.3 m,
   where ``ARC`` errs by up to 0.17 m and 0.15 m (docs/perception.md,
   bench/bench_perception.py). A dropout hiding the nearest point: a free algebraic circle
   through the visible edge points. The radius is clamped to [``radius_min_m``, ``radius_max_m``];
   when clamped the centre stays ``r_min + R`` out along the fitted bearing, so the near
   surface stays where the sensor saw it.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.frames import (
    TWO_PI,
    enu_from_ned,
    psi_enu_from_yaw_ned,
    wrap_pi,
    yaw_ned_from_psi_enu,
)
from geoavoid_mav.perception.scan import RangeScan, ScanFrame


class CentreMethod(Enum):
    """How a cluster becomes a circle (see the module docstring)."""

    ARC = "arc"
    FIT = "fit"


@dataclass(frozen=True)
class PoseEnu:
    """Vehicle pose at one instant, local ENU frame (the paper's frame).

    ``x_m``, ``y_m``: metres east / north of the local origin; ``psi_rad``: heading,
    radians counter-clockwise from east; ``t_s``: seconds on the injected clock.
    """

    t_s: float
    x_m: float
    y_m: float
    psi_rad: float

    @classmethod
    def from_ned(cls, t_s: float, x_ned_m: float, y_ned_m: float, yaw_ned_rad: float) -> PoseEnu:
        """From LOCAL_POSITION_NED x, y and ATTITUDE yaw (clockwise from north)."""
        x_enu, y_enu, _ = enu_from_ned(float(x_ned_m), float(y_ned_m), 0.0)
        return cls(
            t_s=float(t_s),
            x_m=float(x_enu),
            y_m=float(y_enu),
            psi_rad=float(psi_enu_from_yaw_ned(float(yaw_ned_rad))),
        )

    def is_finite(self) -> bool:
        isfinite = math.isfinite  # a chain, not all() over a generator: once per scan
        return (
            isfinite(self.t_s)
            and isfinite(self.x_m)
            and isfinite(self.y_m)
            and isfinite(self.psi_rad)
        )


@dataclass(frozen=True)
class DetectionConfig:
    """Clustering and estimation settings (metres, radians)."""

    method: CentreMethod = CentreMethod.FIT
    jump_m: float = 1.0
    split_prominence_m: float = 0.25
    range_tolerance_m: float = 0.011
    max_unknown_gap: int = 3
    radius_min_m: float = 0.1
    radius_max_m: float = 3.0
    fit_iterations: int = 12


@dataclass(frozen=True)
class Detection:
    """One obstacle seen in one scan: a circle in local ENU.

    ``x_m``, ``y_m``: centre, metres ENU; ``radius_m``: metres (clamped); ``range_m``: nearest
    return, metres from the vehicle; ``n_sectors``: hit sectors in the cluster; ``shaped``:
    the radius came from the cluster's shape (at least three sectors) rather than the clamp;
    ``truncated``: the cluster ends against an unknown sector or near the maximum range, or
    bridges a dropout, so more of the obstacle may be hidden than seen.
    """

    t_s: float
    x_m: float
    y_m: float
    radius_m: float
    range_m: float
    n_sectors: int
    shaped: bool
    sensor_x_m: float
    sensor_y_m: float
    direction_rad: float
    width_rad: float
    truncated: bool
    source_id: int


# One detection as a plain tuple of :class:`Detection`'s fields, in their order: the tracker
# reads these, since building the frozen dataclass costs more than a cluster's arithmetic.
RawDetection = tuple[
    float, float, float, float, float, int, bool, float, float, float, float, bool, int
]


def world_directions_rad(scan: RangeScan, pose: PoseEnu) -> NDArray[np.float64]:
    """ENU direction angles (CCW from east) of the scan's sector centres, shape (N,)."""
    if scan.frame is ScanFrame.BODY_FRD:
        # bearing_ned_from_body_frd(bearings, yaw) less its wrap to (-pi, pi]: the wrap of
        # psi_enu_from_yaw_ned covers it (one whole-array wrap fewer per scan)
        bearing_ned = scan.bearings_rad + yaw_ned_from_psi_enu(pose.psi_rad)
    else:
        bearing_ned = scan.bearings_rad
    return psi_enu_from_yaw_ned(bearing_ned)


@dataclass(frozen=True)
class Ring:
    """How a scan's sectors lie round the vehicle (the same for every scan of one sensor).

    ``order``: sector indices in clockwise order, None when the sectors already are;
    ``full``: the sectors close a full circle; ``uniform``: in that order each sector follows
    the previous one by exactly its width (adjacent sectors touch, no gap, no overlap).
    """

    order: tuple[int, ...] | None
    full: bool
    uniform: bool
    order_array: NDArray[np.int64] | None = None  # ``order`` as an index array


_RINGS: dict[tuple[bytes, float], Ring] = {}
_RINGS_KEPT = 64  # distinct sensor layouts remembered


def ring_of(scan: RangeScan) -> Ring:
    """The scan's :class:`Ring`, computed once per sensor layout (keyed by its bearings)."""
    key = (scan.bearings_rad.tobytes(), scan.sector_width_rad)
    ring = _RINGS.get(key)
    if ring is None:
        bearings = np.asarray(scan.bearings_rad, dtype=np.float64)
        rel = np.mod(bearings - bearings[0], 2.0 * math.pi)
        order = np.argsort(rel)
        full = len(order) * scan.sector_width_rad >= 2.0 * math.pi - 1e-6
        steps = np.diff(rel[order])
        uniform = bool(np.all(np.abs(steps - scan.sector_width_rad) <= 1e-9))
        listed = tuple(order.tolist())
        in_order = listed == tuple(range(len(listed)))
        ring = Ring(None if in_order else listed, bool(full), uniform, None if in_order else order)
        if len(_RINGS) >= _RINGS_KEPT:
            _RINGS.clear()
        _RINGS[key] = ring
    return ring


def _split_runs(ranges: list[float], cfg: DetectionConfig) -> list[tuple[int, int]]:
    """Split one run of hit ranges into single-obstacle pieces, [start, stop) indices."""
    n = len(ranges)
    if n < 3:  # no interior peak: at most a jump
        if n == 2 and abs(ranges[1] - ranges[0]) > cfg.jump_m:
            return [(0, 1), (1, 2)]
        return [(0, n)]
    cuts = [0]
    jump_m = cfg.jump_m
    for i in range(1, len(ranges)):
        if abs(ranges[i] - ranges[i - 1]) > jump_m:
            cuts.append(i)
    cuts.append(len(ranges))
    if len(cuts) == 2 and len(ranges) < 3:
        return [(0, len(ranges))]
    pieces: list[tuple[int, int]] = []
    for a, b in itertools.pairwise(cuts):
        pieces.extend(_split_peaks(ranges, a, b, cfg.split_prominence_m))
    return pieces


def _split_peaks(ranges: list[float], a: int, b: int, prominence_m: float) -> list[tuple[int, int]]:
    """Split [a, b) at its most prominent interior peak, recursively."""
    if b - a < 3:
        return [(a, b)]
    seg = ranges[a:b]
    best_j, best_p = -1, prominence_m
    for j in range(1, len(seg) - 1):
        v = seg[j]
        if v >= seg[j - 1] and v >= seg[j + 1]:
            p = v - max(min(seg[:j]), min(seg[j + 1 :]))
            if p > best_p:
                best_j, best_p = j, p
    if best_j < 0:
        return [(a, b)]
    # The peak sector goes with the side whose neighbouring reading is nearer to it.
    j = a + best_j
    cut = j if abs(ranges[j] - ranges[j - 1]) > abs(ranges[j] - ranges[j + 1]) else j + 1
    return _split_peaks(ranges, a, cut, prominence_m) + _split_peaks(ranges, cut, b, prominence_m)


@dataclass(frozen=True)
class SectorView:
    """One scan's sectors in clockwise order, as plain lists and bytes (what the per-scan
    walks read: numpy's per-call overhead costs more than a handful of float operations).

    ``ranges_m``: metres (``nan`` unknown, ``inf`` free); ``directions_rad``: ENU, CCW from
    east; ``codes``: one byte per sector, :data:`UNKNOWN`, :data:`HIT` or :data:`FREE`, so that
    runs are found by a regular expression; ``ring``: the layout (:func:`ring_of`).
    """

    ring: Ring
    ranges_m: list[float]
    directions_rad: list[float]
    codes: bytes


UNKNOWN, HIT, FREE = 0, 1, 2
_HIT_RUNS = re.compile(b"\x01+")


def sector_view(scan: RangeScan, pose: PoseEnu) -> SectorView:
    """The scan seen from ``pose``, in clockwise order (:class:`SectorView`)."""
    ring = ring_of(scan)
    ranges = scan.distances_m
    directions = world_directions_rad(scan, pose)
    if ring.order is not None:
        ranges = ranges[ring.order_array]
        directions = directions[ring.order_array]
    # HIT (1) where finite, FREE (2) where +inf, UNKNOWN (0) where nan: two ufuncs, no
    # fancy indexing (np.isposinf is a Python-level wrapper)
    codes = np.isfinite(ranges).view(np.uint8) | ((ranges == math.inf).view(np.uint8) << 1)
    return SectorView(ring, ranges.tolist(), directions.tolist(), codes.tobytes())


def detect(scan: RangeScan, pose: PoseEnu, cfg: DetectionConfig) -> list[Detection]:
    """The obstacles one scan shows, seen from ``pose`` (the pose at ``scan.t_s``)."""
    view = sector_view(scan, pose)
    return [Detection(*raw) for raw in detect_raw(view, scan, pose, cfg)]


def _positions(start: int, a: int, b: int, n: int) -> list[int]:
    """Sector indices of walk positions [a, b) on a ring of n walked from ``start``."""
    a, b = a + start, b + start
    if b <= n:
        return list(range(a, b))
    if a >= n:
        return list(range(a - n, b - n))
    return [*range(a, n), *range(b - n)]


def detect_raw(
    view: SectorView, scan: RangeScan, pose: PoseEnu, cfg: DetectionConfig
) -> list[RawDetection]:
    """:func:`detect` as :data:`RawDetection` tuples, from the scan's :class:`SectorView`
    (which the tracker's coverage ring shares)."""
    codes = view.codes
    if HIT not in codes:
        return []
    inf = math.inf
    dist, dirs = view.ranges_m, view.directions_rad
    n = len(dist)
    full = view.ring.full
    # Runs of adjacent hits; a full circle starts the walk on a free sector (a run cannot
    # span it), or failing that on an unknown one.
    start = 0
    if full and (FREE in codes or UNKNOWN in codes):
        start = codes.find(FREE) if FREE in codes else codes.find(UNKNOWN)
        codes = codes[start:] + codes[:start]
    max_gap, jump_m = cfg.max_unknown_gap, cfg.jump_m
    runs: list[tuple[list[int], bool]] = []
    current: list[int] = []
    crossed = False
    end = 0  # walk position after the current run's last hit
    for match in _HIT_RUNS.finditer(codes):
        a, b = match.span()
        idx = _positions(start, a, b, n)
        if current:
            # A dropout inside an obstacle does not split it: bridge a short unknown gap
            # when the ranges on both sides agree.
            gap = a - end
            if (
                gap <= max_gap
                and codes.count(UNKNOWN, end, a) == gap
                and abs(dist[idx[0]] - dist[current[-1]]) <= jump_m
            ):
                current.extend(idx)
                crossed = True
                end = b
                continue
            runs.append((current, crossed))
        current, crossed, end = idx, False, b
    if current:
        runs.append((current, crossed))
    detections: list[RawDetection] = []
    uneven = not view.ring.uniform  # adjacent sectors may lie more than a width apart
    for run, crossed in runs:
        # A run without a bridged gap or a wrap is one slice of the lists.
        run_first, run_last = run[0], run[-1]
        if run_last - run_first + 1 == len(run):
            run_ranges = dist[run_first : run_last + 1]
            run_dirs = dirs[run_first : run_last + 1]
        else:
            run_ranges = [dist[k] for k in run]
            run_dirs = [dirs[k] for k in run]
        for a, b in _split_runs(run_ranges, cfg):
            idx = run[a:b]
            first, last = idx[0], idx[-1]
            before = (first - 1) % n if (full or first > 0) else None
            after = (last + 1) % n if (full or last < n - 1) else None
            truncated = crossed
            if not truncated:
                for nb in (before, after):
                    if nb is None or math.isnan(dist[nb]) or (dist[nb] < inf and nb not in idx):
                        truncated = True
                        break
            detections.append(
                _estimate(
                    run_ranges[a:b], run_dirs[a:b], scan, pose, cfg, truncated, crossed or uneven
                )
            )
    return detections


def _estimate(
    r: list[float],
    directions: list[float],
    scan: RangeScan,
    pose: PoseEnu,
    cfg: DetectionConfig,
    truncated: bool,
    may_gap: bool = True,
) -> RawDetection:
    """One cluster (its ranges and ENU directions, in clockwise order) -> a circle.

    ``may_gap``: the cluster may hold a gap (it bridges a dropout, or the sensor's sectors do
    not touch); without one, no gap can hide the nearest point and the search is skipped.
    """
    # Plain floats in one pass, the small steps written out: a cluster holds a handful of
    # sectors, where numpy's per-call overhead, and even a Python call's, costs more than the
    # arithmetic.
    w = scan.sector_width_rad
    half = w / 2.0
    n_idx = len(r)
    sx, sy = pose.x_m, pose.y_m
    far_m = 0.9 * scan.max_range_m
    radius_min, radius_max = cfg.radius_min_m, cfg.radius_max_m
    if n_idx == 1:
        # One sector says only "something within this width at r_min": take the largest
        # circle that fits it (a wide single beam becomes a wide obstacle, never a thin one),
        # on the sector's axis (its span is w, its middle its own direction).
        direction, r_min = directions[0], r[0]
        radius = _radius_from_half_width(r_min, half)
        radius = (
            radius_min if radius_min > radius else (radius_max if radius_max < radius else radius)
        )
        reach = r_min + radius
        return (
            scan.t_s,
            sx + reach * math.cos(direction),
            sy + reach * math.sin(direction),
            radius,
            r_min,
            1,
            False,
            sx,
            sy,
            wrap_pi(direction),
            w,
            truncated or r_min >= far_m,
            scan.source_id,
        )
    a = _unwrap(directions)  # ENU angles, decreasing along the clockwise walk
    a_first, a_last = a[0], a[-1]
    span = abs(a_first - a_last) + w  # angular width of the cluster, bridged gaps included
    middle = wrap_pi((a_first + a_last) / 2.0)
    r_min = min(r)
    m = r.index(r_min)  # the first nearest, as np.argmin
    # Sectors within the range tolerance of the nearest one may each hold the true nearest
    # point (centimetre rounding makes ties): the block of them bounds the centre's bearing,
    # and their inner edges are unknown, so they give no boundary point.
    near_m = r_min + cfg.range_tolerance_m
    last = n_idx - 1
    m_lo = m
    while m_lo > 0 and r[m_lo - 1] <= near_m:
        m_lo -= 1
    m_hi = m
    while m_hi < last and r[m_hi + 1] <= near_m:
        m_hi += 1
    # A bridged dropout next to the nearest block hides the true nearest point: every visible
    # sector then has its inner edge towards the gap, and r_min is unknown.
    gap_w = 1.5 * w
    gaps = range(m_lo - 1 if m_lo > 0 else 0, (m_hi if m_hi < last - 1 else last - 1) + 1)
    for g in gaps if may_gap else ():
        if abs(a[g + 1] - a[g]) > gap_w:
            hidden = _hidden_nearest(r, a, g, scan, pose, cfg, middle, span)
            if hidden is not None:
                return hidden
            m_lo = m_hi = m  # too few points for a free circle: the visible nearest
            break
    # Inner edges: a sector clockwise of the nearest block (smaller ENU angle) has its inner
    # edge at +w/2, one counter-clockwise of it at -w/2 (a - w/2 is the float a + (-w/2)).
    cos, sin = math.cos, math.sin
    px: list[float] = []
    py: list[float] = []
    for k in range(m_lo):
        edge = a[k] - half
        px.append(sx + r[k] * cos(edge))
        py.append(sy + r[k] * sin(edge))
    for k in range(m_hi + 1, n_idx):
        edge = a[k] + half
        px.append(sx + r[k] * cos(edge))
        py.append(sy + r[k] * sin(edge))
    theta_lo, theta_hi = a[m_hi] - half, a[m_lo] + half
    # The cluster's width bounds the true angular half-width phi: every hit sector touches the
    # circle, so over a span of n sectors 2 phi lies in [(n - 2) w, n w]; an end against an
    # unknown sector or near the maximum range may hide more of it, lifting the upper bound.
    open_end = truncated or r[0] >= far_m or r[-1] >= far_m
    # span >= w: (span - w) / 2 >= 0
    radius = _radius_from_half_width(r_min, (span - w) / 2.0)
    # ARC's middle bearing from the ends; the true one lies within the nearest sector.
    theta = (a_first + a_last) / 2.0
    theta = theta_lo if theta < theta_lo else (theta_hi if theta_hi < theta else theta)
    if len(px) >= 2 and cfg.method is CentreMethod.FIT:
        phi_lo = (span - 2.0 * w) / 2.0 if span > 2.0 * w else 0.0
        phi_hi = _PHI_MAX if open_end or span / 2.0 > _PHI_MAX else span / 2.0
        radius_lo = _radius_from_half_width(r_min, phi_lo)
        radius_lo = 1e-3 if radius_lo < 1e-3 else radius_lo
        radius_hi = _radius_from_half_width(r_min, phi_hi)
        radius_hi = radius_max if radius_max < radius_hi else radius_hi
        radius_hi = 1e-3 if radius_hi < 1e-3 else radius_hi
        radius0 = radius_lo if radius_lo > radius else radius
        radius0 = radius_hi if radius_hi < radius0 else radius0
        # A cluster that may be cut short takes the two-point circle only within its closed
        # width bound; else it starts from ARC (another circle through the same points is
        # often the wrong one there).
        seed_hi = (
            min(radius_hi, _radius_from_half_width(r_min, span / 2.0)) if open_end else radius_hi
        )
        fitted: tuple[float, float] | None
        if len(px) == 2:
            # The exact circle through both points, the fit's optimum, when inside the bounds.
            fitted = _two_point_circle(
                px[0] - sx,
                py[0] - sy,
                px[1] - sx,
                py[1] - sy,
                r_min,
                radius0,
                theta_lo,
                theta_hi,
                radius_lo,
                seed_hi,
            )
            if fitted is None:
                fitted = _fit(
                    sx,
                    sy,
                    r_min,
                    px,
                    py,
                    theta,
                    radius0,
                    (theta_lo, theta_hi),
                    (radius_lo, radius_hi),
                    cfg.fit_iterations,
                    seeded=False,
                )
        else:
            fitted = _fit(
                sx,
                sy,
                r_min,
                px,
                py,
                theta,
                radius0,
                (theta_lo, theta_hi),
                (radius_lo, radius_hi),
                cfg.fit_iterations,
                seeded=not open_end,
                seed_radius_hi=seed_hi,
            )
        if fitted is not None:
            theta, radius = fitted
    shaped = n_idx >= 3 and radius_min <= radius <= radius_max
    # the clamps as conditionals: the builtins' call costs more than the comparison
    radius = radius_min if radius_min > radius else (radius_max if radius_max < radius else radius)
    reach = r_min + radius
    return (
        scan.t_s,
        sx + reach * cos(theta),
        sy + reach * sin(theta),
        radius,
        r_min,
        n_idx,
        shaped,
        sx,
        sy,
        middle,
        span,
        open_end,
        scan.source_id,
    )


def _hidden_nearest(
    r: list[float],
    a: list[float],
    gap: int,
    scan: RangeScan,
    pose: PoseEnu,
    cfg: DetectionConfig,
    middle: float,
    span: float,
) -> RawDetection | None:
    """A cluster whose nearest point a bridged dropout hides (between positions ``gap`` and
    ``gap + 1``): every visible sector's inner edge faces the gap, and r_min is unknown, so a
    free algebraic circle through them; None when they give none (fewer than three points,
    collinear)."""
    sx, sy = pose.x_m, pose.y_m
    px, py = _edge_points(sx, sy, r, a, scan.sector_width_rad, gap + 1, gap)
    circle = _kasa_circle(px, py)
    if circle is None or not circle[2] > 0.0:
        return None
    cx, cy, radius = circle
    radius_c = min(max(radius, cfg.radius_min_m), cfg.radius_max_m)
    theta = math.atan2(cy - sy, cx - sx)
    reach = math.hypot(cx - sx, cy - sy) - radius + radius_c
    n_idx = len(r)
    return (
        scan.t_s,
        sx + reach * math.cos(theta),
        sy + reach * math.sin(theta),
        radius_c,
        max(reach - radius_c, 0.0),
        n_idx,
        n_idx >= 3 and cfg.radius_min_m <= radius <= cfg.radius_max_m,
        sx,
        sy,
        middle,
        span,
        True,
        scan.source_id,
    )


def _kasa_circle(px: list[float], py: list[float]) -> tuple[float, float, float] | None:
    """Algebraic (Kasa) circle through points: exact for points on a circle, None if fewer
    than three or collinear. The least-squares fit of ``x^2 + y^2 = a x + b y + c`` is the
    same in coordinates about the points' mean, where the 3x3 normal equations split into
    ``c`` and a 2x2 system (solved in floats)."""
    n = len(px)
    if n < 3:
        return None
    mx = math.fsum(px) / n
    my = math.fsum(py) / n
    suu = suv = svv = szu = szv = sz = 0.0
    for x, y in zip(px, py, strict=True):
        u, v = x - mx, y - my
        z = u * u + v * v
        suu += u * u
        suv += u * v
        svv += v * v
        szu += z * u
        szv += z * v
        sz += z
    det = suu * svv - suv * suv
    if not det > 1e-12 * (suu + svv) ** 2:
        return None  # collinear (rank < 3)
    half_a = (szu * svv - szv * suv) / det / 2.0
    half_b = (suu * szv - suv * szu) / det / 2.0
    r2 = sz / n + half_a * half_a + half_b * half_b
    if not math.isfinite(r2) or r2 <= 0.0:
        return None
    return mx + half_a, my + half_b, math.sqrt(r2)


_PHI_MAX = math.pi / 2.0 - 1e-3  # a half-width just short of a half-turn: R stays finite


def _radius_from_half_width(r_min: float, phi: float) -> float:
    """Circle radius seen at angular half-width phi with nearest range r_min: sin(phi) = R/(r+R).
    phi is taken within [0, _PHI_MAX]."""
    sin_phi = math.sin(0.0 if phi < 0.0 else (_PHI_MAX if phi > _PHI_MAX else phi))
    return r_min * sin_phi / (1.0 - sin_phi)


def _unwrap(angles_rad: list[float]) -> list[float]:
    """np.unwrap (period 2 pi) of a short list, in floats: each step of pi or more is moved by
    whole turns into [-pi, pi), a step of exactly +pi stays +pi. Angles spread over less than
    pi have no such step: the input list itself is returned."""
    if max(angles_rad) - min(angles_rad) < math.pi:
        return angles_rad
    out = [angles_rad[0]]
    correction = 0.0
    for prev, cur in itertools.pairwise(angles_rad):
        step = cur - prev
        if abs(step) >= math.pi:
            wrapped = (step + math.pi) % (2.0 * math.pi) - math.pi
            if wrapped == -math.pi and step > 0.0:
                wrapped = math.pi
            correction += wrapped - step
        out.append(cur + correction)
    return out


def _edge_points(
    sx: float, sy: float, r: list[float], a: list[float], w: float, m_lo: int, m_hi: int
) -> tuple[list[float], list[float]]:
    """Inner-edge boundary points of the sectors outside the nearest block [m_lo, m_hi]: a
    sector clockwise of it (index > m_hi) has its inner edge at +w/2, one before it at -w/2."""
    px: list[float] = []
    py: list[float] = []
    half = w / 2.0
    for k in range(len(r)):
        if m_lo <= k <= m_hi:
            continue
        edge = a[k] + (half if k > m_hi else -half)
        px.append(sx + r[k] * math.cos(edge))
        py.append(sy + r[k] * math.sin(edge))
    return px, py


def _two_point_circle(
    q1x: float,
    q1y: float,
    q2x: float,
    q2y: float,
    r_min: float,
    radius0: float,
    theta_lo: float,
    theta_hi: float,
    radius_lo: float,
    radius_hi: float,
) -> tuple[float, float] | None:
    """The circle through two points ``q1``, ``q2`` (relative to the sensor) whose nearest range
    is ``r_min``: (theta, R) within the bounds, the root nearest ``radius0`` if both are, else
    None (see :func:`_constrained_seed`). Both points are on it: no iteration improves on it."""
    det = q1x * q2y - q1y * q2x
    if abs(det) <= 1e-9 * (q1x * q1x + q1y * q1y + q2x * q2x + q2y * q2y):
        return None
    r2 = r_min * r_min
    a1 = (q1x * q1x + q1y * q1y - r2) / 2.0
    a2 = (q2x * q2x + q2y * q2y - r2) / 2.0
    # c = c0 + D c1 solves both point equations for any D.
    c0x = (q2y * a1 - q1y * a2) / det
    c0y = (q1x * a2 - q2x * a1) / det
    c1x = r_min * (q2y - q1y) / det
    c1y = r_min * (q1x - q2x) / det
    qa = c1x * c1x + c1y * c1y - 1.0
    qb = c0x * c1x + c0y * c1y
    qc = c0x * c0x + c0y * c0y
    if abs(qa) < 1e-12:
        roots: tuple[float, ...] = (-qc / (2.0 * qb),) if qb != 0.0 else ()
    else:
        disc = qb * qb - qa * qc
        if disc < 0.0:
            return None
        root = math.sqrt(disc)
        roots = ((-qb + root) / qa, (-qb - root) / qa)
    best: tuple[float, float] | None = None
    for d in roots:
        radius = d - r_min
        if not radius_lo <= radius <= radius_hi:
            continue
        theta = math.atan2(c0y + d * c1y, c0x + d * c1x)
        # the theta bounds may sit a turn away from atan2's (-pi, pi]
        theta += TWO_PI * round((theta_lo - theta) / TWO_PI)
        if not theta_lo - 1e-9 <= theta <= theta_hi + 1e-9:
            continue
        if best is None or abs(radius - radius0) < abs(best[1] - radius0):
            best = (theta, radius)
    return best


def _constrained_seed(
    sx: float,
    sy: float,
    r_min: float,
    px: list[float],
    py: list[float],
    radius0: float,
    theta_bounds: tuple[float, float],
    radius_bounds: tuple[float, float],
) -> tuple[float, float, bool] | None:
    """Closed-form start for :func:`_fit`: (theta, R, exact), or None.

    With the centre ``c = D u(theta)`` relative to the sensor, ``D = r_min + R``, a point q on
    the circle satisfies ``q . c - r_min D = (|q|^2 - r_min^2) / 2`` -- linear in
    ``(c_x, c_y, D)``. Two points: ``c`` is affine in ``D``, and ``|c| = D`` is a quadratic in
    ``D``, solved exactly (a zero-residual circle, the fit's optimum when inside the bounds;
    the root nearest ``radius0`` of those inside them). More points: the linear least-squares
    ``(c_x, c_y, D)`` gives theta, and ``D`` for that theta in closed form,
    ``D = sum A_k b_k / sum b_k^2`` with ``b_k = q_k . u - r_min``. ``exact``: the two-point
    circle, which fits both points exactly, so no iteration can improve on it.
    """
    if len(px) == 2:
        two = _two_point_circle(
            px[0] - sx,
            py[0] - sy,
            px[1] - sx,
            py[1] - sy,
            r_min,
            radius0,
            theta_bounds[0],
            theta_bounds[1],
            radius_bounds[0],
            radius_bounds[1],
        )
        return None if two is None else (two[0], two[1], True)
    qs = [(x - sx, y - sy) for x, y in zip(px, py, strict=True)]
    rhs = [(qx * qx + qy * qy - r_min * r_min) / 2.0 for qx, qy in qs]
    # Normal equations of the rows (q_x, q_y, -r_min) . (c_x, c_y, D) = A_k.
    sxx = sxy = syy = sx1 = sy1 = bx = by = b1 = 0.0
    for (qx, qy), a_k in zip(qs, rhs, strict=True):
        sxx += qx * qx
        sxy += qx * qy
        syy += qy * qy
        sx1 += qx
        sy1 += qy
        bx += qx * a_k
        by += qy * a_k
        b1 += a_k
    n = float(len(qs))
    m13, m23, m33 = -r_min * sx1, -r_min * sy1, n * r_min * r_min
    b3 = -r_min * b1
    det = (
        sxx * (syy * m33 - m23 * m23)
        - sxy * (sxy * m33 - m23 * m13)
        + m13 * (sxy * m23 - syy * m13)
    )
    if not math.isfinite(det) or abs(det) <= 1e-12 * (sxx + syy + m33) ** 3:
        return None
    cx = bx * (syy * m33 - m23 * m23) - sxy * (by * m33 - m23 * b3) + m13 * (by * m23 - syy * b3)
    cy = sxx * (by * m33 - b3 * m23) - bx * (sxy * m33 - m23 * m13) + m13 * (sxy * b3 - by * m13)
    theta = math.atan2(cy / det, cx / det)
    theta += 2.0 * math.pi * round((theta_bounds[0] - theta) / (2.0 * math.pi))
    theta = min(max(theta, theta_bounds[0]), theta_bounds[1])
    ux, uy = math.cos(theta), math.sin(theta)
    num = den = 0.0
    for (qx, qy), a_k in zip(qs, rhs, strict=True):
        b_k = qx * ux + qy * uy - r_min
        num += a_k * b_k
        den += b_k * b_k
    if den <= 0.0:
        return None
    radius = min(max(num / den - r_min, radius_bounds[0]), radius_bounds[1])
    return theta, radius, False


def _fit(
    sx: float,
    sy: float,
    r_min: float,
    px: list[float],
    py: list[float],
    theta0: float,
    radius0: float,
    theta_bounds: tuple[float, float],
    radius_bounds: tuple[float, float],
    iterations: int,
    seeded: bool = True,
    seed_radius_hi: float = math.inf,
) -> tuple[float, float] | None:
    """Box-constrained Gauss-Newton (Levenberg-damped) for (theta, R); None if it diverges.

    The residual of boundary point p is e = |p - C| - R with C = S + (r_min + R) u(theta);
    the normal equations of (theta, R) are summed over the points in floats. ``seeded``: start
    from :func:`_constrained_seed` (its exact two-point circle is returned as it is), else from
    ``theta0``, ``radius0`` (the ARC estimate; the detector asks for that when the cluster may
    be cut short, where another circle through the same points is often the wrong one). It
    stops once the step it took, after the bounds, is below 1e-5 (rad and m): converging
    quadratically, what is left is far below a millimetre.
    """
    seed = (
        _constrained_seed(
            sx,
            sy,
            r_min,
            px,
            py,
            radius0,
            theta_bounds,
            (radius_bounds[0], min(radius_bounds[1], seed_radius_hi)),
        )
        if seeded
        else None
    )
    if seed is None:
        theta, radius = theta0, radius0
    else:
        theta, radius, exact = seed
        if exact:
            return theta, radius
    damping = 1e-6
    points = list(zip(px, py, strict=True))
    hypot, cos, sin = math.hypot, math.cos, math.sin
    theta_lo, theta_hi = theta_bounds
    radius_lo, radius_hi = radius_bounds
    for _ in range(iterations):
        ux, uy = cos(theta), sin(theta)
        reach = r_min + radius
        cx = sx + reach * ux
        cy = sy + reach * uy
        a11 = a12 = a22 = b1 = b2 = 0.0
        for x_k, y_k in points:
            vx = x_k - cx
            vy = y_k - cy
            rho = hypot(vx, vy) or 1e-9  # a point at the centre: no normal, no division
            e = rho - radius
            # d e / d theta and d e / d R, with n = v / rho the point's outward normal
            j_theta = reach * (vx * uy - vy * ux) / rho
            j_radius = -(vx * ux + vy * uy) / rho - 1.0
            a11 += j_theta * j_theta
            a12 += j_theta * j_radius
            a22 += j_radius * j_radius
            b1 -= j_theta * e
            b2 -= j_radius * e
        a11 += damping
        a22 += damping
        det = a11 * a22 - a12 * a12
        if not det > 0.0 or det == math.inf:
            return None
        new_theta = theta + (b1 * a22 - b2 * a12) / det
        new_theta = (
            theta_lo if new_theta < theta_lo else (theta_hi if theta_hi < new_theta else new_theta)
        )
        new_radius = radius + (a11 * b2 - a12 * b1) / det
        new_radius = (
            radius_lo
            if new_radius < radius_lo
            else (radius_hi if radius_hi < new_radius else new_radius)
        )
        step_theta, step_radius = new_theta - theta, new_radius - radius
        theta, radius = new_theta, new_radius
        if -1e-5 < step_theta < 1e-5 and -1e-5 < step_radius < 1e-5:
            break
    if not (math.isfinite(theta) and math.isfinite(radius)):
        return None
    return theta, radius  # theta only feeds cos / sin: any turn
