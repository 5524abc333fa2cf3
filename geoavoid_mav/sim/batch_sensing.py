"""The batch simulator's fast perception: noisy range returns -> the tracker's obstacle estimates.

What the service does per vehicle with :class:`geoavoid_mav.perception.Perception` (about 3 ms
per scan: clusters, the FIT estimate of :mod:`geoavoid_mav.perception.detect`, a track filter),
here vectorised over every (vehicle, obstacle) pair of a batch:

1. :func:`owned_returns`: the ray-cast's nearest return per sector and which obstacle gave it
   (:func:`sitl.sensors.range.cast_nearest_ranges`, one obstacle at a time).
2. :func:`noisy_returns`: the world's range noise (``noise_std_m``, per vehicle), the range
   limits, dropout (``dropout``, per vehicle) and the wire's centimetres, as the SITL's
   :func:`sitl.sensors.range.apply_sensor_effects` and the OBSTACLE_DISTANCE encoder do, each
   vehicle from its own random stream.
3. :func:`estimate_scan`: per pair, the sectors whose return is that obstacle's form its cluster
   (the ray-cast says which obstacle a return came from, so the tracker's clustering by range
   jumps and peaks is not redone), and the detector's own estimate is computed from the noisy
   returns: r_min, the nearest block, the inner-edge points, ARC's radius from the cluster's
   angular half-width (Eq. 15's geometry, sin(phi) = R_ob / ||D_t||) with its bounds, then
   FIT's box-constrained Gauss-Newton on (theta, R) with the centre at r_min + R along theta,
   the same iterations and stopping rule, then the radius clamp and the shaped/truncated
   flags.
4. :class:`BatchTracks`: the tracker's filter per pair: running mean then exponential
   smoothing by max(smoothing, 1 / n_hits), the shaped/unshaped evidence rules, the alpha-beta
   velocity, forgetting after ``timeout_s``, prediction to the query time.

So the estimate errors come from the same noisy returns through the same estimator: not an
error model fitted to the tracker but the tracker's arithmetic. What is left out, on purpose:
the clustering (a cluster here is exactly one obstacle's returns; the tracker can merge two
cylinders that touch in the scan into one run and split it at range peaks), the association
gate (a detection always updates its own obstacle's track), the free Kasa circle the tracker
fits when a dropout hides the nearest sector (FIT is used), and the 16-obstacle cap.
tests/test_batch_sensing.py holds single-scan estimates and tracked estimates to the tracker's
on the same noisy scans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.frames import (
    bearing_ned_from_body_frd,
    body_frd_from_bearing_ned,
    psi_enu_from_yaw_ned,
    wrap_pi,
    yaw_ned_from_psi_enu,
)
from geoavoid_mav.perception import DetectionConfig, PerceptionConfig
from geoavoid_mav.perception.geometry import nearest_return_m

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# What the campaign report says of the batch simulator's sensing (its ``simulator`` block).
SENSOR_NOISE_MODELLED = True
SENSOR_NOISE_NOTE = (
    "each scenario's range noise (noise_std_m) and dropout from its own seed; the obstacles "
    "the guidance gets are estimated from the noisy returns by the tracker's FIT estimate and "
    "track filter, vectorised (geoavoid_mav/sim/batch_sensing.py; the tracker's clustering and "
    "association are not redone: a cluster is one obstacle's returns)"
)


def owned_returns(
    x_m: FloatArray, y_m: FloatArray, psi_rad: FloatArray, ox_m: FloatArray, oy_m: FloatArray,
    radius_m: FloatArray, valid: BoolArray, bearings_rad: FloatArray, half_width_rad: float,
    max_range_m: float,
) -> tuple[FloatArray, NDArray[np.int64]]:
    """True nearest return per sector (N, S) metres (``inf`` none) and the index of the
    obstacle it came from (N, S) (-1 none). Vehicles (N,) ENU, obstacles (N, M) ENU, sectors
    clockwise from the nose (BODY_FRD).

    The ranges are :func:`sitl.sensors.range.cast_nearest_ranges`'s (the one closed form,
    :func:`geoavoid_mav.perception.geometry.nearest_return_m`; tests/test_batch_sensing.py
    holds them equal), evaluated only in the sectors an obstacle can return in: its angular
    half-width asin(R / d) plus half a sector either side of its bearing (all sectors when
    the sensor is inside one), a window the width of the widest obstacle in view instead of
    all 72 sectors.
    """
    n, m = ox_m.shape
    s_count = bearings_rad.shape[0]
    full = np.full((n, s_count), math.inf)
    owner = np.full(full.shape, -1, dtype=np.int64)
    dx = ox_m - x_m[:, None]
    dy = oy_m - y_m[:, None]
    d = np.hypot(dx, dy)
    reach = valid & (d - radius_m <= max_range_m)
    pv, pj = np.nonzero(reach)
    if pv.size == 0:
        return full, owner
    dp, rp = d[pv, pj], radius_m[pv, pj]
    theta = body_frd_from_bearing_ned(yaw_ned_from_psi_enu(np.arctan2(dy[pv, pj], dx[pv, pj])),
                                      yaw_ned_from_psi_enu(psi_rad[pv]))
    step = float(wrap_pi(bearings_rad[1] - bearings_rad[0])) if s_count > 1 else 2 * math.pi
    inside = dp <= rp
    half = np.where(inside, math.pi, np.arcsin(np.clip(rp / np.maximum(dp, 1e-12), 0.0, 1.0)))
    h = int(np.ceil((float(half.max()) + half_width_rad) / abs(step))) + 1
    if 2 * h + 1 >= s_count:
        idx = np.broadcast_to(np.arange(s_count), (pv.size, s_count))
    else:
        k_c = np.round(wrap_pi(theta - bearings_rad[0]) / step).astype(np.int64)
        idx = (k_c[:, None] + np.arange(-h, h + 1)[None, :]) % s_count
    delta_c = wrap_pi(bearings_rad[idx] - theta[:, None])
    ranges = nearest_return_m(dp[:, None], delta_c, rp[:, None], half_width_rad)
    ranges[ranges > max_range_m] = math.inf
    for j in range(m):  # one obstacle at a time: its pairs are of distinct vehicles
        sel = pj == j
        if not sel.any():
            continue
        v = pv[sel][:, None]
        cols = idx[sel]
        r = ranges[sel]
        nearer = r < full[v, cols]  # ties: the lower index, as the ray-cast's min
        full[v, cols] = np.where(nearer, r, full[v, cols])
        owner[v, cols] = np.where(nearer, j, owner[v, cols])
    return full, owner


def noisy_returns(
    true_m: FloatArray, noise_std_m: FloatArray, dropout_prob: FloatArray,
    normals: FloatArray | None, uniforms: FloatArray | None, min_range_m: float,
    max_range_m: float,
) -> FloatArray:
    """The readings the service decodes: noise, limits and dropout as
    :func:`sitl.sensors.range.apply_sensor_effects` (``nan`` dropout, ``inf`` free), then the
    wire's centimetres (OBSTACLE_DISTANCE: hits rounded and clipped to [min, max])."""
    # inf + noise stays inf: only hits move.
    out = true_m + noise_std_m[:, None] * normals if normals is not None else true_m.copy()
    out[out > max_range_m] = math.inf
    np.maximum(out, min_range_m, out=out)
    cm = np.round(out * 100.0)  # inf stays inf
    out = np.where(np.isfinite(cm), np.clip(cm, round(min_range_m * 100.0),
                                            round(max_range_m * 100.0)), cm) / 100.0
    if uniforms is not None:
        out[uniforms < dropout_prob[:, None]] = math.nan
    return out


