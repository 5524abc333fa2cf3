"""N vehicles with physics and the inner cascade in numpy, for a batch simulator.

The same equations as :class:`sitl.vehicle.SimVehicle` (one ``Cascade`` and one RK4 step, built
with ``NUMPY_OPS``), stepped in the same order: a control update on every ``ratio``-th physics
step, then RK4, then the ground contact. Set-points are given per vehicle as a :class:`Target`
whose fields are (N,) arrays (:func:`batch_target` builds one from a list of set-points).

The physics runs by default as :class:`FusedRk4Dynamics`: the same Eq. (1)-(2) derivative and
classical RK4 step as ``sitl.dynamics.model`` (tests/test_batch_physics.py holds it to that
step to 1e-12), on one (16, N) array with whole-array stage updates, and the Euler angles'
sines and cosines evaluated once per step (at the stage states by the angle-addition formulas
with a series for the stage increment, exact to rounding for the increments of a 1 ms step):
numpy's sin and cos cost 8 ns per element against under 1 ns for a multiply, so 24 of them per
step were half the batch physics.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.util.ops import NUMPY_OPS
from geoavoid_mav.util.rates import positive_rate_hz, steps_per
from sitl.control.cascade import Cascade, Target, target_from_setpoint
from sitl.control.params import ControlParams, validate_control
from sitl.control.setpoints import Setpoint
from sitl.dynamics.batch import BatchDynamics, FloatArray, columns
from sitl.dynamics.model import Motors, make_ground_contact
from sitl.dynamics.params import AirframeParams, validate_airframe
from sitl.dynamics.state import STATE_SIZE
from sitl.dynamics.wind import BatchGustProcess

# The cascade's numpy backend with the clip ufunc called directly: ``np.clip`` is that same
# ufunc behind two Python wrappers (argument dispatch, the method lookup), 11 us a call against
# 4 us at N = 250 on this loaded machine, and the cascade clips 24 times a control step. Same
# ufunc, same bits.
try:
    from numpy._core.umath import clip as _clip_ufunc  # numpy >= 2
except ImportError:  # numpy 1.26 (pyproject's floor)
    from numpy.core.umath import clip as _clip_ufunc
BATCH_OPS = dataclasses.replace(NUMPY_OPS, name="numpy-batch", clip=_clip_ufunc)


def batch_target(setpoints: Sequence[Setpoint], control: ControlParams) -> Target:
    """One :class:`Target` of (N,) arrays from N set-points (one per vehicle)."""
    scalar = [target_from_setpoint(sp, control) for sp in setpoints]
    return Target(**{
        name: np.array([getattr(t, name) for t in scalar], dtype=np.float64)
        for name in Target.__slots__
    })


class FusedRk4Dynamics:
    """N vehicles' RK4 of Eq. (1)-(2) on one (16, N) array (the module docstring).

    The interface of :class:`sitl.dynamics.batch.BatchDynamics`: ``s`` (the state, here a
    (16, N) array whose rows are the components of ``sitl.dynamics.state``, frame E), ``wind``
    (air velocity, 3 arrays (N,), ENU m/s), ``step(w_cmd)``, ``state`` ((N, 16) copy), ``n``,
    ``h_s``. The derivative is Eq. (1) with the rotor forces of Eq. (2), the first-order motor
    lag and the linear drag on the airspeed, as :func:`sitl.dynamics.model.make_derivative`.
    """

    def __init__(self, airframe: AirframeParams, states: FloatArray, physics_rate_hz: int = 1000
                 ) -> None:
        validate_airframe(airframe)
        self.airframe = airframe
        self.h_s = 1.0 / positive_rate_hz("physics_rate_hz", physics_rate_hz)
        self.s: FloatArray = np.ascontiguousarray(np.stack(columns(states, STATE_SIZE,
                                                                   "states")))
        self.n = self.s.shape[1]
        zero = np.zeros(self.n)
        self.wind: tuple[FloatArray, FloatArray, FloatArray] = (zero, zero.copy(), zero.copy())
        a = airframe
        self._b_m = a.thrust_coeff_n_s2 / a.mass_kg
        self._lb = a.arm_length_m * a.thrust_coeff_n_s2
        self._d = a.torque_coeff_n_m_s2
        self._g = a.g_mps2
        self._cxy = a.drag_xy_n_s_m / a.mass_kg
        self._cz = a.drag_z_n_s_m / a.mass_kg
        self._a_phi = (a.iyy_kg_m2 - a.izz_kg_m2) / a.ixx_kg_m2
        self._a_theta = (a.izz_kg_m2 - a.ixx_kg_m2) / a.iyy_kg_m2
        self._a_psi = (a.ixx_kg_m2 - a.iyy_kg_m2) / a.izz_kg_m2
        self._inv_ixx = 1.0 / a.ixx_kg_m2
        self._inv_iyy = 1.0 / a.iyy_kg_m2
        self._inv_izz = 1.0 / a.izz_kg_m2
        self._inv_tau = 1.0 / a.motor_time_constant_s
        self._ground = make_ground_contact(NUMPY_OPS)
        shape = self.s.shape
        self._k = [np.empty(shape) for _ in range(4)]
        self._y = np.empty(shape)
        self._w2 = np.empty((4, self.n))
        self._sin = np.empty((3, self.n))
        self._cos = np.empty((3, self.n))
        self._ss = np.empty((3, self.n))
        self._cs = np.empty((3, self.n))
        self._d2 = np.empty((3, self.n))
        self._sd = np.empty((3, self.n))
        self._cd = np.empty((3, self.n))
        self._tmp = np.empty((3, self.n))

    @property
    def state(self) -> FloatArray:
        """The (N, 16) state (a copy)."""
        return self.s.T.copy()

    def set_wind(self, air_velocity_enu_mps: FloatArray) -> None:
        """Air velocity per vehicle, (N, 3), frame E, m/s (held until changed)."""
        self.wind = columns(air_velocity_enu_mps, 3, "air_velocity_enu_mps")  # type: ignore[assignment]

    def select(self, index: NDArray[np.int64]) -> None:
        """Keep only vehicles ``index`` (columns), in that order."""
        self.s = np.ascontiguousarray(self.s[:, index])
        self.wind = tuple(w[index] for w in self.wind)  # type: ignore[assignment]
        self.n = self.s.shape[1]
        shape = self.s.shape
        self._k = [np.empty(shape) for _ in range(4)]
        self._y = np.empty(shape)
        for name in ("_w2", "_sin", "_cos", "_ss", "_cs", "_d2", "_sd", "_cd", "_tmp"):
            setattr(self, name, np.empty((getattr(self, name).shape[0], self.n)))

    def _derivative(self, y: FloatArray, sin: FloatArray, cos: FloatArray, w_cmd: FloatArray,
                    out: FloatArray) -> None:
        """d/dt of state ``y`` (16, N) into ``out``; sin, cos of (phi, theta, psi) given."""
        wind = self.wind
        w2 = np.multiply(y[12:16], y[12:16], out=self._w2)
        f = self._b_m * (w2[0] + w2[1] + w2[2] + w2[3])  # U1 / m
        sphi, sth, spsi = sin
        cphi, cth, cpsi = cos
        cphi_sth = cphi * sth
        out[0:3] = y[3:6]
        out[3] = f * (cphi_sth * cpsi + sphi * spsi) - self._cxy * (y[3] - wind[0])
        out[4] = f * (cphi_sth * spsi - sphi * cpsi) - self._cxy * (y[4] - wind[1])
        out[5] = f * cphi * cth - self._g - self._cz * (y[5] - wind[2])
        out[6:9] = y[9:12]
        p, q, r = y[9], y[10], y[11]
        out[9] = self._a_phi * q * r + (self._lb * self._inv_ixx) * (w2[3] - w2[1])
        out[10] = self._a_theta * p * r + (self._lb * self._inv_iyy) * (w2[2] - w2[0])
        out[11] = self._a_psi * q * p + (self._d * self._inv_izz) * (
            w2[0] - w2[1] + w2[2] - w2[3])
        np.subtract(w_cmd, y[12:16], out=out[12:16])
        out[12:16] *= self._inv_tau

    def _stage_trig(self, delta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """sin and cos of the base angles + ``delta`` (3, N), by angle addition; |delta| is a
        fraction of a step's rotation, so the series to delta^5 / delta^6 is exact to
        rounding (about 1e-3 rad at 6 rad/s: the next term is below 1e-18)."""
        # In place on preallocated (3, N) buffers: a fresh temporary of that size is a new
        # memory mapping per operation, several times the arithmetic.
        d2, sd, cd, tmp = self._d2, self._sd, self._cd, self._tmp
        np.multiply(delta, delta, out=d2)
        np.multiply(d2, 1.0 / 120.0, out=sd)
        sd -= 1.0 / 6.0
        sd *= d2
        sd += 1.0
        sd *= delta  # delta (1 - delta^2 / 6 + delta^4 / 120)
        np.multiply(d2, -1.0 / 720.0, out=cd)
        cd += 1.0 / 24.0
        cd *= d2
        cd -= 0.5
        cd *= d2
        cd += 1.0  # 1 - delta^2 / 2 + delta^4 / 24 - delta^6 / 720
        np.multiply(self._sin, cd, out=self._ss)
        np.multiply(self._cos, sd, out=tmp)
        self._ss += tmp
        np.multiply(self._cos, cd, out=self._cs)
        np.multiply(self._sin, sd, out=tmp)
        self._cs -= tmp
        return self._ss, self._cs

    def step(self, w_cmd: Motors | FloatArray) -> None:
        """One RK4 step with motor commands (4 arrays of shape (N,), rad/s) held over it."""
        s = self.s
        wc = w_cmd if isinstance(w_cmd, np.ndarray) else np.array(w_cmd)
        h = self.h_s
        half = 0.5 * h
        k1, k2, k3, k4 = self._k
        y = self._y
        np.sin(s[6:9], out=self._sin)
        np.cos(s[6:9], out=self._cos)
        self._derivative(s, self._sin, self._cos, wc, k1)
        np.multiply(k1, half, out=y)
        sin, cos = self._stage_trig(y[6:9])
        y += s
        self._derivative(y, sin, cos, wc, k2)
        np.multiply(k2, half, out=y)
        sin, cos = self._stage_trig(y[6:9])
        y += s
        self._derivative(y, sin, cos, wc, k3)
        np.multiply(k3, h, out=y)
        sin, cos = self._stage_trig(y[6:9])
        y += s
        self._derivative(y, sin, cos, wc, k4)
        k2 += k3
        k2 *= 2.0
        k2 += k1
        k2 += k4
        k2 *= h / 6.0
        if np.any(s[2] + k2[2] <= 0.0):  # the ground (rare in a batch: take the shared rule)
            prev = s.copy()
            s += k2
            s[:] = np.stack(self._ground(tuple(s), tuple(prev)))
        else:
            s += k2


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
        fused: bool = True,
    ) -> None:
        """``gusts`` (advanced every control step, like ``SimVehicle``'s) or, without it, a
        steady wind set with ``dynamics.set_wind``. ``fused``: the physics as
        :class:`FusedRk4Dynamics` (else the shared model's :class:`BatchDynamics`)."""
        validate_control(control)
        self.dynamics: BatchDynamics | FusedRk4Dynamics = (
            FusedRk4Dynamics(airframe, states, physics_rate_hz) if fused
            else BatchDynamics(airframe, states, physics_rate_hz))
        self._ratio = steps_per("physics_rate_hz", physics_rate_hz, "control_rate_hz",
                                positive_rate_hz("control_rate_hz", control_rate_hz))
        self.physics_rate_hz = physics_rate_hz
        n = self.dynamics.n
        self.cascade = Cascade(airframe, control, 1.0 / control_rate_hz, BATCH_OPS, np.zeros(n))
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

    def select(self, index: NDArray[np.int64]) -> None:
        """Keep only vehicles ``index`` (in that order): physics, cascade state, target, motor
        commands and gusts (per-vehicle gust streams). Needs the fused physics."""
        if not isinstance(self.dynamics, FusedRk4Dynamics):
            raise ConfigError("BatchVehicles.select: needs the fused physics")
        idx = np.asarray(index, dtype=np.int64)
        self.dynamics.select(idx)
        c = self.cascade
        for pid in (c.vx, c.vy, c.vz, c.p, c.q, c.r):
            for name in ("integral", "_prev", "_d_filtered", "_primed"):
                value = getattr(pid, name)
                if isinstance(value, np.ndarray):
                    setattr(pid, name, value[idx])
        for name in Target.__slots__:
            value = getattr(self.target, name)
            if isinstance(value, np.ndarray):
                setattr(self.target, name, value[idx])
        self.w_cmd = tuple(w[idx] for w in self.w_cmd)  # type: ignore[assignment]
        if self.gusts is not None:
            self.gusts.select(idx)

    def advance(self, duration_s: float) -> None:
        """Run ``duration_s`` (whole physics steps) of physics and control for every vehicle."""
        exact = float(duration_s) * self.physics_rate_hz
        n = round(exact) if np.isfinite(exact) else -1
        if n < 0 or abs(exact - n) > 1e-6:
            raise ConfigError(f"advance duration_s: {duration_s!r} s is not whole physics steps")
        dyn = self.dynamics
        fused = isinstance(dyn, FusedRk4Dynamics)
        w_cmd = np.array(self.w_cmd) if fused else self.w_cmd
        for _ in range(n):
            if self.steps % self._ratio == 0:
                if self.gusts is not None:
                    dyn.wind = self.gusts.advance()
                # The fused state is updated in place: the cascade gets a copy (its PIDs keep
                # the measurements they were given).
                self.w_cmd = self.cascade.update(dyn.s.copy() if fused else dyn.s, self.target)
                w_cmd = np.array(self.w_cmd) if fused else self.w_cmd
            dyn.step(w_cmd)
            self.steps += 1
