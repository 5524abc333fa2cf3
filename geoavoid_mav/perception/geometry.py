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

from geoavoid_mav.util.ops import NUMPY_OPS, Ops


def nearest_return_m(
    distance_m: ArrayLike,
    delta_c_rad: ArrayLike,
    radius_m: ArrayLike,
    half_width_rad: ArrayLike,
    *,
    ops: Ops = NUMPY_OPS,
) -> NDArray[np.float64]:
    """Nearest return of a circle within a sector, metres (``inf`` when none); broadcasts.

    ``delta_c_rad`` must already be wrapped to (-pi, pi]. ``ops=SCALAR_OPS`` takes and gives
    floats (the tracker's one-pair association test), the default numpy arrays (the SITL).
    """
    o = ops
    d = o.asarray(distance_m)
    r = o.asarray(radius_m)
    delta_c = o.asarray(delta_c_rad)
    hw = o.asarray(half_width_rad)
    delta = o.minimum(o.maximum(0.0, delta_c - hw), delta_c + hw)
    along = d * o.cos(delta)
    across = d * o.sin(delta)
    disc = r * r - across * across
    hit = (disc >= 0.0) & (along > 0.0)
    ranges = o.where(hit, along - o.sqrt(o.maximum(disc, 0.0)), math.inf)
    return o.where(d <= r, 0.0, ranges)
