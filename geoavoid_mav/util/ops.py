"""The two arithmetic backends behind every equation written once for one vehicle and for many.

The guidance laws (:mod:`geoavoid_mav.guidance.laws`, Eq. 7-33) and the SITL's physics and
inner loops (:mod:`sitl.dynamics.model`, :mod:`sitl.control.cascade`, Eq. 1-4) are each
written once, with ``+ - * / < >`` and the functions of an :class:`Ops` backend (the keyword
``ops``):

- :data:`SCALAR_OPS`: the arguments are Python floats and the result is a float (or bool /
  int). The single-vehicle paths (the service's guidance step, the SITL's vehicle) take it:
  no per-call overhead of tiny arrays (about 11x faster than numpy at N = 1, bench/README.md).
- :data:`NUMPY_OPS`: the arguments are float64 arrays that broadcast (vehicle quantities
  (N,), obstacle quantities (N, M)): the batch paths.

Tests hold each pair of paths to the same numbers (tests/test_guidance_scalar.py,
tests/test_sitl_dynamics.py, tests/test_sitl_control.py). Mode flags in the SITL's equations
are floats 0.0 / 1.0 blended by multiplication, which both backends evaluate identically.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Num = Any  # a float (scalar backend) or a float64 array (numpy backend)


def _where_scalar(condition: Any, a: Any, b: Any) -> Any:
    return a if condition else b


def _clip_scalar(value: float, low: float, high: float) -> float:
    # The comparisons let NaN through, as np.clip does.
    if value < low:
        return low
    if value > high:
        return high
    return value


def _max4_scalar(a: float, b: float, c: float, d: float) -> float:
    return max(a, b, c, d)


def _min4_scalar(a: float, b: float, c: float, d: float) -> float:
    return min(a, b, c, d)


def _max4_numpy(a: Num, b: Num, c: Num, d: Num) -> Num:
    return np.maximum(np.maximum(a, b), np.maximum(c, d))


def _min4_numpy(a: Num, b: Num, c: Num, d: Num) -> Num:
    return np.minimum(np.minimum(a, b), np.minimum(c, d))


def _asarray_numpy(value: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(value, dtype=np.float64)


def _int8_numpy(value: ArrayLike) -> NDArray[np.int8]:
    return np.asarray(value).astype(np.int8)


@dataclass(frozen=True, slots=True)
class Ops:
    """The functions the shared equations may call besides the arithmetic operators."""

    name: str
    asarray: Callable[[Any], Any]
    sub: Callable[[Any, Any], Any]
    mul: Callable[[Any, Any], Any]
    div: Callable[[Any, Any], Any]
    sin: Callable[[Num], Num]
    cos: Callable[[Num], Num]
    tan: Callable[[Num], Num]
    sqrt: Callable[[Num], Num]
    asin: Callable[[Num], Num]
    atan2: Callable[[Num, Num], Num]
    hypot: Callable[[Num, Num], Num]
    exp: Callable[[Num], Num]
    abs: Callable[[Num], Num]
    clip: Callable[[Num, Num, Num], Num]
    minimum: Callable[[Num, Num], Num]
    maximum: Callable[[Num, Num], Num]
    max4: Callable[[Num, Num, Num, Num], Num]
    min4: Callable[[Num, Num, Num, Num], Num]
    where: Callable[[Any, Num, Num], Num]
    int8: Callable[[Any], Any]


# Every argument is finite where the guidance core calls these (it zeroes non-finite inputs
# first), so the builtins min/max behave as np.minimum/np.maximum there; they are C calls,
# with no Python frame per call.
SCALAR_OPS = Ops(
    name="scalar",
    asarray=float,
    sub=operator.sub,
    mul=operator.mul,
    div=operator.truediv,
    sin=math.sin,
    cos=math.cos,
    tan=math.tan,
    sqrt=math.sqrt,
    asin=math.asin,
    atan2=math.atan2,
    hypot=math.hypot,
    exp=math.exp,
    abs=abs,
    clip=_clip_scalar,
    minimum=min,
    maximum=max,
    max4=_max4_scalar,
    min4=_min4_scalar,
    where=_where_scalar,
    int8=int,
)

NUMPY_OPS = Ops(
    name="numpy",
    asarray=_asarray_numpy,
    sub=np.subtract,
    mul=np.multiply,
    div=np.divide,
    sin=np.sin,
    cos=np.cos,
    tan=np.tan,
    sqrt=np.sqrt,
    asin=np.arcsin,
    atan2=np.arctan2,
    hypot=np.hypot,
    exp=np.exp,
    abs=np.abs,
    clip=np.clip,
    minimum=np.minimum,
    maximum=np.maximum,
    max4=_max4_numpy,
    min4=_min4_numpy,
    where=np.where,
    int8=_int8_numpy,
)

__all__ = ["NUMPY_OPS", "SCALAR_OPS", "Num", "Ops"]
