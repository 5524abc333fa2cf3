"""The SITL's 2-D range sensor: a ray-cast of sector scans against cylinders and polygons.

Geometry (ENU paper frame, circles in 2-D): the vehicle at (x, y) with heading psi (CCW from
east), obstacles as circles (centre, radius). Sector ``i`` is centred on the bearing
``angle_offset + i * increment`` clockwise from the nose (MAV_FRAME_BODY_FRD, level flight) or
from north (north-aligned scans), exactly as OBSTACLE_DISTANCE numbers its elements, and spans
``+/- increment / 2`` around it.

**A sector's reading is the nearest return anywhere within the sector's width**, not the ray
along the sector centre. That is what a spinning 2-D lidar feeding OBSTACLE_DISTANCE reports
(its many beams are binned to the nearest per sector, as ArduPilot's proximity library does),
and it is the safe choice: an obstacle thinner than a sector is never missed. The closed form
(no beam sampling) is :func:`geoavoid_mav.perception.geometry.nearest_return_m`.

Walls and boxes are convex polygons (``sitl.world.shapes``, corners counter-clockwise):
:func:`cast_polygon_ranges`. The nearest point of a convex polygon within a sector's wedge is
its nearest point overall when that lies inside the wedge, and otherwise lies on one of the
wedge's two edges (a local minimum of the distance inside the open wedge would be the global
one), where it is the first hit of that edge's ray: so again no beam sampling, two rays per
sector. A sector's reading is the nearest over cylinders and polygons.

A sensor inside an obstacle reads 0 in every sector. True ranges beyond ``max_range_m`` are
``inf`` (no obstacle). Noise (Gaussian, ``noise_std_m``) is added to hits; a noisy reading past
``max_range_m`` becomes free and one nearer than ``min_range_m`` reads ``min_range_m`` (as the
OBSTACLE_DISTANCE encoder writes it). Each sector independently drops out (``nan``, unknown)
with probability ``dropout_prob``. Randomness comes from an injected ``numpy.random.Generator``.

Every function broadcasts over a batch of B vehicles (the batch simulator) and M obstacles;
the single-vehicle SITL passes B = 1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.frames import (
    bearing_ned_from_body_frd,
    body_frd_from_bearing_ned,
    psi_enu_from_yaw_ned,
    wrap_pi,
    yaw_ned_from_psi_enu,
)
from geoavoid_mav.perception.geometry import nearest_return_m
from geoavoid_mav.perception.scan import OBSTACLE_DISTANCE_SECTORS, RangeScan, ScanFrame


@dataclass(frozen=True)
class RangeSensorConfig:
    """The range sensor of a world file's ``sensor:`` section.

    ``sectors``: number of sectors (1..72, OBSTACLE_DISTANCE's size); ``increment_deg``: width
    and spacing of sectors, degrees (default ``360 / sectors``); ``angle_offset_deg``: bearing of
    sector 0, degrees clockwise; ``min_range_m`` / ``max_range_m``: measurable range, metres;
    ``rate_hz``: scans per second; ``noise_std_m``: standard deviation of the range noise,
    metres; ``dropout_prob``: probability that a sector reads unknown, per scan;
    ``frame``: BODY_FRD (bearings from the nose) or NORTH_ALIGNED (from north).
    """

    sectors: int = 72
    increment_deg: float = math.nan  # nan: 360 / sectors
    angle_offset_deg: float = 0.0
    min_range_m: float = 0.2
    max_range_m: float = 5.0
    rate_hz: float = 10.0
    noise_std_m: float = 0.0
    dropout_prob: float = 0.0
    frame: ScanFrame = ScanFrame.BODY_FRD

    def __post_init__(self) -> None:
        if math.isnan(self.increment_deg) and self.sectors > 0:
            object.__setattr__(self, "increment_deg", 360.0 / self.sectors)
        problems: list[str] = []
        if not 1 <= self.sectors <= OBSTACLE_DISTANCE_SECTORS:
            problems.append(f"sensor.sectors: {self.sectors} not in 1..72")
        if not 0.0 < self.increment_deg * self.sectors <= 360.0 + 1e-9:
            problems.append(
                f"sensor.increment_deg: {self.increment_deg} x {self.sectors} sectors "
                "must cover more than 0 and at most 360 degrees"
            )
        if not math.isfinite(self.angle_offset_deg):
            problems.append(f"sensor.angle_offset_deg: {self.angle_offset_deg} is not finite")
        if not 0.0 <= self.min_range_m < self.max_range_m <= 655.0:
            problems.append(
                f"sensor.min_range_m/max_range_m: {self.min_range_m}/{self.max_range_m}; "
                "need 0 <= min < max <= 655 (the centimetre range of OBSTACLE_DISTANCE)"
            )
        if not 0.0 < self.rate_hz <= 1000.0:
            problems.append(f"sensor.rate_hz: {self.rate_hz} not in (0, 1000]")
        if not 0.0 <= self.noise_std_m < 10.0:
            problems.append(f"sensor.noise_std_m: {self.noise_std_m} not in [0, 10)")
        if not 0.0 <= self.dropout_prob <= 1.0:
            problems.append(f"sensor.dropout_prob: {self.dropout_prob} not in [0, 1]")
        if problems:
            raise ConfigError(problems[0], tuple(problems))

    @classmethod
    def from_mapping(cls, section: Mapping[str, object], path: str = "sensor") -> RangeSensorConfig:
        """Build from a world file's ``sensor:`` mapping; ConfigError names ``path.field``."""
        known = {
            "sectors": int,
            "increment_deg": float,
            "angle_offset_deg": float,
            "min_range_m": float,
            "max_range_m": float,
            "rate_hz": float,
            "noise_std_m": float,
            "dropout_prob": float,
        }
        values: dict[str, object] = {}
        problems: list[str] = []
        for key, raw in section.items():
            if key == "frame":
                if raw in ("body_frd", "north_aligned"):
                    values["frame"] = ScanFrame(raw)
                else:
                    problems.append(f"{path}.frame: {raw!r} is not body_frd or north_aligned")
                continue
            kind = known.get(str(key))
            if kind is None:
                problems.append(f"{path}.{key}: unknown field (expected one of {sorted(known)})")
                continue
            if isinstance(raw, bool) or not isinstance(raw, int | float):
                problems.append(f"{path}.{key}: expected a number, got {raw!r}")
                continue
            if kind is int and float(raw) != int(raw):
                problems.append(f"{path}.{key}: expected a whole number, got {raw!r}")
                continue
            if not math.isfinite(float(raw)):
                problems.append(f"{path}.{key}: {raw!r} is not finite")
                continue
            values[str(key)] = kind(raw)
        if problems:
            raise ConfigError(problems[0], tuple(problems))
        try:
            return cls(**values)  # type: ignore[arg-type]
        except ConfigError as error:
            fixed = tuple(p.replace("sensor.", f"{path}.", 1) for p in error.problems)
            raise ConfigError(fixed[0], fixed) from None

    def bearings_rad(self) -> NDArray[np.float64]:
        """Sector centre bearings, radians clockwise, shape (sectors,), wrapped to (-pi, pi]."""
        deg = self.angle_offset_deg + self.increment_deg * np.arange(self.sectors)
        return np.asarray(wrap_pi(np.radians(deg)), dtype=np.float64)


def cast_nearest_ranges(
    x_m: ArrayLike,
    y_m: ArrayLike,
    psi_rad: ArrayLike,
    obstacles_x_m: ArrayLike,
    obstacles_y_m: ArrayLike,
    obstacles_radius_m: ArrayLike,
    bearings_rad: ArrayLike,
    half_width_rad: float,
    max_range_m: float,
    north_aligned: bool = False,
    obstacles_valid: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """True nearest-return range per sector, shape (B, N); ``inf`` where nothing is in range.

    Vehicle ``x_m, y_m, psi_rad``: shape (B,) or scalars (ENU, psi CCW from east). Obstacles:
    shape (M,) shared by the batch, or (B, M) per vehicle; ``obstacles_valid`` masks padding.
    ``bearings_rad``: shape (N,), sector centres clockwise from the nose (or from north when
    ``north_aligned``); each sector spans ``+/- half_width_rad``.
    """
    x = np.atleast_1d(np.asarray(x_m, dtype=np.float64))
    y = np.atleast_1d(np.asarray(y_m, dtype=np.float64))
    psi = np.atleast_1d(np.asarray(psi_rad, dtype=np.float64))
    ox = np.asarray(obstacles_x_m, dtype=np.float64)
    oy = np.asarray(obstacles_y_m, dtype=np.float64)
    radius = np.asarray(obstacles_radius_m, dtype=np.float64)
    bearings = np.asarray(bearings_rad, dtype=np.float64)
    batch = max(x.shape[0], y.shape[0], psi.shape[0])
    if ox.shape[-1] == 0:
        return np.full((batch, bearings.shape[0]), math.inf)
    dx = ox.reshape((-1, ox.shape[-1]) if ox.ndim > 1 else (1, -1)) - x[:, None]  # (B, M)
    dy = oy.reshape((-1, oy.shape[-1]) if oy.ndim > 1 else (1, -1)) - y[:, None]
    r = np.broadcast_to(radius, dx.shape)
    d = np.hypot(dx, dy)
    # Bearing of each obstacle centre: ENU direction -> clockwise from north -> from the nose.
    bearing_ned = yaw_ned_from_psi_enu(np.arctan2(dy, dx))
    if north_aligned:
        theta = bearing_ned
    else:
        theta = body_frd_from_bearing_ned(bearing_ned, yaw_ned_from_psi_enu(psi)[:, None])
    # Only (vehicle, obstacle) pairs whose near surface is within range can hit: compute those
    # pairs alone, (P, N), then take each vehicle's nearest over its pairs.
    reachable = d - r <= max_range_m
    if obstacles_valid is not None:
        reachable &= np.broadcast_to(np.asarray(obstacles_valid, dtype=bool), dx.shape)
    rows, cols = np.nonzero(reachable)  # row-major: grouped by vehicle
    out = np.full((batch, bearings.shape[0]), math.inf)
    if rows.size == 0:
        return out
    dp = d[rows, cols][:, None]  # (P, 1)
    rp = r[rows, cols][:, None]
    delta_c = wrap_pi(bearings[None, :] - theta[rows, cols][:, None])  # (P, N)
    ranges = nearest_return_m(dp, delta_c, rp, half_width_rad)
    starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
    nearest = np.minimum.reduceat(ranges, starts, axis=0)
    nearest[nearest > max_range_m] = math.inf
    out[rows[starts]] = nearest
    return out


def cast_polygon_ranges(
    x_m: ArrayLike,
    y_m: ArrayLike,
    psi_rad: ArrayLike,
    polygons_m: ArrayLike,
    bearings_rad: ArrayLike,
    half_width_rad: float,
    max_range_m: float,
    north_aligned: bool = False,
) -> NDArray[np.float64]:
    """True nearest-return range per sector from convex polygons, shape (B, N); ``inf`` free.

    ``polygons_m``: shape (K, C, 2), K polygons of C corners each, counter-clockwise, ENU
    metres, fixed. Vehicle and sectors as :func:`cast_nearest_ranges`. A sensor inside a
    polygon reads 0.
    """
    x = np.atleast_1d(np.asarray(x_m, dtype=np.float64))
    y = np.atleast_1d(np.asarray(y_m, dtype=np.float64))
    psi = np.atleast_1d(np.asarray(psi_rad, dtype=np.float64))
    poly = np.asarray(polygons_m, dtype=np.float64).reshape(-1, *np.shape(polygons_m)[-2:])
    bearings = np.asarray(bearings_rad, dtype=np.float64)
    batch = max(x.shape[0], y.shape[0], psi.shape[0])
    x, y, psi = (np.broadcast_to(a, (batch,)) for a in (x, y, psi))
    n = bearings.shape[0]
    if poly.shape[0] == 0:
        return np.full((batch, n), math.inf)
    a = poly[None, :, :, :] - np.stack((x, y), axis=-1)[:, None, None, :]  # (B, K, C, 2)
    b = np.roll(a, -1, axis=2)  # each edge a -> b, relative to the sensor
    e = b - a
    # Nearest point of each polygon: the nearest point of its nearest edge (B, K).
    u = np.clip(-(a * e).sum(-1) / np.maximum((e * e).sum(-1), 1e-300), 0.0, 1.0)
    near = a + u[..., None] * e
    near_d = np.hypot(near[..., 0], near[..., 1])
    k_edge = np.argmin(near_d, axis=2)
    nearest = np.take_along_axis(near, k_edge[..., None, None], axis=2)[:, :, 0, :]  # (B, K, 2)
    dist = np.take_along_axis(near_d, k_edge[..., None], axis=2)[..., 0]
    inside = np.all(e[..., 0] * (-a[..., 1]) - e[..., 1] * (-a[..., 0]) >= 0.0, axis=2)
    # The sector (centre bearing, clockwise) of that point (B, K) -> which sectors it is in.
    bearing_ned = yaw_ned_from_psi_enu(np.arctan2(nearest[..., 1], nearest[..., 0]))
    theta = (bearing_ned if north_aligned
             else body_frd_from_bearing_ned(bearing_ned, yaw_ned_from_psi_enu(psi)[:, None]))
    in_sector = np.abs(wrap_pi(bearings[None, None, :] - theta[..., None])) <= half_width_rad
    ranges = np.where(in_sector, dist[..., None], math.inf)  # (B, K, N)
    # Otherwise the first hit along each edge of the wedge: rays at centre -/+ half width.
    edges_cw = np.concatenate((bearings - half_width_rad, bearings + half_width_rad))  # (2N,)
    yaw_ned = np.zeros(batch) if north_aligned else yaw_ned_from_psi_enu(psi)
    ray_psi = psi_enu_from_yaw_ned(bearing_ned_from_body_frd(edges_cw[None, :],
                                                             yaw_ned[:, None]))  # (B, 2N)
    dx = np.cos(ray_psi)[:, None, None, :]  # (B, 1, 1, 2N)
    dy = np.sin(ray_psi)[:, None, None, :]
    ax, ay = a[..., 0][..., None], a[..., 1][..., None]  # (B, K, C, 1)
    ex, ey = e[..., 0][..., None], e[..., 1][..., None]
    # Solve t d = a + s e: t = (a x e) / (d x e), s = (a x d) / (d x e).
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ax * ey - ay * ex) / denom
        s = (ax * dy - ay * dx) / denom
    hit = (np.abs(denom) > 1e-12) & (s >= 0.0) & (s <= 1.0) & (t >= 0.0)
    first = np.where(hit, t, math.inf).min(axis=2)  # (B, K, 2N)
    ranges = np.minimum(ranges, np.minimum(first[..., :n], first[..., n:]))
    ranges = np.where(inside[..., None], 0.0, ranges)
    out = ranges.min(axis=1)
    out[out > max_range_m] = math.inf
    return out


def apply_sensor_effects(
    true_ranges_m: NDArray[np.float64],
    rng: np.random.Generator,
    noise_std_m: float,
    dropout_prob: float,
    min_range_m: float,
    max_range_m: float,
) -> NDArray[np.float64]:
    """Noise, range limits and dropout on true ranges (any shape); a new array."""
    out = np.array(true_ranges_m, dtype=np.float64, copy=True)
    if noise_std_m > 0.0:
        noise = rng.normal(0.0, noise_std_m, size=out.shape)
        finite = np.isfinite(out)
        out[finite] += noise[finite]
    out[out > max_range_m] = math.inf
    out[out < min_range_m] = min_range_m
    if dropout_prob > 0.0:
        out[rng.random(size=out.shape) < dropout_prob] = math.nan
    return out


class RangeSensor:
    """The SITL's range sensor: :class:`RangeSensorConfig` plus an injected random generator."""

    def __init__(self, config: RangeSensorConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._bearings_rad = config.bearings_rad()
        self._half_width_rad = math.radians(config.increment_deg) / 2.0

    @property
    def bearings_rad(self) -> NDArray[np.float64]:
        """Sector centre bearings, radians clockwise (nose or north), shape (N,)."""
        return self._bearings_rad

    def measure(
        self,
        x_m: ArrayLike,
        y_m: ArrayLike,
        psi_rad: ArrayLike,
        obstacles_x_m: ArrayLike,
        obstacles_y_m: ArrayLike,
        obstacles_radius_m: ArrayLike,
        obstacles_valid: ArrayLike | None = None,
        polygons_m: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """Measured ranges, shape (B, N): metres, ``inf`` free, ``nan`` dropout.

        ``polygons_m`` (K, C, 2): fixed walls and boxes besides the cylinders."""
        cfg = self.config
        true_m = cast_nearest_ranges(
            x_m,
            y_m,
            psi_rad,
            obstacles_x_m,
            obstacles_y_m,
            obstacles_radius_m,
            self._bearings_rad,
            self._half_width_rad,
            cfg.max_range_m,
            north_aligned=cfg.frame is ScanFrame.NORTH_ALIGNED,
            obstacles_valid=obstacles_valid,
        )
        if polygons_m is not None and np.size(polygons_m) > 0:
            true_m = np.minimum(true_m, cast_polygon_ranges(
                x_m, y_m, psi_rad, polygons_m, self._bearings_rad, self._half_width_rad,
                cfg.max_range_m, north_aligned=cfg.frame is ScanFrame.NORTH_ALIGNED,
            ))
        return apply_sensor_effects(
            true_m, self._rng, cfg.noise_std_m, cfg.dropout_prob, cfg.min_range_m, cfg.max_range_m
        )

    def scan(
        self,
        t_s: float,
        x_m: float,
        y_m: float,
        psi_rad: float,
        obstacles_x_m: ArrayLike,
        obstacles_y_m: ArrayLike,
        obstacles_radius_m: ArrayLike,
        source_id: int = 0,
        polygons_m: ArrayLike | None = None,
    ) -> RangeScan:
        """One vehicle's scan at ``t_s`` as a :class:`RangeScan` (ready to encode)."""
        distances = self.measure(
            x_m, y_m, psi_rad, obstacles_x_m, obstacles_y_m, obstacles_radius_m,
            polygons_m=polygons_m,
        )[0]
        cfg = self.config
        return RangeScan(
            t_s=float(t_s),
            bearings_rad=self._bearings_rad.copy(),
            distances_m=distances,
            frame=cfg.frame,
            min_range_m=cfg.min_range_m,
            max_range_m=cfg.max_range_m,
            sector_width_rad=2.0 * self._half_width_rad,
            source_id=int(source_id),
        )
