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
import re
from bisect import bisect_left, bisect_right
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.frames import wrap_pi
from geoavoid_mav.guidance.laws import SCALAR_OPS
from geoavoid_mav.guidance.types import Obstacles
from geoavoid_mav.perception.detect import (
    FREE,
    UNKNOWN,
    DetectionConfig,
    PoseEnu,
    RawDetection,
    SectorView,
    detect_raw,
    sector_view,
)
from geoavoid_mav.perception.geometry import nearest_return_m
from geoavoid_mav.perception.scan import RangeScan, RejectReason, ScanRejectedError

_SEEN_RUNS = re.compile(b"[\\x01\\x02]+")  # hit or free sectors (SectorView.codes)
_FREE_RUNS = re.compile(b"\\x02+")

#: How many of the nearest tracks the guidance gets (its obstacle columns M) by default
#: (:attr:`PerceptionConfig.max_obstacles`), in the service and in the batch simulator alike.
GUIDANCE_MAX_OBSTACLES = 16
CLOCK_JUMP_S = 1.0  # a scan this much older than the newest one means the clock went back


@dataclass(frozen=True)
class PerceptionConfig:
    """Tracking and coverage settings (metres, seconds, radians).

    ``gate_m``: association gate between centres; ``smoothing``: exponential weight of a new
    detection, 0..1; ``timeout_s``: a track unseen this long is forgotten; ``coverage_hold_s``:
    how long a reading counts as coverage; ``ring_bin_rad``: resolution of the coverage ring;
    ``max_obstacles``: slots in the guidance arrays (the nearest tracks fill them, see
    :meth:`Perception.guidance_obstacles`); ``velocity_gain``: the
    beta of the alpha-beta filter on the centre (0 keeps every obstacle still);
    ``max_speed_mps``: bound on an obstacle's estimated speed.
    """

    detection: DetectionConfig = field(default_factory=DetectionConfig)
    gate_m: float = 1.0
    smoothing: float = 0.3
    timeout_s: float = 2.0
    coverage_hold_s: float = 0.25
    ring_bin_rad: float = math.radians(1.0)
    max_obstacles: int = GUIDANCE_MAX_OBSTACLES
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
        shown = self.obstacles[:max_obstacles]
        pad = [0.0] * (max_obstacles - len(shown))
        x = np.array([[ob.x_m for ob in shown] + pad], dtype=np.float64).reshape(1, -1)
        y = np.array([[ob.y_m for ob in shown] + pad], dtype=np.float64).reshape(1, -1)
        r = np.array([[ob.radius_m for ob in shown] + pad], dtype=np.float64).reshape(1, -1)
        valid = np.zeros((1, max_obstacles), dtype=bool)
        valid[0, : len(shown)] = True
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
    """One scan as coverage of the ring's K bins (bit j of a mask is bin j, centred at
    ``j * bin`` radians ENU), computed once, when the scan arrives.

    ``known_bins``: bins whose centre lies within a hit or free sector (within ``reach_rad`` of
    its direction); ``free_bins``: within a free sector. ``sensor_x_m``, ``sensor_y_m``,
    ``directions_rad``, ``ranges_m``: the pose and the readings (ENU, metres; ``nan`` unknown,
    ``inf`` free), kept for :meth:`Perception.fused_ring`.
    """

    t_s: float
    known_bins: int
    free_bins: int
    sensor_x_m: float
    sensor_y_m: float
    directions_rad: tuple[float, ...]
    ranges_m: tuple[float, ...]
    reach_rad: float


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
        self._n_bins = n_bins
        self._all_bins = (1 << n_bins) - 1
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
        view = sector_view(scan, pose)
        self._remember_coverage(scan, pose, view)
        self._associate(detect_raw(view, scan, pose, self.config.detection), scan.t_s)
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

    def guidance_obstacles(self, t_s: float, pose: PoseEnu) -> Obstacles:
        """The guidance core's arrays (shape (1, ``config.max_obstacles``)) of the tracks alive
        at ``t_s`` whose surface is nearest to ``pose``, in creation order; unused slots are
        invalid zeros. Built straight from the tracks, without the per-track
        :class:`TrackedObstacle` objects of :meth:`obstacles` (for the once-per-setpoint
        caller).

        The pose is required: cut in creation order, the slots would keep old far tracks and
        drop the new near one that matters once more tracks are alive than there are slots.
        The slots keep creation order (not nearest first) because the laws take them as a
        set, and so a flight with no more tracks than slots sees what it saw before the cut
        existed, bit for bit.
        """
        self._forget(t_s)
        t = float(t_s)
        slots = self.config.max_obstacles
        rows = []
        for tr in self._tracks:
            ahead_s = max(0.0, t - tr.last_seen_s)
            rows.append((tr.x_m + tr.vx_mps * ahead_s, tr.y_m + tr.vy_mps * ahead_s, tr.radius_m))
        if len(rows) > slots:
            px, py = pose.x_m, pose.y_m
            # A stable sort: at equal distances the older track wins, as in obstacles().
            nearest = sorted(
                range(len(rows)),
                key=lambda i: math.hypot(rows[i][0] - px, rows[i][1] - py) - rows[i][2],
            )
            rows = [rows[i] for i in sorted(nearest[:slots])]
        n = len(rows)
        if n:
            # one conversion of the padded columns (C-ordered (3, slots), as zeros filled in)
            pad = (0.0,) * (slots - n)
            xs, ys, rs = zip(*rows, strict=True)
            table = np.array((xs + pad, ys + pad, rs + pad), dtype=np.float64)
        else:
            table = np.zeros((3, slots))
        valid = np.zeros((1, slots), dtype=bool)
        valid[0, :n] = True
        return Obstacles(x_m=table[0:1], y_m=table[1:2], radius_m=table[2:3], valid=valid)

    def fused_ring(
        self, t_s: float, pose: PoseEnu
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Nearest reading per direction over all sources within ``coverage_hold_s``.

        Returns (directions_rad ENU CCW from east, ranges_m from ``pose``), shape (K,) each:
        a hit's range, ``inf`` where only free readings cover the bin, ``nan`` where none does.
        """
        nearest = np.full(self._bins.shape, math.inf)
        free_bins = 0
        for cov in self._fresh(t_s):
            for direction, r in zip(cov.directions_rad, cov.ranges_m, strict=True):
                if not r < math.inf:
                    continue
                hit_x = cov.sensor_x_m + r * math.cos(direction)
                hit_y = cov.sensor_y_m + r * math.sin(direction)
                lo, count = self._arc(direction - cov.reach_rad, direction + cov.reach_rad)
                covered = np.arange(lo, lo + count) % self._n_bins
                range_now = math.hypot(hit_x - pose.x_m, hit_y - pose.y_m)
                nearest[covered] = np.minimum(nearest[covered], range_now)
            free_bins |= cov.free_bins
        free = self._bits(free_bins)
        out = np.where(np.isfinite(nearest), nearest, np.where(free, math.inf, math.nan))
        return self._bins.copy(), out

    def unknown_fraction(
        self, direction_enu_rad: float, half_width_rad: float, t_s: float
    ) -> float:
        """Share of the cone ``direction +/- half_width`` (ENU, CCW from east) with no fresh
        reading, 0..1 (1 with no sensor data at all)."""
        half = max(float(half_width_rad), self._bin_rad / 2.0)
        direction = float(direction_enu_rad)
        cone = self._mask(direction - half, direction + half)
        known = 0
        for cov in self._fresh(t_s):
            known |= cov.known_bins
        return (cone & ~known).bit_count() / cone.bit_count()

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

    def _remember_coverage(self, scan: RangeScan, pose: PoseEnu, view: SectorView) -> None:
        """The scan's known and free bins: those whose centre lies within a seen sector's width
        (at least the nearest bin), as integer bit masks."""
        reach = max(scan.sector_width_rad / 2.0, self._bin_rad / 2.0)
        directions, codes = view.directions_rad, view.codes
        known = free = 0
        if view.ring.uniform:
            # Adjacent sectors touch, so a run of seen (or free) sectors covers one arc, from
            # its last sector's direction (clockwise, the smallest angle) to its first's.
            w = scan.sector_width_rad
            for match in _SEEN_RUNS.finditer(codes):
                a, b = match.span()
                known |= self._run_mask(directions[a], b - a, w, reach)
            for match in _FREE_RUNS.finditer(codes):
                a, b = match.span()
                free |= self._run_mask(directions[a], b - a, w, reach)
        else:
            for direction, code in zip(directions, codes, strict=True):
                if code != UNKNOWN:
                    arc = self._mask(direction - reach, direction + reach)
                    known |= arc
                    if code == FREE:
                        free |= arc
        cov = _Coverage(
            t_s=scan.t_s,
            known_bins=known,
            free_bins=free,
            sensor_x_m=pose.x_m,
            sensor_y_m=pose.y_m,
            directions_rad=tuple(directions),
            ranges_m=tuple(view.ranges_m),
            reach_rad=reach,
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

    def _arc(self, lo_rad: float, hi_rad: float) -> tuple[int, int]:
        """Bins whose centre ``j * bin`` lies in [lo_rad, hi_rad] (ENU, any turn): (first bin,
        count), the count capped at K. The 1e-9 rad tolerance keeps a bin centre exactly on a
        sector edge covered whatever the rounding of the edge."""
        first = math.ceil((lo_rad - 1e-9) / self._bin_rad)
        count = math.floor((hi_rad + 1e-9) / self._bin_rad) - first + 1
        return first % self._n_bins, min(max(count, 0), self._n_bins)

    def _mask(self, lo_rad: float, hi_rad: float) -> int:
        """:meth:`_arc` as a bit mask over the ring."""
        first, count = self._arc(lo_rad, hi_rad)
        bits = ((1 << count) - 1) << first
        return (bits | (bits >> self._n_bins)) & self._all_bins

    def _run_mask(
        self, first_rad: float, n_sectors: int, width_rad: float, reach_rad: float
    ) -> int:
        """Bins covered by ``n_sectors`` adjacent sectors, the first (counter-clockwise-most) at
        ``first_rad``, each ``width_rad`` clockwise of the previous."""
        last_rad = first_rad - (n_sectors - 1) * width_rad
        return self._mask(last_rad - reach_rad, first_rad + reach_rad)

    def _bits(self, mask: int) -> NDArray[np.bool_]:
        """A bit mask as a (K,) bool array."""
        raw = np.frombuffer(mask.to_bytes((self._n_bins + 7) // 8, "little"), dtype=np.uint8)
        return np.unpackbits(raw, bitorder="little")[: self._n_bins].astype(bool)

    def _associate(self, detections: list[RawDetection], t_s: float) -> None:
        """Greedy nearest neighbour over the (detection, track) pairs within ``gate_m``."""
        gate = self.config.gate_m
        tracks = self._tracks
        pairs: list[tuple[float, int, int]] = []
        if detections and tracks:
            # Only pairs within the gate can associate, so each detection is compared with the
            # tracks in a window of x (tracks sorted by centre x) rather than with all of them:
            # a centre distance within the gate (the gate plus the blob's radius for an
            # unshaped track) needs an x difference at most that.
            track_x = [tr.x_m for tr in tracks]
            by_x = sorted(range(len(tracks)), key=track_x.__getitem__)
            xs = [track_x[j] for j in by_x]
            blob_m = 0.0  # the largest unshaped track's radius (radii are clamped positive)
            for tr in tracks:
                if not tr.shaped and tr.radius_m > blob_m:
                    blob_m = tr.radius_m
            reach_x = gate + blob_m
            hypot = math.hypot
            for i, det in enumerate(detections):
                _, x, y, _, range_m, _, shaped, sx, sy, _, _, _, _ = det
                if shaped:
                    lo = bisect_left(xs, x - reach_x)
                    hi = bisect_right(xs, x + reach_x)
                    for j in by_x[lo:hi]:
                        tr = tracks[j]
                        centres = hypot(x - tr.x_m, y - tr.y_m)
                        # A shaped detection inside a beam's blob is that blob, seen properly.
                        gap = centres if tr.shaped else max(0.0, centres - tr.radius_m)
                        if gap <= gate:
                            pairs.append((gap, i, j))
                else:
                    half_width = det[10] / 2.0 + _BEAM_MARGIN_RAD
                    beam_x, beam_y = math.cos(det[9]), math.sin(det[9])
                    for j, tr in enumerate(tracks):
                        dx, dy = tr.x_m - sx, tr.y_m - sy
                        d = math.hypot(dx, dy)
                        # The beam's expected range is at least the track's centre distance
                        # less its radius (beyond range + gate the pair cannot associate), and
                        # it is inf unless the circle reaches into the beam's width: the angle
                        # between beam and centre (its cosine, dot / d) above half_width +
                        # asin(R / d), with a margin for rounding.
                        if d - tr.radius_m > range_m + gate:
                            continue
                        if d > tr.radius_m:
                            reach = half_width + math.asin(tr.radius_m / d) + 1e-9
                            if reach < math.pi and dx * beam_x + dy * beam_y < d * math.cos(reach):
                                continue
                        gap = _gap_m(det, tr)
                        if gap <= gate:
                            pairs.append((gap, i, j))
            pairs.sort()
        used_det: set[int] = set()
        used_track: set[int] = set()
        for _, i, j in pairs:
            if i in used_det or j in used_track:
                continue
            used_det.add(i)
            used_track.add(j)
            self._update(tracks[j], detections[i], t_s)
        for i, det in enumerate(detections):
            if i not in used_det:
                shaped, width = det[6], det[10]
                tracks.append(
                    _Track(
                        id=self._next_id,
                        x_m=det[1],
                        y_m=det[2],
                        radius_m=det[3],
                        last_seen_s=t_s,
                        n_hits=1,
                        shaped=shaped,
                        evidence_width_rad=math.inf if shaped else width,
                    )
                )
                self._next_id += 1

    def _update(self, track: _Track, det: RawDetection, t_s: float) -> None:
        _, det_x, det_y, det_radius, _, _, det_shaped, _, _, _, det_width, det_truncated, _ = det
        previous_s = track.last_seen_s
        if t_s > previous_s:  # max(previous_s, t_s), without the call
            track.last_seen_s = t_s
        track.n_hits += 1
        if track.shaped and not det_shaped:
            return  # a single beam confirms the obstacle but says nothing of its shape
        replace = (det_shaped and not track.shaped) or (
            not det_shaped and det_width < track.evidence_width_rad - 1e-9
        )
        if replace:  # better evidence: a shape, or a narrower beam
            track.x_m, track.y_m, track.radius_m = det_x, det_y, det_radius
            track.shaped = det_shaped
            track.evidence_width_rad = math.inf if det_shaped else det_width
            track.vx_mps = track.vy_mps = 0.0
            return
        if not det_shaped and det_width > track.evidence_width_rad + 1e-9:
            return  # a wider beam than the track's best evidence adds nothing
        # Alpha-beta filter: predict with the estimated velocity, correct by the residual.
        dt = t_s - previous_s
        px = track.x_m + track.vx_mps * dt
        py = track.y_m + track.vy_mps * dt
        res_x, res_y = det_x - px, det_y - py
        config = self.config
        weight = 1.0 / track.n_hits
        if not weight > config.smoothing:  # max(smoothing, 1 / n_hits), without the call
            weight = config.smoothing
        track.x_m = px + weight * res_x
        track.y_m = py + weight * res_y
        track.radius_m += weight * (det_radius - track.radius_m)
        # Only a fully seen obstacle teaches velocity: a cluster cut by the range limit grows
        # as the vehicle nears it, which is not motion.
        if det_shaped and not det_truncated and dt > 1e-6 and config.velocity_gain > 0:
            gain = config.velocity_gain / dt
            vx = track.vx_mps + gain * res_x
            vy = track.vy_mps + gain * res_y
            speed = math.hypot(vx, vy)
            scale = min(1.0, self.config.max_speed_mps / speed) if speed > 0 else 1.0
            track.vx_mps, track.vy_mps = vx * scale, vy * scale

    def _forget(self, t_s: float) -> None:
        self._tracks = [tr for tr in self._tracks if t_s - tr.last_seen_s <= self.config.timeout_s]


_BEAM_MARGIN_RAD = math.radians(3.0)


def _gap_m(det: RawDetection, track: _Track) -> float:
    """Association distance: between centres (from a shaped detection to an unshaped track's
    blob: to its surface); for a detection without a shape (one beam, radius unknown), between
    its range and the range the track would return in the same sector (``inf`` when the track
    is not in that sector)."""
    _, det_x, det_y, _, range_m, _, shaped, sensor_x, sensor_y, direction, width, _, _ = det
    if shaped:
        centres = math.hypot(det_x - track.x_m, det_y - track.y_m)
        # A shaped detection inside a beam's blob is that blob, seen properly at last.
        return centres if track.shaped else max(0.0, centres - track.radius_m)
    dx, dy = track.x_m - sensor_x, track.y_m - sensor_y
    delta_c = wrap_pi(direction - math.atan2(dy, dx))
    # The margin keeps a grazing beam on a track whose estimate is a little small or off.
    half_width = width / 2.0 + _BEAM_MARGIN_RAD
    expected = nearest_return_m(
        math.hypot(dx, dy), delta_c, track.radius_m, half_width, ops=SCALAR_OPS
    )
    return abs(expected - range_m)
