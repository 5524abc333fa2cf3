"""The batch path: N vehicles' Eq. (1)-(2) physics in numpy, the same equations as the scalar path.

The state is held as 16 contiguous arrays of shape (N,) (one per component of the layout in
``sitl.dynamics.state``), which is what ``sitl.dynamics.model`` evaluates with ``NUMPY_OPS``;
:attr:`BatchDynamics.state` shows it as an (N, 16) array.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.util.ops import NUMPY_OPS
from geoavoid_mav.util.rates import positive_rate_hz
from sitl.dynamics.model import Motors, State, make_ground_contact, make_rk4_step
from sitl.dynamics.params import AirframeParams, validate_airframe
from sitl.dynamics.state import STATE_SIZE

FloatArray = NDArray[np.float64]


def columns(array: FloatArray, width: int, what: str) -> tuple[FloatArray, ...]:
    """An (N, width) array -> ``width`` contiguous (N,) columns; ConfigError on a bad shape."""
    a = np.asarray(array, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != width:
        raise ConfigError(f"{what}: expected shape (N, {width}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        row = int(np.argwhere(~np.isfinite(a))[0][0])
        raise ConfigError(f"{what}[{row}]: must be finite, got {a[row].tolist()}")
    return tuple(np.ascontiguousarray(a[:, i]) for i in range(width))


class BatchDynamics:
    """N vehicles stepped together: RK4 of Eq. (1)-(2) at ``physics_rate_hz``, ground z = 0."""

    def __init__(self, airframe: AirframeParams, states: FloatArray, physics_rate_hz: int = 1000
                 ) -> None:
        validate_airframe(airframe)
        self.airframe = airframe
        self.h_s = 1.0 / positive_rate_hz("physics_rate_hz", physics_rate_hz)
        self._rk4 = make_rk4_step(airframe, NUMPY_OPS, self.h_s)
        self._ground = make_ground_contact(NUMPY_OPS)
        self.s: State = columns(states, STATE_SIZE, "states")
        self.n = self.s[0].shape[0]
        zero = np.zeros(self.n)
        self.wind: tuple[FloatArray, FloatArray, FloatArray] = (zero, zero.copy(), zero.copy())

    @property
    def state(self) -> FloatArray:
        """The (N, 16) state (a copy)."""
        return np.stack(self.s, axis=1)

    def set_wind(self, air_velocity_enu_mps: FloatArray) -> None:
        """Air velocity per vehicle, (N, 3), frame E, m/s (held until changed)."""
        self.wind = columns(air_velocity_enu_mps, 3, "air_velocity_enu_mps")  # type: ignore[assignment]

    def step(self, w_cmd: Motors) -> None:
        """One physics step with motor commands (4 arrays of shape (N,), rad/s) held over it."""
        self.s = self._ground(self._rk4(self.s, w_cmd, self.wind), self.s)
