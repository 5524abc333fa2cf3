"""The one closed form of a sector's nearest return from a circle (SITL ray-cast and tracker).

A circle of radius ``R`` whose centre is at distance ``d`` from the sensor, at angular offset
``delta_c`` from a sector's centre (any sense, radians): the ray at offset ``delta`` from the
centre direction hits at ``d cos(delta) - sqrt(R^2 - d^2 sin^2(delta))`` when
``|delta| <= asin(R / d)``, a range growing with ``|delta|``; so the nearest return anywhere in
the sector ``delta_c +/- half_width`` is the ray at the offset in that interval nearest to
zero. A sensor inside the circle (``d <= R``) reads 0.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray


def nearest_return_m(
    distance_m: ArrayLike, delta_c_rad: ArrayLike, radius_m: ArrayLike, half_width_rad: ArrayLike
) -> NDArray[np.float64]:
    """Nearest return of a circle within a sector, metres (``inf`` when none); broadcasts.

    ``delta_c_rad`` must already be wrapped to (-pi, pi].
    """
    d = np.asarray(distance_m, dtype=np.float64)
    r = np.asarray(radius_m, dtype=np.float64)
    delta_c = np.asarray(delta_c_rad, dtype=np.float64)
    hw = np.asarray(half_width_rad, dtype=np.float64)
    delta = np.minimum(np.maximum(0.0, delta_c - hw), delta_c + hw)
    along = d * np.cos(delta)
    across = d * np.sin(delta)
    disc = r * r - across * across
    hit = (disc >= 0.0) & (along > 0.0)
    ranges = np.where(hit, along - np.sqrt(np.maximum(disc, 0.0)), math.inf)
    return np.where(d <= r, 0.0, ranges)
