"""Scans into tracked obstacles, and what the sensors cannot see.

:class:`Perception` takes :class:`~geoavoid_mav.perception.scan.RangeScan` s from any number of
sources (each with the vehicle pose at the scan's time, local ENU), turns each into circle
detections (:mod:`.detect`), and keeps **tracks**:

- *association*: greedy nearest neighbour between detection and track centres, within
  ``gate_m`` (for a one-beam detection: between its range and the range the track would give
  in that beam, :func:`~geoavoid_mav.perception.geometry.nearest_return_m`);
- *smoothing*: centre and radius move towards each associated detection by
  ``max(smoothing, 1 / n_hits)`` (a running mean over the first hits, then exponential), so a
  5-degree sector boundary crossing does not make the obstacle jump. A detection that says
  nothing about shape (fewer than three sectors, e.g. a single-beam DISTANCE_SENSOR) only
  refreshes a track whose shape is known; a track that never had a shape takes the better of
  its evidence (a shaped detection replaces it, a narrower beam replaces a wider one, a wider
  beam only refreshes it);
- *forgetting*: a track unseen for ``timeout_s`` is dropped.

Several sensors are fused twice: their detections feed the same tracks, and the coverage ring
(:meth:`Perception.fused_ring`) keeps, per direction, the nearest reading any source gave
within the last ``coverage_hold_s`` (a hit beats free, free beats unknown). **Unknown is not
free**: :meth:`Perception.unknown_fraction` and :meth:`Perception.blind_in_direction` report
how much of a cone no fresh reading covers, so the service can stop instead of flying blind.
The hold bridges an isolated dropout at 10 Hz and expires a dead sensor within a few scans.

Bad message fields are counted per :class:`~geoavoid_mav.perception.scan.RejectReason` in
:attr:`Perception.rejections`; they never raise.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.frames import wrap_pi
from geoavoid_mav.guidance.laws import SCALAR_OPS
from geoavoid_mav.guidance.types import Obstacles
from geoavoid_mav.perception.detect import (
    Detection,
    DetectionConfig,
    PoseEnu,
    detect,
    world_directions_rad,
)
from geoavoid_mav.perception.geometry import nearest_return_m
from geoavoid_mav.perception.scan import RangeScan, RejectReason, ScanRejectedError

CLOCK_JUMP_S = 1.0  # a scan this much older than the newest one means the clock went back


@dataclass(frozen=True)
class PerceptionConfig:
    """Tracking and coverage settings (metres, seconds, radians).

    ``gate_m``: association gate between centres; ``smoothing``: exponential weight of a new
    detection, 0..1; ``timeout_s``: a track unseen this long is forgotten; ``coverage_hold_s``:
    how long a reading counts as coverage; ``ring_bin_rad``: resolution of the coverage ring;
    ``max_obstacles``: slots in the guidance arrays (nearest first); ``velocity_gain``: the
    beta of the alpha-beta filter on the centre (0 keeps every obstacle still);
    ``max_speed_mps``: bound on an obstacle's estimated speed.
    """

    detection: DetectionConfig = field(default_factory=DetectionConfig)
    gate_m: float = 1.0
    smoothing: float = 0.3
    timeout_s: float = 2.0
    coverage_hold_s: float = 0.25
    ring_bin_rad: float = math.radians(1.0)
    max_obstacles: int = 16
    velocity_gain: float = 0.2
    max_speed_mps: float = 5.0


@dataclass(frozen=True)
class TrackedObstacle:
    """One tracked obstacle: a vertical cylinder in local ENU.

    ``id``: stable while tracked; ``x_m``, ``y_m``: centre at the set's ``t_s``, metres ENU;
    ``radius_m``: R_ob of Eq. (12), metres; ``last_seen_s``: time of the last detection;
    ``n_hits``: detections so far; ``vx_mps``, ``vy_mps``: estimated velocity, m/s ENU.
    """

    id: int
    x_m: float
    y_m: float
    radius_m: float
    last_seen_s: float
    n_hits: int
    vx_mps: float = 0.0
    vy_mps: float = 0.0


@dataclass(frozen=True)
class ObstacleSet:
    """The tracked obstacles at ``t_s``, nearest to the vehicle first."""

    t_s: float
    obstacles: tuple[TrackedObstacle, ...]

    def to_arrays(
        self, max_obstacles: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """(x_m, y_m, radius_m, valid), each shape (1, max_obstacles); padding is invalid zeros."""
        x = np.zeros((1, max_obstacles))
        y = np.zeros((1, max_obstacles))
        r = np.zeros((1, max_obstacles))
        valid = np.zeros((1, max_obstacles), dtype=bool)
        for j, ob in enumerate(self.obstacles[:max_obstacles]):
            x[0, j], y[0, j], r[0, j], valid[0, j] = ob.x_m, ob.y_m, ob.radius_m, True
        return x, y, r, valid

    def to_guidance(self, max_obstacles: int) -> Obstacles:
        """The guidance core's input (:class:`geoavoid_mav.guidance.Obstacles`, shape (1, M))."""
        x, y, r, valid = self.to_arrays(max_obstacles)
        return Obstacles(x_m=x, y_m=y, radius_m=r, valid=valid)


