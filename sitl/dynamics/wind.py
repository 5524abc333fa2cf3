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


class BatchGustProcess:
    """The batch path's wind: the same Gauss-Markov gusts for N vehicles (numpy generator).

    ``mean_enu_mps``: (N, 2) mean air velocity (east, north) per vehicle; one ``gust_std_mps``
    and ``gust_time_constant_s`` for all. Not bit-identical to :class:`GustProcess` (another
    generator), the same statistics.
    """

    def __init__(self, mean_enu_mps: np.ndarray, gust_std_mps: float,
                 gust_time_constant_s: float, dt_s: float, seed: int) -> None:
        WindModel(0.0, 0.0, gust_std_mps, gust_time_constant_s)  # the same checks
        mean = np.asarray(mean_enu_mps, dtype=np.float64)
        if mean.ndim != 2 or mean.shape[1] != 2 or not np.all(np.isfinite(mean)):
            raise ConfigError(f"mean_enu_mps: expected finite (N, 2), got shape {mean.shape}")
        self._mean_x = np.ascontiguousarray(mean[:, 0])
        self._mean_y = np.ascontiguousarray(mean[:, 1])
        self._rng = np.random.default_rng(seed)
        a = math.exp(-dt_s / gust_time_constant_s)
        self._a = a
        self._sigma_step = gust_std_mps * math.sqrt(1.0 - a * a)
        n = mean.shape[0]
        self._gx = self._rng.normal(0.0, 1.0, n) * gust_std_mps
        self._gy = self._rng.normal(0.0, 1.0, n) * gust_std_mps
        self._zero = np.zeros(n)

    def advance(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Move the gusts on by one dt; the air velocity (east, north, up), each (N,)."""
        if self._sigma_step > 0.0:
            n = self._gx.shape[0]
            self._gx = self._a * self._gx + self._sigma_step * self._rng.normal(0.0, 1.0, n)
            self._gy = self._a * self._gy + self._sigma_step * self._rng.normal(0.0, 1.0, n)
        return (self._mean_x + self._gx, self._mean_y + self._gy, self._zero)
