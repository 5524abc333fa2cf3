"""Wind: a steady mean plus horizontal gusts, felt by the vehicle as drag on its airspeed.

The gust on each horizontal axis is a first-order Gauss-Markov (Ornstein-Uhlenbeck) process of
standard deviation ``gust_std_mps`` and correlation time ``gust_time_constant_s``, sampled with
its exact discretisation ``g <- a g + sigma sqrt(1 - a^2) n``, ``a = exp(-dt / tau)``, n ~ N(0, 1)
from a seeded generator, so a run is reproducible from its seed. The drag it causes is the
linear drag of ``sitl.dynamics.model`` (coefficients in ``AirframeParams``).
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from geoavoid_mav.errors import ConfigError


@dataclass(frozen=True, slots=True)
class WindModel:
    """Steady wind in frame E (ENU, the velocity of the air, m/s) and gust statistics.

    ``mean_east_mps``, ``mean_north_mps``: the air's velocity (wind blowing *towards* +x is
    positive ``mean_east_mps``). ``gust_std_mps``: standard deviation of each horizontal gust
    component. ``gust_time_constant_s``: correlation time of the gusts.
    """

    mean_east_mps: float = 0.0
    mean_north_mps: float = 0.0
    gust_std_mps: float = 0.0
    gust_time_constant_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("mean_east_mps", "mean_north_mps", "gust_std_mps", "gust_time_constant_s"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ConfigError(f"wind.{name}: must be a finite number, got {value!r}")
        if self.gust_std_mps < 0.0:
            raise ConfigError(f"wind.gust_std_mps: must be >= 0, got {self.gust_std_mps!r}")
        if self.gust_time_constant_s <= 0.0:
            raise ConfigError(
                f"wind.gust_time_constant_s: must be > 0, got {self.gust_time_constant_s!r}"
            )


class GustProcess:
    """The scalar path's wind: mean plus a seeded Gauss-Markov gust, advanced every ``dt_s``."""

    def __init__(self, wind: WindModel, dt_s: float, seed: int) -> None:
        self._wind = wind
        self._rng = random.Random(seed)
        a = math.exp(-dt_s / wind.gust_time_constant_s)
        self._a = a
        self._sigma_step = wind.gust_std_mps * math.sqrt(1.0 - a * a)
        # Start in the stationary distribution, so statistics hold from t = 0.
        self._gx = self._rng.gauss(0.0, wind.gust_std_mps) if wind.gust_std_mps > 0 else 0.0
        self._gy = self._rng.gauss(0.0, wind.gust_std_mps) if wind.gust_std_mps > 0 else 0.0

    def advance(self) -> tuple[float, float, float]:
        """Move the gust on by one dt and return the air velocity (east, north, up) m/s."""
        if self._sigma_step > 0.0:
            self._gx = self._a * self._gx + self._sigma_step * self._rng.gauss(0.0, 1.0)
            self._gy = self._a * self._gy + self._sigma_step * self._rng.gauss(0.0, 1.0)
        return (self._wind.mean_east_mps + self._gx, self._wind.mean_north_mps + self._gy, 0.0)

    @property
    def air_velocity_enu_mps(self) -> tuple[float, float, float]:
        return (self._wind.mean_east_mps + self._gx, self._wind.mean_north_mps + self._gy, 0.0)


class VehicleStreams:
    """Random draws per vehicle, each vehicle from its own generator, ``block`` draws ahead.

    Vehicle ``i`` draws from ``numpy.random.default_rng(seeds[i])`` only, so its numbers do not
    depend on which other vehicles share the batch, on their order, or on the batch size (the
    campaign's chunk invariance). Each call of :meth:`draw` returns the next ``width`` numbers
    of every vehicle, shape (N, width); they are generated ``block`` calls at a time (one
    generator call per vehicle per block, not per draw: a per-draw call for 10 000 vehicles
    would cost more than the physics). ``kind``: ``"normal"`` (standard normal) or
    ``"uniform"`` ([0, 1)). The sequence of a vehicle is the same for any ``block``.
    """

    def __init__(self, seeds: Sequence[int | np.random.SeedSequence], width: int,
                 kind: str = "normal", block: int = 64) -> None:
        if kind not in ("normal", "uniform"):
            raise ConfigError(f"VehicleStreams kind: {kind!r} is not 'normal' or 'uniform'")
        if width < 1 or block < 1:
            raise ConfigError(f"VehicleStreams: width {width} and block {block} must be >= 1")
        self._gens = [np.random.default_rng(s) for s in seeds]
        self._width = int(width)
        self._block = int(block)
        self._normal = kind == "normal"
        self._buf = np.empty((len(self._gens), self._block, self._width))
        self._next = self._block  # empty: the first draw fills it

    @property
    def n(self) -> int:
        return len(self._gens)

    def draw(self) -> np.ndarray:
        """The next ``width`` numbers of every vehicle, (N, width) (a view, valid until the
        next call)."""
        if self._next == self._block:
            for g, row in zip(self._gens, self._buf, strict=True):
                # Row by row, each row width after width: the draws are one stream per vehicle
                # whatever the block.
                if self._normal:
                    g.standard_normal(out=row)
                else:
                    g.random(out=row)
            self._next = 0
        out = self._buf[:, self._next, :]
        self._next += 1
        return out

    def select(self, index: np.ndarray) -> None:
        """Keep only vehicles ``index`` (in that order): the others' streams are dropped."""
        idx = np.asarray(index, dtype=np.int64)
        self._gens = [self._gens[i] for i in idx]
        self._buf = np.ascontiguousarray(self._buf[idx])


