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
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.frames import (
    bearing_ned_from_body_frd,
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
        return all(math.isfinite(v) for v in (self.t_s, self.x_m, self.y_m, self.psi_rad))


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


def world_directions_rad(scan: RangeScan, pose: PoseEnu) -> NDArray[np.float64]:
    """ENU direction angles (CCW from east) of the scan's sector centres, shape (N,)."""
    if scan.frame is ScanFrame.BODY_FRD:
        bearing_ned = bearing_ned_from_body_frd(
            scan.bearings_rad, yaw_ned_from_psi_enu(pose.psi_rad)
        )
    else:
        bearing_ned = scan.bearings_rad
    return np.asarray(psi_enu_from_yaw_ned(np.asarray(bearing_ned)), dtype=np.float64)


def _ring_order(scan: RangeScan) -> tuple[NDArray[np.int64], bool]:
    """Sector indices in clockwise order and whether the scan closes a full circle."""
    order = np.argsort(np.mod(scan.bearings_rad - scan.bearings_rad[0], 2.0 * math.pi))
    full = len(order) * scan.sector_width_rad >= 2.0 * math.pi - 1e-6
    return order.astype(np.int64), bool(full)


def _split_runs(ranges: list[float], cfg: DetectionConfig) -> list[tuple[int, int]]:
    """Split one run of hit ranges into single-obstacle pieces, [start, stop) indices."""
    cuts = [0]
    for i in range(1, len(ranges)):
        if abs(ranges[i] - ranges[i - 1]) > cfg.jump_m:
            cuts.append(i)
    cuts.append(len(ranges))
    pieces: list[tuple[int, int]] = []
    for a, b in itertools.pairwise(cuts):
        pieces.extend(_split_peaks(ranges, a, b, cfg.split_prominence_m))
    return pieces


def _split_peaks(
    ranges: list[float], a: int, b: int, prominence_m: float
) -> list[tuple[int, int]]:
    """Split [a, b) at its most prominent interior peak, recursively."""
    if b - a < 3:
        return [(a, b)]
    seg = ranges[a:b]
    best_j, best_p = -1, prominence_m
    for j in range(1, len(seg) - 1):
        if seg[j] >= seg[j - 1] and seg[j] >= seg[j + 1]:
            p = seg[j] - max(min(seg[:j]), min(seg[j + 1 :]))
            if p > best_p:
                best_j, best_p = j, p
    if best_j < 0:
        return [(a, b)]
    # The peak sector goes with the side whose neighbouring reading is nearer to it.
    j = a + best_j
    cut = j if abs(ranges[j] - ranges[j - 1]) > abs(ranges[j] - ranges[j + 1]) else j + 1
    return _split_peaks(ranges, a, cut, prominence_m) + _split_peaks(ranges, cut, b, prominence_m)


def detect(scan: RangeScan, pose: PoseEnu, cfg: DetectionConfig) -> list[Detection]:
    """The obstacles one scan shows, seen from ``pose`` (the pose at ``scan.t_s``)."""
    order, full = _ring_order(scan)
    dist_a = scan.distances_m[order]
    hit_a = np.isfinite(dist_a)
    if not hit_a.any():
        return []
    # The walk below reads one sector at a time: lists, not numpy element access.
    dist = dist_a.tolist()
    dirs = world_directions_rad(scan, pose)[order].tolist()
    hit = hit_a.tolist()
    unknown = np.isnan(dist_a).tolist()
    n = len(dist)
    # Runs of adjacent hits; a full circle starts the walk on a free sector (a run cannot
    # span it), or failing that on an unknown one.
    if full and not hit_a.all():
        free = np.nonzero(np.isposinf(dist_a))[0]
        start = int(free[0]) if free.size else int(np.nonzero(~hit_a)[0][0])
        walk = [(start + k) % n for k in range(n)]
    else:
        walk = list(range(n))
    runs: list[list[int]] = []
    bridged: list[bool] = []
    current: list[int] = []
    gap: list[int] = []  # unknown sectors since the last hit of ``current``
    crossed = False
    for k in walk:
        if hit[k]:
            if current and gap:
                # A dropout inside an obstacle does not split it: bridge a short unknown gap
                # when the ranges on both sides agree.
                if (
                    len(gap) <= cfg.max_unknown_gap
                    and abs(dist[k] - dist[current[-1]]) <= cfg.jump_m
                ):
                    crossed = True
                else:
                    runs.append(current)
                    bridged.append(crossed)
                    current, crossed = [], False
            gap = []
            current.append(k)
        elif unknown[k] and current:
            gap.append(k)
        else:
            if current:
                runs.append(current)
                bridged.append(crossed)
            current, gap, crossed = [], [], False
    if current:
        runs.append(current)
        bridged.append(crossed)
    detections: list[Detection] = []
    for run, crossed in zip(runs, bridged, strict=True):
        run_ranges = [dist[k] for k in run]
        for a, b in _split_runs(run_ranges, cfg):
            idx = run[a:b]
            before = (idx[0] - 1) % n if (full or idx[0] > 0) else None
            after = (idx[-1] + 1) % n if (full or idx[-1] < n - 1) else None
            truncated = crossed or any(
                nb is None or unknown[nb] or (hit[nb] and nb not in idx) for nb in (before, after)
            )
            detections.append(_estimate(idx, dist, dirs, scan, pose, cfg, truncated))
    return detections


def _estimate(
    idx: list[int],
    dist: list[float],
    dirs: list[float],
    scan: RangeScan,
    pose: PoseEnu,
    cfg: DetectionConfig,
    truncated: bool,
) -> Detection:
    # Plain floats: a cluster holds a handful of sectors, where numpy's per-call overhead
    # costs more than the arithmetic.
    w = scan.sector_width_rad
    r = [dist[k] for k in idx]
    a = _unwrap([dirs[k] for k in idx])  # ENU angles, decreasing along the clockwise walk
    n_idx = len(r)
    span = abs(a[0] - a[-1]) + w  # angular width of the cluster, bridged gaps included
    r_min = min(r)
    m = r.index(r_min)  # the first nearest, as np.argmin
    # Sectors within the range tolerance of the nearest one may each hold the true nearest
    # point (centimetre rounding makes ties): the block of them bounds the centre's bearing,
    # and their inner edges are unknown, so they give no boundary point.
    near = [v <= r_min + cfg.range_tolerance_m for v in r]
    m_lo = m
    while m_lo > 0 and near[m_lo - 1]:
        m_lo -= 1
    m_hi = m
    while m_hi < n_idx - 1 and near[m_hi + 1]:
        m_hi += 1
    # A bridged dropout next to the nearest block hides the true nearest point: every visible
    # sector then has its inner edge towards the gap, and r_min is unknown.
    gaps = [
        g for g in range(n_idx - 1) if abs(a[g + 1] - a[g]) > 1.5 * w and m_lo - 1 <= g <= m_hi
    ]
    hidden_nearest = bool(gaps)
    if hidden_nearest:
        m_hi, m_lo = int(gaps[0]), int(gaps[0]) + 1  # the walk crosses the gap between them
    # Inner edges: a sector clockwise of the nearest block (smaller ENU angle) has its inner
    # edge at +w/2, one counter-clockwise of it at -w/2.
    px, py = _edge_points(pose, r, a, w, m_lo, m_hi)
    if hidden_nearest:
        circle = _kasa_circle(np.array(px), np.array(py))
        if circle is not None and circle[2] > 0.0:
            cx, cy, radius = circle
            radius_c = min(max(radius, cfg.radius_min_m), cfg.radius_max_m)
            theta = math.atan2(cy - pose.y_m, cx - pose.x_m)
            reach = math.hypot(cx - pose.x_m, cy - pose.y_m) - radius + radius_c
            return Detection(
                t_s=scan.t_s,
                x_m=pose.x_m + reach * math.cos(theta),
                y_m=pose.y_m + reach * math.sin(theta),
                radius_m=radius_c,
                range_m=max(reach - radius_c, 0.0),
                n_sectors=n_idx,
                sensor_x_m=pose.x_m,
                sensor_y_m=pose.y_m,
                direction_rad=float(wrap_pi(float(a[0] + a[-1]) / 2.0)),
                width_rad=span,
                shaped=n_idx >= 3 and cfg.radius_min_m <= radius <= cfg.radius_max_m,
                truncated=True,
                source_id=scan.source_id,
            )
        m_lo = m_hi = m  # too few points for a free circle: fall back to the visible nearest
        px, py = _edge_points(pose, r, a, w, m, m)
    theta_bounds = (float(a[max(m_hi, m_lo)]) - w / 2.0, float(a[min(m_lo, m_hi)]) + w / 2.0)
    # The cluster's width bounds the true angular half-width phi: every hit sector touches the
    # circle, so over a span of n sectors 2 phi lies in [(n - 2) w, n w]; an end against an
    # unknown sector or near the maximum range may hide more of it, lifting the upper bound.
    open_end = truncated or float(max(r[0], r[-1])) >= 0.9 * scan.max_range_m
    phi = max((span - w) / 2.0, 0.0)
    phi_lo = max((span - 2.0 * w) / 2.0, 0.0)
    phi_hi = math.pi / 2.0 - 1e-3 if open_end else min(span / 2.0, math.pi / 2.0 - 1e-3)
    radius = _radius_from_half_width(r_min, phi)
    if n_idx == 1:
        # One sector says only "something within this width at r_min": take the largest
        # circle that fits it (a wide single beam becomes a wide obstacle, never a thin one).
        radius = _radius_from_half_width(r_min, span / 2.0)
    radius_lo = _radius_from_half_width(r_min, phi_lo)
    radius_hi = min(_radius_from_half_width(r_min, phi_hi), cfg.radius_max_m)
    # ARC's middle bearing from the ends; the true one lies within the nearest sector.
    theta = float(a[0] + a[-1]) / 2.0
    theta = min(max(theta, theta_bounds[0]), theta_bounds[1])
    if cfg.method is CentreMethod.FIT and len(px) >= 2:
        fitted = _fit(
            pose.x_m,
            pose.y_m,
            r_min,
            px,
            py,
            theta,
            min(max(radius, radius_lo, 1e-3), radius_hi),
            theta_bounds,
            (max(radius_lo, 1e-3), max(radius_hi, 1e-3)),
            cfg.fit_iterations,
        )
        if fitted is not None:
            theta, radius = fitted
    shaped = n_idx >= 3 and cfg.radius_min_m <= radius <= cfg.radius_max_m
    radius = min(max(radius, cfg.radius_min_m), cfg.radius_max_m)
    reach = r_min + radius
    return Detection(
        t_s=scan.t_s,
        x_m=pose.x_m + reach * math.cos(theta),
        y_m=pose.y_m + reach * math.sin(theta),
        radius_m=radius,
        range_m=r_min,
        n_sectors=n_idx,
        sensor_x_m=pose.x_m,
        sensor_y_m=pose.y_m,
        direction_rad=float(wrap_pi(float(a[0] + a[-1]) / 2.0)),
        width_rad=span,
        shaped=shaped,
        truncated=open_end,
        source_id=scan.source_id,
    )


def _kasa_circle(
    px: NDArray[np.float64], py: NDArray[np.float64]
) -> tuple[float, float, float] | None:
    """Algebraic (Kasa) circle through points: exact for points on a circle, None if < 3."""
    if px.size < 3:
        return None
    design = np.column_stack([px, py, np.ones_like(px)])
    rhs = px * px + py * py
    solution, _, rank, _ = np.linalg.lstsq(design, rhs, rcond=None)
    if rank < 3:
        return None
    cx, cy = solution[0] / 2.0, solution[1] / 2.0
    r2 = solution[2] + cx * cx + cy * cy
    if not math.isfinite(r2) or r2 <= 0.0:
        return None
    return float(cx), float(cy), math.sqrt(r2)


def _radius_from_half_width(r_min: float, phi: float) -> float:
    """Circle radius seen at angular half-width phi with nearest range r_min: sin(phi) = R/(r+R)."""
    sin_phi = math.sin(min(max(phi, 0.0), math.pi / 2.0 - 1e-3))
    return r_min * sin_phi / (1.0 - sin_phi)


def _unwrap(angles_rad: list[float]) -> list[float]:
    """np.unwrap (period 2 pi) of a short list, in floats: each step of pi or more is moved by
    whole turns into [-pi, pi), a step of exactly +pi stays +pi."""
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
    pose: PoseEnu, r: list[float], a: list[float], w: float, m_lo: int, m_hi: int
) -> tuple[list[float], list[float]]:
    """Inner-edge boundary points of the sectors outside the nearest block [m_lo, m_hi]: a
    sector clockwise of it (index > m_hi) has its inner edge at +w/2, one before it at -w/2."""
    px: list[float] = []
    py: list[float] = []
    for k, (r_k, a_k) in enumerate(zip(r, a, strict=True)):
        if m_lo <= k <= m_hi:
            continue
        edge = a_k + (w / 2.0 if k > m_hi else -w / 2.0)
        px.append(pose.x_m + r_k * math.cos(edge))
        py.append(pose.y_m + r_k * math.sin(edge))
    return px, py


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
) -> tuple[float, float] | None:
    """Box-constrained Gauss-Newton (Levenberg-damped) for (theta, R); None if it diverges.

    The residual of boundary point p is e = |p - C| - R with C = S + (r_min + R) u(theta);
    the normal equations of (theta, R) are summed over the points in floats.
    """
    theta, radius = theta0, radius0
    damping = 1e-6
    points = list(zip(px, py, strict=True))
    for _ in range(iterations):
        ux, uy = math.cos(theta), math.sin(theta)
        reach = r_min + radius
        cx = sx + reach * ux
        cy = sy + reach * uy
        a11 = a12 = a22 = b1 = b2 = 0.0
        for x_k, y_k in points:
            vx = x_k - cx
            vy = y_k - cy
            rho = max(math.hypot(vx, vy), 1e-9)
            nx, ny = vx / rho, vy / rho
            e = rho - radius
            j_theta = -reach * (ny * ux - nx * uy)
            j_radius = -(nx * ux + ny * uy) - 1.0
            a11 += j_theta * j_theta
            a12 += j_theta * j_radius
            a22 += j_radius * j_radius
            b1 -= j_theta * e
            b2 -= j_radius * e
        a11 += damping
        a22 += damping
        det = a11 * a22 - a12 * a12
        if not math.isfinite(det) or det <= 0.0:
            return None
        d_theta = (b1 * a22 - b2 * a12) / det
        d_radius = (a11 * b2 - a12 * b1) / det
        theta = min(max(theta + d_theta, theta_bounds[0]), theta_bounds[1])
        radius = min(max(radius + d_radius, radius_bounds[0]), radius_bounds[1])
        if abs(d_theta) < 1e-7 and abs(d_radius) < 1e-6:
            break
    if not (math.isfinite(theta) and math.isfinite(radius)):
        return None
    return float(wrap_pi(theta)), radius
