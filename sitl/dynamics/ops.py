"""The two arithmetic backends behind the one set of SITL equations.

Every equation of ``sitl.dynamics.model`` and ``sitl.control.cascade`` is written once, with
``+ - * /`` and the few functions of an :class:`Ops` backend. With :data:`SCALAR_OPS` the
arguments are Python floats (the single-vehicle SITL path: no array overhead, about 10x faster
than numpy at N = 1); with :data:`NUMPY_OPS` they are float64 arrays of shape (N,) (the batch
path, one column per state component). A test holds both backends to the same numbers.

Mode flags are floats 0.0 / 1.0 and modes are blended by multiplication, which both backends
evaluate identically and without branches.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

Num = Any  # a float (scalar backend) or a float64 array of shape (N,) (numpy backend)


def _clip_scalar(value: float, low: float, high: float) -> float:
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


def _where_scalar(condition: bool, a: float, b: float) -> float:
    return a if condition else b


@dataclass(frozen=True, slots=True)
class Ops:
    """The functions the shared equations may call besides arithmetic operators."""

    name: str
    sin: Callable[[Num], Num]
    cos: Callable[[Num], Num]
    tan: Callable[[Num], Num]
    sqrt: Callable[[Num], Num]
    asin: Callable[[Num], Num]
    atan2: Callable[[Num, Num], Num]
    exp: Callable[[Num], Num]
    clip: Callable[[Num, Num, Num], Num]
    minimum: Callable[[Num, Num], Num]
    maximum: Callable[[Num, Num], Num]
    max4: Callable[[Num, Num, Num, Num], Num]
    min4: Callable[[Num, Num, Num, Num], Num]
    where: Callable[[Any, Num, Num], Num]


SCALAR_OPS = Ops(
    name="scalar",
    sin=math.sin,
    cos=math.cos,
    tan=math.tan,
    sqrt=math.sqrt,
    asin=math.asin,
    atan2=math.atan2,
    exp=math.exp,
    clip=_clip_scalar,
    minimum=min,  # the C builtins: no Python frame per call
    maximum=max,
    max4=_max4_scalar,
    min4=_min4_scalar,
    where=_where_scalar,
)

NUMPY_OPS = Ops(
    name="numpy",
    sin=np.sin,
    cos=np.cos,
    tan=np.tan,
    sqrt=np.sqrt,
    asin=np.arcsin,
    atan2=np.arctan2,
    exp=np.exp,
    clip=np.clip,
    minimum=np.minimum,
    maximum=np.maximum,
    max4=_max4_numpy,
    min4=_min4_numpy,
    where=np.where,
)
