"""One scan -> straight segments (walls, box faces): fitted lines with their end points, ENU.

A pure function, :func:`extract_segments`, with typed output (:class:`Segment`); not yet fed
to the tracker or the guidance, which take circles today. Steps, on one scan seen from the vehicle
pose at the scan's time:

1. **Runs.** Sectors in clockwise order (wrapping round a full-circle scan); a run is a stretch
   of adjacent hit sectors, split where the range jumps by more than a face seen at
   ``min_incidence_rad`` would step (plus ``jump_m``) and at every
   interior range peak more prominent than ``peak_prominence_m`` (seen from outside, the
   ranges to one straight face fall to a single minimum, at the foot of the perpendicular, and
   rise again; two faces meeting in a concave corner show a peak between them).
2. **Points on the face.** A sector reads the nearest return within its width
   (``sitl.sensors.range``); away from the run's nearest sector that return lies on the
   sector's *inner* edge (the one towards the nearest sector), so ``(range, inner edge)`` is a
   point exactly on the face, noise aside. The nearest sector's own return lies at an unknown
   bearing inside it and is left out of the fit while there are enough others.
3. **Lines.** Split and merge: a total-least-squares line through the points (the principal
   axis); where the largest perpendicular residual exceeds ``max_residual_m`` the points are
   split at the one farthest from the chord of the first and last, recursively (a box's corner
   becomes two faces). Lines of fewer than ``min_points`` points or shorter than
   ``min_length_m`` are dropped.
4. **End points.** The true end of a face seen in a run's last sector lies between that
   sector's inner edge (the last point) and its outer edge: the end is put halfway, on the
   fitted line, so its error is at most half a sector's span along the face. When that outer
   edge meets the line only out of range (a face seen grazing), the end is the last point seen.
   An end that was not pinned down is ``truncated`` (the face may go on): its next sector does
   not read free (unknown, or another return behind a jump), it meets the edge of a partial
   scan, it lies at the maximum range, or it was seen grazing.

Accuracy on the SITL's ray-cast of a 0.1 m thick wall (72 sectors of 5 degrees, 5 m range) at
1.5, 3 and 4 m, turned 0, 30 and 60 degrees from facing the sensor (held by
tests/test_perception_segments.py): the direction within 1.1 degrees and the ends within 0.30 m
(0.09 m where the wall faces the sensor), without noise and with 2 cm of range noise alike; a
box's corner within 0.05 m. An end's error is bounded by the sector's span along the face, which
grows as the face turns away from the sensor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.perception.detect import PoseEnu, world_directions_rad
from geoavoid_mav.perception.scan import RangeScan

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SegmentConfig:
    """Extraction settings (metres; counts)."""

    # A range step between neighbours ends a run when larger than jump_m plus what a face
    # seen at ``min_incidence_rad`` from its ray would give (a grazing wall steps fast).
    jump_m: float = 0.3
    min_incidence_rad: float = math.radians(15.0)
    peak_prominence_m: float = 0.1  # an interior range peak this prominent splits a run
    max_residual_m: float = 0.06  # a line whose points stray farther than this is split
    min_points: int = 3  # points a line needs (two would fit anything)
    min_length_m: float = 0.2  # shorter lines are dropped
    max_range_margin_m: float = 0.05  # a return this close to max range may be cut short


@dataclass(frozen=True)
class Segment:
    """One straight face seen in one scan, local ENU metres.

    ``start`` is the clockwise-first end seen from the sensor, ``end`` the last;
    ``direction_rad``: ENU angle (CCW from east) from start to end; ``range_m``: distance from
    the sensor to the segment; ``rms_m``: RMS perpendicular residual of the fit; ``n_points``:
    points fitted; ``start_truncated`` / ``end_truncated``: that end was not seen (step 4 of
    the module docstring).
    """

    t_s: float
    start_x_m: float
    start_y_m: float
    end_x_m: float
    end_y_m: float
    direction_rad: float
    range_m: float
    rms_m: float
    n_points: int
    start_truncated: bool
    end_truncated: bool
    source_id: int

    @property
    def length_m(self) -> float:
        return math.hypot(self.end_x_m - self.start_x_m, self.end_y_m - self.start_y_m)


def _clockwise_order(scan: RangeScan) -> tuple[NDArray[np.int64], bool]:
    """Sector indices in clockwise order, and whether the sectors close a full circle."""
    rel = np.mod(scan.bearings_rad - scan.bearings_rad[0], 2.0 * math.pi)
    order = np.argsort(rel, kind="stable")
    full = len(order) * scan.sector_width_rad >= 2.0 * math.pi - 1e-6
    return order, bool(full)


def _runs(ranges: FloatArray, full: bool, width_rad: float,
          cfg: SegmentConfig) -> list[tuple[int, int]]:
    """Runs [a, b] (inclusive, indices into ``ranges``; b may pass the end on a full circle,
    read modulo n) of hit sectors, split at jumps and interior peaks."""
    n = ranges.size
    step = math.tan(width_rad) / math.tan(cfg.min_incidence_rad)
    hit = np.isfinite(ranges)
    if not hit.any():
        return []
    start = 0
    if full and hit.all():
        start = 0  # a closed ring of hits: cut it at sector 0
    elif full:
        start = int(np.flatnonzero(~hit)[0])  # begin on a gap so no run wraps
    runs: list[tuple[int, int]] = []
    k = start
    end = start + n if full else n
    while k < end:
        if not hit[k % n]:
            k += 1
            continue
        a = k
        while k + 1 < end and hit[(k + 1) % n]:
            r0, r1 = float(ranges[k % n]), float(ranges[(k + 1) % n])
            if abs(r1 - r0) > cfg.jump_m + min(r0, r1) * step:
                break
            k += 1
        runs.extend(_split_peaks(ranges, a, k, cfg.peak_prominence_m))
        k += 1
    return runs


def _split_peaks(ranges: FloatArray, a: int, b: int, prominence_m: float) -> list[tuple[int, int]]:
    """Split run [a, b] at interior range maxima more prominent than ``prominence_m``."""
    n = ranges.size
    r = [float(ranges[i % n]) for i in range(a, b + 1)]
    for j in range(1, len(r) - 1):
        if r[j] >= r[j - 1] and r[j] >= r[j + 1]:
            prominence = r[j] - max(min(r[:j]), min(r[j + 1:]))
            if prominence > prominence_m:
                return [(a, a + j - 1), *_split_peaks(ranges, a + j, b, prominence_m)]
    return [(a, b)]


def _fit_line(px: FloatArray, py: FloatArray) -> tuple[float, float, float, float, FloatArray]:
    """Total least squares: centroid (cx, cy), unit direction (ux, uy), signed residuals."""
    cx, cy = float(px.mean()), float(py.mean())
    dx, dy = px - cx, py - cy
    sxx, syy, sxy = float(dx @ dx), float(dy @ dy), float(dx @ dy)
    theta = 0.5 * math.atan2(2.0 * sxy, sxx - syy)  # principal axis
    ux, uy = math.cos(theta), math.sin(theta)
    return cx, cy, ux, uy, -uy * dx + ux * dy


def _split_merge(px: FloatArray, py: FloatArray, cfg: SegmentConfig) -> list[tuple[int, int]]:
    """Index ranges [i, j) of ``px``/``py`` that each fit one line (step 3)."""
    if px.size < cfg.min_points:
        return []
    *_, residual = _fit_line(px, py)
    if px.size < 2 * cfg.min_points or float(np.abs(residual).max()) <= cfg.max_residual_m:
        return [(0, px.size)] if float(np.abs(residual).max()) <= cfg.max_residual_m else []
    # Split at the point farthest from the chord first -> last.
    cx, cy = px[-1] - px[0], py[-1] - py[0]
    norm = math.hypot(cx, cy) or 1.0
    off = np.abs(cx * (py - py[0]) - cy * (px - px[0])) / norm
    k = int(np.argmax(off[1:-1])) + 1
    k = min(max(k, 1), px.size - 1)
    left = _split_merge(px[: k + 1], py[: k + 1], cfg)
    right = _split_merge(px[k:], py[k:], cfg)
    return [*left, *((i + k, j + k) for i, j in right)]


def _on_line(sx: float, sy: float, angle_rad: float, cx: float, cy: float, ux: float,
             uy: float) -> tuple[float, float] | None:
    """Where the ray from (sx, sy) at ENU ``angle_rad`` meets the line (c, u); None if parallel
    or behind."""
    dx, dy = math.cos(angle_rad), math.sin(angle_rad)
    denom = dx * uy - dy * ux
    if abs(denom) < 1e-9:
        return None
    t = ((cx - sx) * uy - (cy - sy) * ux) / denom
    return (sx + t * dx, sy + t * dy) if t > 0.0 else None


@dataclass(frozen=True)
class _Run:
    """One run's sectors in clockwise order: ranges, ENU directions, the nearest one ``m``,
    and whether each end of the run was cut short (unknown or missing neighbour, max range)."""

    r: FloatArray
    d: FloatArray
    m: int
    cut_first: bool
    cut_last: bool


def extract_segments(
    scan: RangeScan, pose: PoseEnu, cfg: SegmentConfig | None = None
) -> tuple[Segment, ...]:
    """The straight segments of one scan seen from ``pose`` (see the module docstring)."""
    cfg = SegmentConfig() if cfg is None else cfg
    order, full = _clockwise_order(scan)
    ranges = np.asarray(scan.distances_m, dtype=np.float64)[order]
    directions = world_directions_rad(scan, pose)[order]
    n = ranges.size
    hw = 0.5 * scan.sector_width_rad
    far = scan.max_range_m - cfg.max_range_margin_m

    def cut(neighbour: int, own: float) -> bool:
        """An end is seen only where the next sector reads free and the end is in range."""
        if not full and not 0 <= neighbour < n:
            return True  # the edge of a partial scan
        return not math.isinf(ranges[neighbour % n]) or own >= far

    out: list[Segment] = []
    for a, b in _runs(ranges, full, scan.sector_width_rad, cfg):
        idx = [i % n for i in range(a, b + 1)]
        r = ranges[idx]
        d = directions[idx]
        m = int(np.argmin(r))
        run = _Run(r, d, m, cut(a - 1, float(r[0])), cut(b + 1, float(r[-1])))
        # Clockwise in bearing is clockwise in ENU too: the edge towards the next sector in
        # clockwise order is at d - hw, towards the previous one at d + hw.
        inner = np.where(np.arange(r.size) < m, d - hw, d + hw)
        keep = np.ones(r.size, dtype=bool)
        if 0 < m < r.size - 1 and r.size - 1 >= cfg.min_points:
            keep[m] = False  # the nearest sector's return: bearing unknown within the sector
        else:
            inner[m] = d[m]  # refined on the fitted line below when it is a run end
        px = pose.x_m + r[keep] * np.cos(inner[keep])
        py = pose.y_m + r[keep] * np.sin(inner[keep])
        kept = np.flatnonzero(keep)
        for i, j in _split_merge(px, py, cfg):
            seg = _segment(scan, pose, cfg, px[i:j], py[i:j], run, hw,
                           first=int(kept[i]) if i == 0 else None,
                           last=int(kept[j - 1]) if j == px.size else None)
            if seg is not None:
                out.append(seg)
    return tuple(out)


def _end_point(pose: PoseEnu, run: _Run, k: int, outward: float, hw: float,
               line: tuple[float, float, float, float], near: tuple[float, float],
               max_range_m: float) -> tuple[tuple[float, float], bool]:
    """Where a face seen last in the run's end sector ``k`` ends (step 4), and whether the face
    may go on out of range. ``outward``: the sign of k's edge away from the run (+1,
    counter-clockwise, for the first sector; -1 for the last); ``near``: the end as the points'
    projection gives it."""
    cx, cy, ux, uy = line
    sx, sy = pose.x_m, pose.y_m
    rk = float(run.r[k])
    if k == run.m:
        # The nearest sector at the run's end: the face's end is its nearest point, at range
        # rk: on the line, the crossing of the circle of radius rk nearest the other points.
        fx, fy = sx - cx, sy - cy
        foot = fx * ux + fy * uy
        perp2 = fx * fx + fy * fy - foot * foot
        half = math.sqrt(max(rk * rk - perp2, 0.0))
        s_near = (near[0] - cx) * ux + (near[1] - cy) * uy
        s = min((foot - half, foot + half), key=lambda v: abs(v - s_near))
        return (cx + s * ux, cy + s * uy), False
    outer = _on_line(sx, sy, float(run.d[k] + outward * hw), cx, cy, ux, uy)
    if outer is None or math.dist(outer, (sx, sy)) > max_range_m:
        # Grazing: the sector's outer edge meets the line out of range (or not at all), so
        # the face may go on to the range's edge unseen: keep the last point seen.
        return near, True
    return (0.5 * (near[0] + outer[0]), 0.5 * (near[1] + outer[1])), False


def _segment(
    scan: RangeScan, pose: PoseEnu, cfg: SegmentConfig, px: FloatArray, py: FloatArray,
    run: _Run, hw: float, *, first: int | None, last: int | None,
) -> Segment | None:
    """One fitted line from its points; its ends per step 4 (``first`` / ``last``: the run's
    sector index when that end of the line is an end of the run, else None: a corner)."""
    if px.size < cfg.min_points:
        return None
    cx, cy, ux, uy, residual = _fit_line(px, py)
    along = (px - cx) * ux + (py - cy) * uy
    if along[-1] < along[0]:  # orient start -> end in the points' (clockwise) order
        ux, uy, along = -ux, -uy, -along
    line = (cx, cy, ux, uy)
    start = (cx + float(along[0]) * ux, cy + float(along[0]) * uy)
    end = (cx + float(along[-1]) * ux, cy + float(along[-1]) * uy)
    start_out = end_out = False
    if first is not None:
        start, start_out = _end_point(pose, run, first, +1.0, hw, line, start, scan.max_range_m)
    if last is not None:
        end, end_out = _end_point(pose, run, last, -1.0, hw, line, end, scan.max_range_m)
    (x0, y0), (x1, y1) = start, end
    length = math.hypot(x1 - x0, y1 - y0)
    if length < cfg.min_length_m:
        return None
    ex, ey = x1 - x0, y1 - y0
    u = min(max(((pose.x_m - x0) * ex + (pose.y_m - y0) * ey) / (length * length), 0.0), 1.0)
    return Segment(
        t_s=float(scan.t_s), start_x_m=x0, start_y_m=y0, end_x_m=x1, end_y_m=y1,
        direction_rad=math.atan2(ey, ex),
        range_m=math.hypot(pose.x_m - (x0 + u * ex), pose.y_m - (y0 + u * ey)),
        rms_m=float(np.sqrt(np.mean(residual * residual))), n_points=int(px.size),
        start_truncated=first is not None and (run.cut_first or start_out),
        end_truncated=last is not None and (run.cut_last or end_out),
        source_id=int(scan.source_id),
    )