class BatchGustProcess:
    """The batch path's wind: the same Gauss-Markov gusts for N vehicles (numpy generator).

    ``mean_enu_mps``: (N, 2) mean air velocity (east, north) per vehicle. ``gust_std_mps``: one
    standard deviation for all, or (N,) per vehicle (the world's ``gust_mps``); one
    ``gust_time_constant_s``. ``seed``: an int draws every vehicle's gusts from one generator
    (a vehicle's gusts then depend on its neighbours); a sequence of N seeds gives each vehicle
    its own stream (:class:`VehicleStreams`), so a scenario flies the same gusts in any batch.
    Not bit-identical to :class:`GustProcess` (another generator), the same statistics.
    """

    def __init__(self, mean_enu_mps: np.ndarray, gust_std_mps: float | np.ndarray,
                 gust_time_constant_s: float, dt_s: float,
                 seed: int | Sequence[int | np.random.SeedSequence]) -> None:
        mean = np.asarray(mean_enu_mps, dtype=np.float64)
        if mean.ndim != 2 or mean.shape[1] != 2 or not np.all(np.isfinite(mean)):
            raise ConfigError(f"mean_enu_mps: expected finite (N, 2), got shape {mean.shape}")
        n = mean.shape[0]
        std = np.broadcast_to(np.asarray(gust_std_mps, dtype=np.float64), (n,)).copy() if (
            np.ndim(gust_std_mps) == 0 or np.shape(gust_std_mps) == (n,)) else None
        if std is None:
            raise ConfigError(f"gust_std_mps: expected one value or ({n},), got shape "
                              f"{np.shape(gust_std_mps)}")
        for i, value in enumerate(std):
            try:
                WindModel(0.0, 0.0, float(value), gust_time_constant_s)  # the same checks
            except ConfigError as error:
                raise ConfigError(f"gust_std_mps[{i}]: {error}") from None
        self._mean_x = np.ascontiguousarray(mean[:, 0])
        self._mean_y = np.ascontiguousarray(mean[:, 1])
        a = math.exp(-dt_s / gust_time_constant_s)
        self._a = a
        self._sigma_step = std * math.sqrt(1.0 - a * a)
        self._zero = np.zeros(n)
        self._rng: np.random.Generator | None = None
        self._streams: VehicleStreams | None = None
        self._gusty = np.flatnonzero(std > 0.0)  # vehicles with gusts (own streams only)
        if isinstance(seed, int | np.integer):
            self._rng = np.random.default_rng(int(seed))
            self._gx = self._rng.normal(0.0, 1.0, n) * std
            self._gy = self._rng.normal(0.0, 1.0, n) * std
            self._any = bool(np.any(std > 0.0))
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ConfigError(f"seed: expected one seed per vehicle ({n}), got {len(seeds)}")
            self._streams = VehicleStreams([seeds[i] for i in self._gusty], 2, "normal", 256)
            self._std_g = std[self._gusty]
            self._sigma_g = self._sigma_step[self._gusty]
            self._gx = np.zeros(n)
            self._gy = np.zeros(n)
            self._any = self._gusty.size > 0
            if self._any:  # start in the stationary distribution: each stream's first draw
                first = self._streams.draw()
                self._gx[self._gusty] = first[:, 0] * self._std_g
                self._gy[self._gusty] = first[:, 1] * self._std_g
        self._air = (self._mean_x + self._gx, self._mean_y + self._gy, self._zero)

    @property
    def gusty(self) -> bool:
        """Whether any vehicle has gusts (else the air velocity never changes)."""
        return self._any

    def advance(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Move the gusts on by one dt; the air velocity (east, north, up), each (N,)."""
        if not self._any:
            return self._air
        if self._streams is not None:
            step = self._streams.draw()
            g = self._gusty
            self._gx[g] = self._a * self._gx[g] + self._sigma_g * step[:, 0]
            self._gy[g] = self._a * self._gy[g] + self._sigma_g * step[:, 1]
        elif self._rng is not None:
            n = self._gx.shape[0]
            self._gx = self._a * self._gx + self._sigma_step * self._rng.normal(0.0, 1.0, n)
            self._gy = self._a * self._gy + self._sigma_step * self._rng.normal(0.0, 1.0, n)
        self._air = (self._mean_x + self._gx, self._mean_y + self._gy, self._zero)
        return self._air

    def select(self, index: np.ndarray) -> None:
        """Keep only vehicles ``index`` (per-vehicle streams only: a shared generator's draws
        would shift for the vehicles kept)."""
        if self._streams is None:
            raise ConfigError("BatchGustProcess.select: needs per-vehicle seeds")
        idx = np.asarray(index, dtype=np.int64)
        keep = np.zeros(self._gx.shape[0], dtype=bool)
        keep[idx] = True
        gusty_keep = keep[self._gusty]
        new_pos = np.full(self._gx.shape[0], -1, dtype=np.int64)
        new_pos[idx] = np.arange(idx.size)
        self._streams.select(np.flatnonzero(gusty_keep))
        self._std_g = self._std_g[gusty_keep]
        self._sigma_g = self._sigma_g[gusty_keep]
        self._gusty = new_pos[self._gusty[gusty_keep]]
        self._mean_x, self._mean_y = self._mean_x[idx], self._mean_y[idx]
        self._gx, self._gy = self._gx[idx], self._gy[idx]
        self._sigma_step = self._sigma_step[idx]
        self._zero = self._zero[idx]
        self._any = self._gusty.size > 0
        self._air = (self._mean_x + self._gx, self._mean_y + self._gy, self._zero)