@dataclass
class _Track:
    id: int
    x_m: float
    y_m: float
    radius_m: float
    last_seen_s: float
    n_hits: int
    shaped: bool
    evidence_width_rad: float  # narrowest unshaped detection so far (inf once shaped)
    vx_mps: float = 0.0  # estimated velocity, ENU
    vy_mps: float = 0.0


@dataclass(frozen=True)
class _Coverage:
    """One scan as coverage of the ring's bins (computed once, when the scan arrives)."""

    t_s: float
    hit_x_m: NDArray[np.float64]  # world point per sector, ENU; nan when not a hit
    hit_y_m: NDArray[np.float64]
    bin_index: NDArray[np.int64]  # (E,) ring bins covered by ...
    bin_sector: NDArray[np.int64]  # (E,) ... these sectors
    known: NDArray[np.bool_]  # (K,) bins a hit or free reading covers
    free: NDArray[np.bool_]  # (K,) bins a free reading covers


class Perception:
    """Range scans from any sources -> tracked obstacles and unknown coverage (module doc)."""

    def __init__(self, config: PerceptionConfig | None = None) -> None:
        self.config = config or PerceptionConfig()
        self.rejections: Counter[RejectReason] = Counter()
        self.accepted_scans = 0
        self.clock_resets = 0
        self._tracks: list[_Track] = []
        self._next_id = 1
        self._newest_t_s = -math.inf
        self._coverage: dict[int, deque[_Coverage]] = {}
        n_bins = max(1, round(2.0 * math.pi / self.config.ring_bin_rad))
        self._bin_rad = 2.0 * math.pi / n_bins
        self._bins = np.asarray(wrap_pi(np.arange(n_bins) * self._bin_rad), dtype=np.float64)

    # -- input -------------------------------------------------------------------------------

    def add_scan(self, scan: RangeScan, pose: PoseEnu) -> RejectReason | None:
        """Take one scan seen from ``pose`` (the pose at ``scan.t_s``); None when accepted."""
        if not pose.is_finite():
            self.rejections[RejectReason.BAD_POSE] += 1
            return RejectReason.BAD_POSE
        if scan.t_s < self._newest_t_s - CLOCK_JUMP_S:
            # The clock went back (autopilot reboot, a new SITL): what was seen is from
            # another timeline, and its times would never expire.
            self.reset()
            self.clock_resets += 1
        self._newest_t_s = max(self._newest_t_s, scan.t_s)
        self.accepted_scans += 1
        self._remember_coverage(scan, pose)
        self._associate(detect(scan, pose, self.config.detection), scan.t_s)
        self._forget(scan.t_s)
        return None

    def add_obstacle_distance(
        self,
        pose: PoseEnu,
        distances_cm: Sequence[int],
        increment_deg: int,
        increment_f_deg: float,
        angle_offset_deg: float,
        min_distance_cm: int,
        max_distance_cm: int,
        frame: int,
        t_s: float,
        source_id: int = 0,
    ) -> RejectReason | None:
        """Decode OBSTACLE_DISTANCE fields and take the scan; a bad field is counted."""
        try:
            scan = RangeScan.from_obstacle_distance_fields(
                distances_cm,
                increment_deg,
                increment_f_deg,
                angle_offset_deg,
                min_distance_cm,
                max_distance_cm,
                frame,
                t_s,
                source_id,
            )
        except ScanRejectedError as rejected:
            self.rejections[rejected.reason] += 1
            return rejected.reason
        return self.add_scan(scan, pose)

    def add_distance_sensor(
        self,
        pose: PoseEnu,
        current_distance_cm: int,
        min_distance_cm: int,
        max_distance_cm: int,
        orientation: int,
        t_s: float,
        horizontal_fov_rad: float = 0.0,
        signal_quality: int = 0,
        source_id: int = 0,
    ) -> RejectReason | None:
        """Decode DISTANCE_SENSOR fields and take the one-sector scan; a bad field is counted."""
        try:
            scan = RangeScan.from_distance_sensor_fields(
                current_distance_cm,
                min_distance_cm,
                max_distance_cm,
                orientation,
                t_s,
                horizontal_fov_rad,
                signal_quality,
                source_id,
            )
        except ScanRejectedError as rejected:
            self.rejections[rejected.reason] += 1
            return rejected.reason
        return self.add_scan(scan, pose)

    def reset(self) -> None:
        """Forget every track and all coverage (counters and track ids carry on)."""
        self._tracks = []
        self._coverage = {}
        self._newest_t_s = -math.inf

    # -- output ------------------------------------------------------------------------------

    def obstacles(self, t_s: float, pose: PoseEnu | None = None) -> ObstacleSet:
        """Tracks alive at ``t_s``, moved on to ``t_s`` with their estimated velocity, nearest
        surface to ``pose`` first (by id without a pose)."""
        self._forget(t_s)
        now = []
        for tr in self._tracks:
            ahead_s = max(0.0, float(t_s) - tr.last_seen_s)
            now.append(
                TrackedObstacle(
                    id=tr.id,
                    x_m=tr.x_m + tr.vx_mps * ahead_s,
                    y_m=tr.y_m + tr.vy_mps * ahead_s,
                    radius_m=tr.radius_m,
                    last_seen_s=tr.last_seen_s,
                    n_hits=tr.n_hits,
                    vx_mps=tr.vx_mps,
                    vy_mps=tr.vy_mps,
                )
            )
        if pose is not None:
            now.sort(key=lambda ob: math.hypot(ob.x_m - pose.x_m, ob.y_m - pose.y_m) - ob.radius_m)
        return ObstacleSet(t_s=float(t_s), obstacles=tuple(now))

    def fused_ring(
        self, t_s: float, pose: PoseEnu
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Nearest reading per direction over all sources within ``coverage_hold_s``.

        Returns (directions_rad ENU CCW from east, ranges_m from ``pose``), shape (K,) each:
        a hit's range, ``inf`` where only free readings cover the bin, ``nan`` where none does.
        """
        nearest = np.full(self._bins.shape, math.inf)
        free = np.zeros(self._bins.shape, dtype=bool)
        for cov in self._fresh(t_s):
            ranges = np.hypot(cov.hit_x_m - pose.x_m, cov.hit_y_m - pose.y_m)  # nan: no hit
            per_element = ranges[cov.bin_sector]
            hit = np.isfinite(per_element)
            np.minimum.at(nearest, cov.bin_index[hit], per_element[hit])
            free |= cov.free
        out = np.where(np.isfinite(nearest), nearest, np.where(free, math.inf, math.nan))
        return self._bins.copy(), out

    def unknown_fraction(
        self, direction_enu_rad: float, half_width_rad: float, t_s: float
    ) -> float:
        """Share of the cone ``direction +/- half_width`` (ENU, CCW from east) with no fresh
        reading, 0..1 (1 with no sensor data at all)."""
        in_cone = np.abs(wrap_pi(self._bins - float(direction_enu_rad))) <= max(
            float(half_width_rad), self._bin_rad / 2.0
        )
        known = np.zeros(self._bins.shape, dtype=bool)
        for cov in self._fresh(t_s):
            known |= cov.known
        return float(np.count_nonzero(in_cone & ~known)) / float(np.count_nonzero(in_cone))

    def blind_in_direction(
        self,
        direction_enu_rad: float,
        half_width_rad: float,
        t_s: float,
        max_unknown_fraction: float = 0.0,
    ) -> bool:
        """True when more than ``max_unknown_fraction`` of the cone has no fresh reading."""
        return self.unknown_fraction(direction_enu_rad, half_width_rad, t_s) > max_unknown_fraction

    # -- internals ---------------------------------------------------------------------------

    def _remember_coverage(self, scan: RangeScan, pose: PoseEnu) -> None:
        dirs = world_directions_rad(scan, pose)
        hit = np.isfinite(scan.distances_m)
        r = np.where(hit, scan.distances_m, math.nan)
        # Bins whose centre lies within a sector's width (at least the nearest bin).
        reach = max(scan.sector_width_rad / 2.0, self._bin_rad / 2.0)
        span = math.ceil(reach / self._bin_rad) + 1
        k = len(self._bins)
        centre = np.round(dirs / self._bin_rad).astype(np.int64)
        candidates = (centre[:, None] + np.arange(-span, span + 1)[None, :]) % k  # (N, 2s+1)
        inside = np.abs(wrap_pi(self._bins[candidates] - dirs[:, None])) <= reach + 1e-12
        sector = np.broadcast_to(np.arange(len(dirs))[:, None], candidates.shape)
        bin_index = candidates[inside]
        bin_sector = sector[inside]
        seen = hit | np.isposinf(scan.distances_m)
        known = np.zeros(k, dtype=bool)
        known[bin_index[seen[bin_sector]]] = True
        free = np.zeros(k, dtype=bool)
        free[bin_index[np.isposinf(scan.distances_m)[bin_sector]]] = True
        cov = _Coverage(
            t_s=scan.t_s,
            hit_x_m=pose.x_m + r * np.cos(dirs),
            hit_y_m=pose.y_m + r * np.sin(dirs),
            bin_index=bin_index,
            bin_sector=bin_sector,
            known=known,
            free=free,
        )
        history = self._coverage.setdefault(scan.source_id, deque())
        history.append(cov)
        while history and history[0].t_s < scan.t_s - self.config.coverage_hold_s:
            history.popleft()

    def _fresh(self, t_s: float) -> list[_Coverage]:
        hold = self.config.coverage_hold_s
        return [
            cov
            for history in self._coverage.values()
            for cov in history
            if t_s - hold <= cov.t_s <= t_s + 1e-9
        ]

    def _associate(self, detections: list[Detection], t_s: float) -> None:
        cfg = self.config
        pairs = sorted(
            (_gap_m(det, tr), i, j)
            for i, det in enumerate(detections)
            for j, tr in enumerate(self._tracks)
        )
        used_det: set[int] = set()
        used_track: set[int] = set()
        for gap_m, i, j in pairs:
            if gap_m > cfg.gate_m:
                break
            if i in used_det or j in used_track:
                continue
            used_det.add(i)
            used_track.add(j)
            self._update(self._tracks[j], detections[i], t_s)
        for i, det in enumerate(detections):
            if i not in used_det:
                self._tracks.append(
                    _Track(
                        id=self._next_id,
                        x_m=det.x_m,
                        y_m=det.y_m,
                        radius_m=det.radius_m,
                        last_seen_s=t_s,
                        n_hits=1,
                        shaped=det.shaped,
                        evidence_width_rad=math.inf if det.shaped else det.width_rad,
                    )
                )
                self._next_id += 1

    def _update(self, track: _Track, det: Detection, t_s: float) -> None:
        previous_s = track.last_seen_s
        track.last_seen_s = max(track.last_seen_s, t_s)
        track.n_hits += 1
        if track.shaped and not det.shaped:
            return  # a single beam confirms the obstacle but says nothing of its shape
        replace = (det.shaped and not track.shaped) or (
            not det.shaped and det.width_rad < track.evidence_width_rad - 1e-9
        )
        if replace:  # better evidence: a shape, or a narrower beam
            track.x_m, track.y_m, track.radius_m = det.x_m, det.y_m, det.radius_m
            track.shaped = det.shaped
            track.evidence_width_rad = math.inf if det.shaped else det.width_rad
            track.vx_mps = track.vy_mps = 0.0
            return
        if not det.shaped and det.width_rad > track.evidence_width_rad + 1e-9:
            return  # a wider beam than the track's best evidence adds nothing
        # Alpha-beta filter: predict with the estimated velocity, correct by the residual.
        dt = t_s - previous_s
        px = track.x_m + track.vx_mps * dt
        py = track.y_m + track.vy_mps * dt
        res_x, res_y = det.x_m - px, det.y_m - py
        weight = max(self.config.smoothing, 1.0 / track.n_hits)
        track.x_m = px + weight * res_x
        track.y_m = py + weight * res_y
        track.radius_m += weight * (det.radius_m - track.radius_m)
        # Only a fully seen obstacle teaches velocity: a cluster cut by the range limit grows
        # as the vehicle nears it, which is not motion.
        if det.shaped and not det.truncated and dt > 1e-6 and self.config.velocity_gain > 0:
            gain = self.config.velocity_gain / dt
            vx = track.vx_mps + gain * res_x
            vy = track.vy_mps + gain * res_y
            speed = math.hypot(vx, vy)
            scale = min(1.0, self.config.max_speed_mps / speed) if speed > 0 else 1.0
            track.vx_mps, track.vy_mps = vx * scale, vy * scale

    def _forget(self, t_s: float) -> None:
        self._tracks = [tr for tr in self._tracks if t_s - tr.last_seen_s <= self.config.timeout_s]


_BEAM_MARGIN_RAD = math.radians(3.0)


def _gap_m(det: Detection, track: _Track) -> float:
    """Association distance: between centres (from a shaped detection to an unshaped track's
    blob: to its surface); for a detection without a shape (one beam, radius unknown), between
    its range and the range the track would return in the same sector (``inf`` when the track
    is not in that sector)."""
    if det.shaped:
        centres = math.hypot(det.x_m - track.x_m, det.y_m - track.y_m)
        # A shaped detection inside a beam's blob is that blob, seen properly at last.
        return centres if track.shaped else max(0.0, centres - track.radius_m)
    dx, dy = track.x_m - det.sensor_x_m, track.y_m - det.sensor_y_m
    delta_c = wrap_pi(det.direction_rad - math.atan2(dy, dx))
    # The margin keeps a grazing beam on a track whose estimate is a little small or off.
    half_width = det.width_rad / 2.0 + _BEAM_MARGIN_RAD
    expected = nearest_return_m(math.hypot(dx, dy), delta_c, track.radius_m, half_width,
                                ops=SCALAR_OPS)
    return abs(expected - det.range_m)