@dataclass(frozen=True)
class ScanEstimates:
    """One scan's detections per (vehicle, obstacle), (N, M) each.

    seen: the obstacle gave at least one return. x_m, y_m: estimated centre, ENU metres;
    radius_m: R_ob, metres (clamped); shaped: the radius came from the cluster's shape;
    truncated: the cluster may hide more of the obstacle; width_rad: the cluster's angular
    width [rad]. Unseen pairs hold zeros.
    """

    seen: BoolArray
    x_m: FloatArray
    y_m: FloatArray
    radius_m: FloatArray
    shaped: BoolArray
    truncated: BoolArray
    width_rad: FloatArray


def _radius_from_half_width(r_min: FloatArray, phi: FloatArray) -> FloatArray:
    """sin(phi) = R / (r_min + R), as detect's."""
    s = np.sin(np.clip(phi, 0.0, math.pi / 2.0 - 1e-3))
    return r_min * s / (1.0 - s)


def estimate_scan(
    x_m: FloatArray, y_m: FloatArray, psi_rad: FloatArray, readings_m: FloatArray,
    owner: NDArray[np.int64], ox_m: FloatArray, oy_m: FloatArray, radius_m: FloatArray,
    angle_offset_rad: float, increment_rad: float, max_range_m: float,
    cfg: DetectionConfig | None = None,
) -> ScanEstimates:
    """The detector's FIT estimate of every seen obstacle from one scan (module docstring).

    Vehicles (N,) ENU; ``readings_m`` (N, S) as decoded (``nan`` unknown, ``inf`` free),
    sectors clockwise from the nose at ``angle_offset + k increment`` (BODY_FRD, a full
    circle); ``owner`` (N, S) from :func:`owned_returns`; obstacles (N, M) true positions
    (they only place the window of sectors each cluster is looked for in).
    """
    c = cfg or DetectionConfig()
    n, m = ox_m.shape
    s_count = readings_m.shape[1]
    w = increment_rad
    hit_all = np.isfinite(readings_m)
    seen = np.zeros((n, m), dtype=bool)
    for j in range(m):
        seen[:, j] = (hit_all & (owner == j)).any(axis=1)
    zeros = np.zeros((n, m))
    out = ScanEstimates(seen, zeros.copy(), zeros.copy(), zeros.copy(),
                        np.zeros((n, m), dtype=bool), np.zeros((n, m), dtype=bool),
                        zeros.copy())
    pi, pj = np.nonzero(seen)
    if pi.size == 0:
        return out
    sx, sy, spsi = x_m[pi], y_m[pi], psi_rad[pi]
    dx, dy = ox_m[pi, pj] - sx, oy_m[pi, pj] - sy
    d = np.hypot(dx, dy)
    centre_enu = np.arctan2(dy, dx)
    yaw = yaw_ned_from_psi_enu(spsi)
    body = body_frd_from_bearing_ned(yaw_ned_from_psi_enu(centre_enu), yaw)
    k_c = np.round((body - angle_offset_rad) / w).astype(np.int64)
    half = np.arcsin(np.clip(radius_m[pi, pj] / np.maximum(d, 1e-9), 0.0, 1.0))
    h = int(min(np.ceil((half.max() + w) / w) + 2, (s_count - 1) // 2))
    offsets = np.arange(-h, h + 1)
    idx = (k_c[:, None] + offsets[None, :]) % s_count  # (P, K), clockwise along K
    r = readings_m[pi[:, None], idx]
    mask = (owner[pi[:, None], idx] == pj[:, None]) & np.isfinite(r)
    bearing = angle_offset_rad + w * idx
    a = psi_enu_from_yaw_ned(bearing_ned_from_body_frd(bearing, yaw[:, None]))
    delta = wrap_pi(a - centre_enu[:, None])  # ENU angle from the true centre line, CCW
    k_idx = np.broadcast_to(np.arange(offsets.size), r.shape)
    big = offsets.size

    r_m = np.where(mask, r, math.inf)
    mnear = np.argmin(r_m, axis=1)  # the first nearest along the clockwise walk
    rows = np.arange(pi.size)
    r_min = r_m[rows, mnear]
    near = mask & (r_m <= r_min[:, None] + c.range_tolerance_m)
    first = np.where(mask, k_idx, big).min(axis=1)
    last = np.where(mask, k_idx, -1).max(axis=1)
    m_lo = np.where(~near & (k_idx < mnear[:, None]), k_idx, -1).max(axis=1) + 1
    m_hi = np.where(~near & (k_idx > mnear[:, None]), k_idx, big).min(axis=1) - 1
    n_idx = mask.sum(axis=1)
    d_first, d_last = delta[rows, first], delta[rows, last]
    span = (d_first - d_last) + w
    # Ends: against an unknown sector or another obstacle's return, or a dropout bridged
    # inside the cluster, or near the maximum range -> open (more may be hidden).
    before = np.clip(first - 1, 0, big - 1)
    after = np.clip(last + 1, 0, big - 1)
    hit_w = np.isfinite(r)
    unknown_w = np.isnan(r)
    blocked = (unknown_w | (hit_w & ~mask))
    inside = (k_idx > first[:, None]) & (k_idx < last[:, None])
    crossed = (inside & ~mask).any(axis=1)
    truncated = crossed | blocked[rows, before] | blocked[rows, after]
    open_end = truncated | (np.maximum(r[rows, first], r[rows, last]) >= 0.9 * max_range_m)

    phi = np.maximum((span - w) / 2.0, 0.0)
    phi_lo = np.maximum((span - 2.0 * w) / 2.0, 0.0)
    phi_hi = np.where(open_end, math.pi / 2.0 - 1e-3, np.minimum(span / 2.0,
                                                                 math.pi / 2.0 - 1e-3))
    radius = _radius_from_half_width(r_min, phi)
    radius = np.where(n_idx == 1, _radius_from_half_width(r_min, span / 2.0), radius)
    radius_lo = _radius_from_half_width(r_min, phi_lo)
    radius_hi = np.minimum(_radius_from_half_width(r_min, phi_hi), c.radius_max_m)
    t_lo = delta[rows, np.maximum(m_hi, m_lo)] - w / 2.0
    t_hi = delta[rows, np.minimum(m_lo, m_hi)] + w / 2.0
    theta = np.clip((d_first + d_last) / 2.0, t_lo, t_hi)

    # Inner-edge points: clockwise of the nearest block at +w/2, counter-clockwise at -w/2.
    edge = mask & ((k_idx < m_lo[:, None]) | (k_idx > m_hi[:, None]))
    e_ang = delta + np.where(k_idx > m_hi[:, None], w / 2.0, -w / 2.0)
    px = np.where(edge, r * np.cos(e_ang), 0.0)
    py = np.where(edge, r * np.sin(e_ang), 0.0)
    fit = edge.sum(axis=1) >= 2
    if c.method.value == "fit" and fit.any():
        theta, radius = _fit(px, py, edge, r_min, theta, radius, radius_lo, radius_hi, t_lo,
                             t_hi, fit, c.fit_iterations)
    shaped = (n_idx >= 3) & (radius >= c.radius_min_m) & (radius <= c.radius_max_m)
    radius = np.clip(radius, c.radius_min_m, c.radius_max_m)
    reach = r_min + radius
    ang = centre_enu + theta
    out.x_m[pi, pj] = sx + reach * np.cos(ang)
    out.y_m[pi, pj] = sy + reach * np.sin(ang)
    out.radius_m[pi, pj] = radius
    out.shaped[pi, pj] = shaped
    out.truncated[pi, pj] = open_end
    out.width_rad[pi, pj] = span
    return out


def _row_sum(a: FloatArray) -> FloatArray:
    """Each row's sum (P, K) -> (P,), added in column order.

    The window's width K is the batch's (its widest obstacle in view), so a row's terms sit
    among a batch-dependent number of zeros; numpy's pairwise sum along a row groups the
    terms by position and would round differently in another batch. Summed down the columns
    of the transpose, each row is a plain running sum, and adding zeros is exact: a
    scenario's fit, and so its flight, does not depend on its chunk.
    """
    return np.add.reduce(np.ascontiguousarray(a.T), axis=0)


def _fit(
    px: FloatArray, py: FloatArray, edge: BoolArray, r_min: FloatArray, theta0: FloatArray,
    radius0: FloatArray, radius_lo: FloatArray, radius_hi: FloatArray, t_lo: FloatArray,
    t_hi: FloatArray, use: BoolArray, iterations: int,
) -> tuple[FloatArray, FloatArray]:
    """detect's box-constrained, damped Gauss-Newton on (theta, R) per pair, vectorised; the
    sensor at the origin, angles from the true centre line. A pair stops where detect's loop
    breaks; one whose normal equations fail keeps ARC's estimate (detect's None)."""
    lo_r = np.maximum(radius_lo, 1e-3)
    hi_r = np.maximum(radius_hi, 1e-3)
    theta = theta0.copy()
    radius = np.clip(np.maximum(np.maximum(radius0, radius_lo), 1e-3), None, radius_hi)
    radius = np.where(use, radius, radius0)
    failed = np.zeros_like(use)
    damping = 1e-6
    live = np.flatnonzero(use)  # the pairs still iterating (detect's loop has not broken)
    for _ in range(iterations):
        if live.size == 0:
            break
        th, rad, rm = theta[live], radius[live], r_min[live]
        ed = edge[live]
        ux, uy = np.cos(th), np.sin(th)
        reach = rm + rad
        vx = px[live] - (reach * ux)[:, None]
        vy = py[live] - (reach * uy)[:, None]
        rho = np.maximum(np.hypot(vx, vy), 1e-9)
        nx, ny = vx / rho, vy / rho
        e = np.where(ed, rho - rad[:, None], 0.0)
        j_t = np.where(ed, -reach[:, None] * (ny * ux[:, None] - nx * uy[:, None]), 0.0)
        j_r = np.where(ed, -(nx * ux[:, None] + ny * uy[:, None]) - 1.0, 0.0)
        a11 = _row_sum(j_t * j_t) + damping
        a12 = _row_sum(j_t * j_r)
        a22 = _row_sum(j_r * j_r) + damping
        b1 = -_row_sum(j_t * e)
        b2 = -_row_sum(j_r * e)
        det = a11 * a22 - a12 * a12
        ok = np.isfinite(det) & (det > 0.0)
        failed[live[~ok]] = True
        safe = np.where(ok, det, 1.0)
        d_t = (b1 * a22 - b2 * a12) / safe
        d_r = (a11 * b2 - a12 * b1) / safe
        go = live[ok]
        theta[go] = np.clip(th[ok] + d_t[ok], t_lo[go], t_hi[go])
        radius[go] = np.clip(rad[ok] + d_r[ok], lo_r[go], hi_r[go])
        live = go[~((np.abs(d_t[ok]) < 1e-7) & (np.abs(d_r[ok]) < 1e-6))]
    failed |= use & ~(np.isfinite(theta) & np.isfinite(radius))
    return np.where(failed, theta0, theta), np.where(failed, radius0, radius)


class BatchTracks:
    """The tracker's filter for every (vehicle, obstacle) pair, (N, M) arrays (module doc).

    x_m, y_m: centre at ``last_seen_s`` (ENU metres); radius_m; vx_mps, vy_mps: the
    alpha-beta velocity (ENU m/s); last_seen_s; n_hits; shaped; evidence_width_rad (the
    narrowest unshaped evidence, inf once shaped); alive: a track exists.
    """

    def __init__(self, n: int, m: int, config: PerceptionConfig | None = None) -> None:
        self.config = config or PerceptionConfig()
        z = np.zeros((n, m))
        self.x_m, self.y_m, self.radius_m = z.copy(), z.copy(), z.copy()
        self.vx_mps, self.vy_mps = z.copy(), z.copy()
        self.last_seen_s = np.full((n, m), -math.inf)
        self.n_hits = np.zeros((n, m), dtype=np.int64)
        self.shaped = np.zeros((n, m), dtype=bool)
        self.evidence_width_rad = np.full((n, m), math.inf)
        self.alive = np.zeros((n, m), dtype=bool)

    def update(self, t_s: float, det: ScanEstimates) -> None:
        """Take one scan's detections at ``t_s`` (Perception._associate/_update), then forget."""
        cfg = self.config
        seen = det.seen
        new = seen & ~self.alive
        old = seen & self.alive
        prev_s = self.last_seen_s.copy()
        self.n_hits = np.where(old, self.n_hits + 1, np.where(new, 1, self.n_hits))
        self.last_seen_s = np.where(old, np.maximum(prev_s, t_s), self.last_seen_s)
        refresh_only = old & self.shaped & ~det.shaped
        replace = old & ~refresh_only & (
            (det.shaped & ~self.shaped)
            | (~det.shaped & (det.width_rad < self.evidence_width_rad - 1e-9)))
        wider = old & ~refresh_only & ~replace & ~det.shaped & (
            det.width_rad > self.evidence_width_rad + 1e-9)
        filt = old & ~refresh_only & ~replace & ~wider
        dt = t_s - prev_s
        dt_f = np.where(filt, dt, 0.0)
        px = self.x_m + self.vx_mps * dt_f
        py = self.y_m + self.vy_mps * dt_f
        res_x, res_y = det.x_m - px, det.y_m - py
        weight = np.maximum(cfg.smoothing, 1.0 / np.maximum(self.n_hits, 1))
        fx = px + weight * res_x
        fy = py + weight * res_y
        fr = self.radius_m + weight * (det.radius_m - self.radius_m)
        teach = filt & det.shaped & ~det.truncated & (dt > 1e-6) & (cfg.velocity_gain > 0)
        gain = cfg.velocity_gain / np.where(teach, dt, 1.0)
        vx = self.vx_mps + gain * res_x
        vy = self.vy_mps + gain * res_y
        speed = np.hypot(vx, vy)
        scale = np.where(speed > 0, np.minimum(1.0, cfg.max_speed_mps / np.maximum(speed,
                                                                                   1e-300)), 1.0)
        start = new | replace
        self.x_m = np.where(start, det.x_m, np.where(filt, fx, self.x_m))
        self.y_m = np.where(start, det.y_m, np.where(filt, fy, self.y_m))
        self.radius_m = np.where(start, det.radius_m, np.where(filt, fr, self.radius_m))
        self.vx_mps = np.where(start, 0.0, np.where(teach, vx * scale, self.vx_mps))
        self.vy_mps = np.where(start, 0.0, np.where(teach, vy * scale, self.vy_mps))
        self.shaped = np.where(start, det.shaped, self.shaped)
        self.evidence_width_rad = np.where(
            start, np.where(det.shaped, math.inf, det.width_rad), self.evidence_width_rad)
        self.last_seen_s = np.where(new, t_s, self.last_seen_s)
        self.alive |= new
        self.forget(t_s)

    def forget(self, t_s: float) -> None:
        """Drop tracks unseen for more than ``timeout_s`` (Perception._forget)."""
        self.alive &= (t_s - self.last_seen_s) <= self.config.timeout_s

    def obstacles(self, t_s: float) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
        """(x_m, y_m, radius_m, valid) at ``t_s``, (N, M): centres moved on by the estimated
        velocity (Perception.obstacles)."""
        self.forget(t_s)
        ahead = np.maximum(0.0, t_s - np.where(self.alive, self.last_seen_s, t_s))
        return (self.x_m + self.vx_mps * ahead, self.y_m + self.vy_mps * ahead,
                self.radius_m.copy(), self.alive.copy())

    def select(self, index: NDArray[np.int64]) -> None:
        """Keep only vehicles ``index`` (rows), in that order."""
        for name in ("x_m", "y_m", "radius_m", "vx_mps", "vy_mps", "last_seen_s", "n_hits",
                     "shaped", "evidence_width_rad", "alive"):
            setattr(self, name, getattr(self, name)[index])
