"""N vehicles with physics and the inner cascade in numpy, for a batch simulator.

The same equations as :class:`sitl.vehicle.SimVehicle` (one ``Cascade`` and one RK4 step, built
with ``NUMPY_OPS``), stepped in the same order: a control update on every ``ratio``-th physics
step, then RK4, then the ground contact. Set-points are given per vehicle as a :class:`Target`
whose fields are (N,) arrays (:func:`batch_target` builds one from a list of set-points).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from geoavoid_mav.errors import ConfigError
from sitl.control.cascade import Cascade, Target, target_from_setpoint
from sitl.control.params import ControlParams, validate_control
from sitl.control.setpoints import Setpoint
from sitl.dynamics.batch import BatchDynamics, FloatArray
from sitl.dynamics.ops import NUMPY_OPS
from sitl.dynamics.params import AirframeParams
from sitl.dynamics.wind import BatchGustProcess


def batch_target(setpoints: Sequence[Setpoint], control: ControlParams) -> Target:
    """One :class:`Target` of (N,) arrays from N set-points (one per vehicle)."""
    scalar = [target_from_setpoint(sp, control) for sp in setpoints]
    return Target(**{
        name: np.array([getattr(t, name) for t in scalar], dtype=np.float64)
        for name in Target.__slots__
    })


class BatchVehicles:
    """N simulated quadcopters: physics at ``physics_rate_hz``, cascade at ``control_rate_hz``."""

    def __init__(
        self,
        airframe: AirframeParams,
        control: ControlParams,
        states: FloatArray,
        target: Target,
        physics_rate_hz: int = 1000,
        control_rate_hz: int = 500,
        gusts: BatchGustProcess | None = None,
    ) -> None:
        """``gusts`` (advanced every control step, like ``SimVehicle``'s) or, without it, a
        steady wind set with ``dynamics.set_wind``."""
        validate_control(control)
        self.dynamics = BatchDynamics(airframe, states, physics_rate_hz)
        if isinstance(control_rate_hz, bool) or not isinstance(control_rate_hz, int) or (
            control_rate_hz <= 0 or physics_rate_hz % control_rate_hz != 0
        ):
            raise ConfigError(
                f"control_rate_hz: {control_rate_hz!r} must be a positive integer dividing "
                f"physics_rate_hz {physics_rate_hz}"
            )
        self._ratio = physics_rate_hz // control_rate_hz
        self.physics_rate_hz = physics_rate_hz
        n = self.dynamics.n
        self.cascade = Cascade(airframe, control, 1.0 / control_rate_hz, NUMPY_OPS, np.zeros(n))
        self.target = target
        zero = np.zeros(n)
        self.w_cmd = (zero, zero, zero, zero)
        self.steps = 0
        self.gusts = gusts

    @property
    def t_s(self) -> float:
        return self.steps * self.dynamics.h_s

    @property
    def state(self) -> FloatArray:
        """The (N, 16) state (a copy); layout of ``sitl.dynamics.state``.

        psi (column 8) is the integrated heading, not wrapped to (-pi, pi] (wrap it with
        ``geoavoid_mav.frames.wrap_pi`` where a wrapped heading is needed).
        """
        return self.dynamics.state

    def advance(self, duration_s: float) -> None:
        """Run ``duration_s`` (whole physics steps) of physics and control for every vehicle."""
        exact = float(duration_s) * self.physics_rate_hz
        n = round(exact) if np.isfinite(exact) else -1
        if n < 0 or abs(exact - n) > 1e-6:
            raise ConfigError(f"advance duration_s: {duration_s!r} s is not whole physics steps")
        dyn = self.dynamics
        for _ in range(n):
            if self.steps % self._ratio == 0:
                if self.gusts is not None:
                    dyn.wind = self.gusts.advance()
                self.w_cmd = self.cascade.update(dyn.s, self.target)
            dyn.step(self.w_cmd)
            self.steps += 1
