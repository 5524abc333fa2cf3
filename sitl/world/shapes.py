"""The world's fixed non-circular obstacles: walls (slabs) and boxes, as convex polygons.

One geometry for everyone: the range sensor ray-casts :attr:`corners_m` (the solid shape),
the scorer measures :meth:`distance_m` (summary.json's ``min_distance_m``, against
``radius_m``), and the kinematic model's perfect sensing hands the guidance the circle
:meth:`nearest_point` with radius ``radius_m``.

- A :class:`Slab` (a world file's wall) is the rectangle ``thickness_m`` wide around its centre
  line from ``start`` to ``end``. The contract scores it by the distance to the centre line with
  ``radius_m`` = half the thickness, so contact is still D < radius_m + R_mc (a capsule; at the
  wall's ends it is rounder than the slab the sensor sees: the slab's corners stand 0.41 x the
  half thickness outside it).
- A :class:`Block` (a box) is a rectangle of ``length_m`` x ``width_m`` around its centre, its
  length at ``yaw_rad`` counter-clockwise from east. It is scored by the distance to the
  rectangle itself (0 inside) with ``radius_m`` = 0, so contact is D < R_mc, exact at corners.

All positions ENU metres; functions broadcast over arrays of points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
Corners = tuple[tuple[float, float], tuple[float, float], tuple[float, float], tuple[float, float]]


def _rectangle(cx: float, cy: float, ux: float, uy: float, half_length_m: float,
               half_width_m: float) -> Corners:
    """The corners, counter-clockwise, of the rectangle around (cx, cy) with unit axis (ux, uy)."""
    ax, ay = ux * half_length_m, uy * half_length_m  # along the axis
    bx, by = -uy * half_width_m, ux * half_width_m  # across it, to the left
    return (
        (cx - ax - bx, cy - ay - by),
        (cx + ax - bx, cy + ay - by),
        (cx + ax + bx, cy + ay + by),
        (cx - ax + bx, cy - ay + by),
    )


def segment_nearest(px: ArrayLike, py: ArrayLike, ax: float, ay: float, bx: float,
                    by: float) -> tuple[FloatArray, FloatArray]:
    """The point of segment a-b nearest each point (px, py)."""
    x = np.asarray(px, dtype=np.float64)
    y = np.asarray(py, dtype=np.float64)
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    u = np.clip(((x - ax) * dx + (y - ay) * dy) / length2, 0.0, 1.0) if length2 > 0 else 0.0 * x
    return ax + u * dx, ay + u * dy


def polygon_nearest(px: ArrayLike, py: ArrayLike,
                    corners: Corners) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """The boundary point of a convex polygon (corners counter-clockwise) nearest each point,
    and whether the point is inside."""
    x = np.asarray(px, dtype=np.float64)
    y = np.asarray(py, dtype=np.float64)
    best_x = np.full(x.shape, math.nan)
    best_y = np.full(x.shape, math.nan)
    best_d = np.full(x.shape, math.inf)
    inside = np.ones(x.shape, dtype=bool)
    for i, (ax, ay) in enumerate(corners):
        bx, by = corners[(i + 1) % len(corners)]
        nx, ny = segment_nearest(x, y, ax, ay, bx, by)
        d = np.hypot(x - nx, y - ny)
        closer = d < best_d
        best_x = np.where(closer, nx, best_x)
        best_y = np.where(closer, ny, best_y)
        best_d = np.minimum(d, best_d)
        inside &= (bx - ax) * (y - ay) - (by - ay) * (x - ax) >= 0.0  # left of every edge
    return best_x, best_y, inside


@dataclass(frozen=True)
class Slab:
    """A wall: centre line ``start_m`` -> ``end_m`` [ENU m], ``thickness_m`` [m], fixed."""

    id: str
    start_m: tuple[float, float]
    end_m: tuple[float, float]
    thickness_m: float

    @property
    def radius_m(self) -> float:
        """summary.json's ``radius_m``: half the thickness (the contract)."""
        return 0.5 * self.thickness_m

    @property
    def length_m(self) -> float:
        return math.dist(self.start_m, self.end_m)

    @property
    def corners_m(self) -> Corners:
        """The slab's rectangle, counter-clockwise (what the range sensor sees)."""
        (ax, ay), (bx, by) = self.start_m, self.end_m
        length = self.length_m
        ux, uy = (bx - ax) / length, (by - ay) / length
        return _rectangle(0.5 * (ax + bx), 0.5 * (ay + by), ux, uy, 0.5 * length,
                          0.5 * self.thickness_m)

    def nearest_point(self, px: ArrayLike, py: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """The point of the centre line nearest (px, py)."""
        (ax, ay), (bx, by) = self.start_m, self.end_m
        return segment_nearest(px, py, ax, ay, bx, by)

    def distance_m(self, px: ArrayLike, py: ArrayLike) -> FloatArray:
        """Distance from (px, py) to the centre line (compare with radius_m + R_mc)."""
        nx, ny = self.nearest_point(px, py)
        return np.hypot(np.asarray(px) - nx, np.asarray(py) - ny)


@dataclass(frozen=True)
class Block:
    """A box: centre (x_m, y_m) [ENU m], ``length_m`` along ``yaw_rad`` (CCW from east),
    ``width_m`` across, fixed."""

    id: str
    x_m: float
    y_m: float
    length_m: float
    width_m: float
    yaw_rad: float = 0.0

    @property
    def radius_m(self) -> float:
        """summary.json's ``radius_m``: 0, the distance is to the box itself."""
        return 0.0

    @property
    def corners_m(self) -> Corners:
        """The box's rectangle, counter-clockwise."""
        return _rectangle(self.x_m, self.y_m, math.cos(self.yaw_rad), math.sin(self.yaw_rad),
                          0.5 * self.length_m, 0.5 * self.width_m)

    def nearest_point(self, px: ArrayLike, py: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """The box's point nearest (px, py): on its boundary, or (px, py) itself inside."""
        nx, ny, inside = polygon_nearest(px, py, self.corners_m)
        return np.where(inside, px, nx), np.where(inside, py, ny)

    def distance_m(self, px: ArrayLike, py: ArrayLike) -> FloatArray:
        """Distance from (px, py) to the box, 0 inside (compare with R_mc)."""
        nx, ny = self.nearest_point(px, py)
        return np.hypot(np.asarray(px) - nx, np.asarray(py) - ny)


Shape = Slab | Block
