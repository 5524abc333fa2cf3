"""The simulated quadcopter the SITL autopilot drives: physics + inner loops on one clock.

    vehicle = SimVehicle(load_vehicle_params(path), start_xy_m=(0.0, 0.0), start_psi_rad=0.6)
    vehicle.command(PositionHold(0.0, 0.0, 5.0, 0.6, max_climb_mps=1.0))   # take off
    vehicle.advance(0.02)                                   # an integer number of physics steps
    vehicle.state.z_m, vehicle.t_s, vehicle.accel_enu_mps2

Frame E throughout (the paper's: x east, y north, z up, psi CCW from east; see
``sitl.dynamics.state``). ``t_s`` is the simulation clock, the only clock here: it counts
physics steps, so it never drifts. The physics (``sitl.dynamics``, RK4 at ``physics_rate_hz``)
and the cascade (``sitl.control``, at ``control_rate_hz``, an integer divisor) run on plain
Python floats: the batch path over N vehicles is ``sitl.dynamics.batch``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Protocol

import msgspec

from geoavoid_mav.errors import ConfigError, FlightError
from geoavoid_mav.files.yaml_struct import load_yaml_struct
from geoavoid_mav.resources import config_file
from geoavoid_mav.util.ops import SCALAR_OPS
from geoavoid_mav.util.rates import positive_rate_hz, steps_per
from sitl.control.cascade import Cascade, target_from_setpoint
from sitl.control.params import ControlParams, control_problems
from sitl.control.setpoints import (
    AttitudeHold,
    Idle,
    Land,
    PositionHold,
    Setpoint,
    Trajectory,
    VelocityYawRate,
)
from sitl.dynamics.model import make_derivative, make_ground_contact, make_rk4_step
from sitl.dynamics.params import AirframeParams, FieldProblem, airframe_problems
from sitl.dynamics.state import VehicleState, hover_state, resting_state
from sitl.dynamics.wind import GustProcess, WindModel

__all__ = [
    "DEFAULT_VEHICLE_FILE",
    "AttitudeHold",
    "Idle",
    "Land",
    "PositionHold",
    "SetpointConsumer",
    "SimVehicle",
    "VehicleParams",
    "VehicleState",
    "VelocityYawRate",
    "WindModel",
    "land_setpoint",
    "load_vehicle_params",
    "takeoff_setpoint",
]

DEFAULT_VEHICLE_FILE = config_file("vehicles/quad_table1.yaml")  # checkout or installed wheel


class VehicleParams(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A vehicle file: the airframe (Table 1 and the rest) and the inner-loop gains."""

    name: str = "quad_table1"
    airframe: AirframeParams = msgspec.field(default_factory=AirframeParams)
    control: ControlParams = msgspec.field(default_factory=ControlParams)

    def field_problems(self) -> list[FieldProblem]:
        """Range checks beyond the types (the YAML loader's ``SelfChecking``)."""
        return [(("airframe", *path), msg) for path, msg in airframe_problems(self.airframe)] + [
            (("control", *path), msg) for path, msg in control_problems(self.control)
        ]


def validate_vehicle_params(params: VehicleParams) -> VehicleParams:
    """Raise ConfigError naming each out-of-range field (``airframe.mass_kg: ...``)."""
    problems = params.field_problems()
    if problems:
        lines = tuple(f"{'.'.join(str(p) for p in path)}: {msg}" for path, msg in problems)
        raise ConfigError(
            lines[0] if len(lines) == 1 else f"vehicle {params.name!r}: {len(lines)} problems",
            lines,
        )
    return params


def load_vehicle_params(path: str | Path) -> VehicleParams:
    """Read and check a vehicle YAML file (``configs/vehicles/quad_table1.yaml`` is the model).

    Every problem is reported at once as ``<file>:<line>: <field path>: <message>``. Fields
    left out take the Table 1 / tuned defaults of ``AirframeParams`` and ``ControlParams``.
    """
    return load_yaml_struct(path, VehicleParams, what="vehicle file")


class SetpointConsumer(Protocol):
    """What the autopilot emulation needs of a vehicle: take set-points, run, report."""

    @property
    def t_s(self) -> float: ...

    @property
    def state(self) -> VehicleState: ...

    @property
    def on_ground(self) -> bool: ...

    def command(self, setpoint: Setpoint) -> None: ...

    def advance(self, duration_s: float) -> None: ...


def takeoff_setpoint(state: VehicleState, altitude_m: float, climb_rate_mps: float = 1.0
                     ) -> PositionHold:
    """Climb straight up over the current point to ``altitude_m`` at ``climb_rate_mps``."""
    return PositionHold(state.x_m, state.y_m, altitude_m, state.psi_rad,
                        max_climb_mps=climb_rate_mps)


def land_setpoint(state: VehicleState, descent_rate_mps: float = 0.7) -> Land:
    """Descend straight down over the current point at ``descent_rate_mps``."""
    return Land(state.x_m, state.y_m, state.psi_rad, descent_rate_mps)


class SimVehicle:
    """One simulated quadcopter: Eq. (1)-(2) physics and the inner cascade, scalar path.

    ``start_xy_m``, ``start_psi_rad``: spawn point and heading in frame E. It starts on the
    ground, disarmed (:class:`Idle`), unless ``start_z_m`` > 0: then it starts hovering there
    under a :class:`PositionHold`. ``physics_rate_hz`` must be an integer multiple of
    ``control_rate_hz``. ``wind``: steady wind and gusts (None: still air); ``seed`` seeds the
    gusts.
    """

    def __init__(
        self,
        params: VehicleParams,
        start_xy_m: tuple[float, float],
        start_psi_rad: float,
        physics_rate_hz: int = 1000,
        control_rate_hz: int = 500,
        wind: WindModel | None = None,
        seed: int = 0,
        start_z_m: float = 0.0,
    ) -> None:
        validate_vehicle_params(params)
        ratio = steps_per("physics_rate_hz", positive_rate_hz("physics_rate_hz", physics_rate_hz),
                          "control_rate_hz", positive_rate_hz("control_rate_hz", control_rate_hz))
        if len(start_xy_m) != 2:
            raise ConfigError(f"start_xy_m: expected (x, y) in metres, got {start_xy_m!r}")
        x0, y0 = (float(v) for v in start_xy_m)
        for name, value in (("start_xy_m[0]", x0), ("start_xy_m[1]", y0),
                            ("start_psi_rad", start_psi_rad), ("start_z_m", start_z_m)):
            if not math.isfinite(value):
                raise ConfigError(f"{name}: must be finite, got {value!r}")
        if start_z_m < 0.0:
            raise ConfigError(f"start_z_m: must be >= 0 (the ground is z = 0), got {start_z_m}")
        self.params = params
        self.physics_rate_hz = physics_rate_hz
        self.control_rate_hz = control_rate_hz
        self._ratio = ratio
        self._h_s = 1.0 / physics_rate_hz
        a, c = params.airframe, params.control
        self._rk4 = make_rk4_step(a, SCALAR_OPS, self._h_s)
        self._derivative = make_derivative(a, SCALAR_OPS)
        self._ground = make_ground_contact(SCALAR_OPS)
        self._cascade = Cascade(a, c, 1.0 / control_rate_hz, SCALAR_OPS)
        self._gusts = GustProcess(wind or WindModel(), 1.0 / control_rate_hz, seed)
        self._wind = self._gusts.air_velocity_enu_mps
        psi0 = float(start_psi_rad)
        if start_z_m > 0.0:
            self._s = hover_state(x0, y0, float(start_z_m), psi0, a.hover_motor_rad_s)
            setpoint: Setpoint = PositionHold(x0, y0, float(start_z_m), psi0)
            self._w_cmd = (a.hover_motor_rad_s,) * 4
        else:
            self._s = resting_state(x0, y0, psi0)
            setpoint = Idle()
            self._w_cmd = (0.0, 0.0, 0.0, 0.0)
        self._setpoint = setpoint
        self._target = target_from_setpoint(setpoint, c)
        self._steps = 0
        self._state_cache: VehicleState | None = None

    # --- inputs ---------------------------------------------------------------------------

    def command(self, setpoint: Setpoint) -> None:
        """Hand the inner loops a new set-point, in force from the next control step."""
        kinds = VelocityYawRate | PositionHold | Trajectory | Land | AttitudeHold | Idle
        if not isinstance(setpoint, kinds):
            raise ConfigError(f"command: not a set-point: {setpoint!r}")
        if isinstance(self._setpoint, Idle) and not isinstance(setpoint, Idle):
            self._cascade.reset()  # arming starts the integrators from zero
        self._setpoint = setpoint
        self._target = target_from_setpoint(setpoint, self.params.control)

    def advance(self, duration_s: float) -> None:
        """Run physics and control for ``duration_s``, which must be whole physics steps."""
        exact = float(duration_s) * self.physics_rate_hz
        n = round(exact) if math.isfinite(exact) else -1
        if n < 0 or abs(exact - n) > 1e-6:
            raise ConfigError(
                f"advance duration_s: {duration_s!r} s is not a whole number of "
                f"{self._h_s * 1e3:g} ms physics steps"
            )
        s = self._s
        w_cmd = self._w_cmd
        wind = self._wind
        steps = self._steps
        ratio = self._ratio
        rk4 = self._rk4
        ground = self._ground
        cascade = self._cascade
        target = self._target
        gusts = self._gusts
        for _ in range(n):
            if steps % ratio == 0:
                wind = gusts.advance()
                w_cmd = cascade.update(s, target)
            new = rk4(s, w_cmd, wind)
            s = ground(new, s) if new[2] <= 0.0 else new
            steps += 1
        if not all(map(math.isfinite, s)):
            raise FlightError(
                f"SimVehicle: the state became non-finite at t = {steps * self._h_s} s"
            )
        self._s = s
        self._w_cmd = w_cmd
        self._wind = wind
        self._steps = steps
        self._state_cache = None

    # --- outputs --------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        """Simulation time, s (physics steps times the step)."""
        return self._steps * self._h_s

    @property
    def state(self) -> VehicleState:
        """Truth state now (frozen; frame E)."""
        if self._state_cache is None:
            self._state_cache = VehicleState.from_tuple(self._s)
        return self._state_cache

    @property
    def setpoint(self) -> Setpoint:
        return self._setpoint

    @property
    def on_ground(self) -> bool:
        """Resting on the ground z = 0 (not climbing)."""
        return self._s[2] <= 1e-6 and self._s[5] <= 1e-6

    @property
    def motor_command_rad_s(self) -> tuple[float, float, float, float]:
        """The last motor speed command W_cmd,1..4 of the cascade (rad/s)."""
        return self._w_cmd  # type: ignore[return-value]

    @property
    def air_velocity_enu_mps(self) -> tuple[float, float, float]:
        """The wind (mean plus gust) the vehicle feels now, frame E, m/s."""
        return self._wind

    @property
    def accel_enu_mps2(self) -> tuple[float, float, float]:
        """Acceleration of the vehicle now, frame E, m/s^2 (zero while resting on the ground)."""
        if self.on_ground:
            return (0.0, 0.0, 0.0)
        d = self._derivative(self._s, self._w_cmd, self._wind)
        return (d[3], d[4], d[5])

    @property
    def specific_force_body_mps2(self) -> tuple[float, float, float]:
        """What an accelerometer reads: (a - g_vec) in body FLU axes, m/s^2 (+g up in hover)."""
        ax, ay, az = self.accel_enu_mps2
        az += self.params.airframe.g_mps2
        phi, theta, psi = self._s[6], self._s[7], self._s[8]
        sphi, cphi = math.sin(phi), math.cos(phi)
        sth, cth = math.sin(theta), math.cos(theta)
        spsi, cpsi = math.sin(psi), math.cos(psi)
        # Columns of R = Rz(psi) Ry(theta) Rx(phi), the body axes in frame E.
        bx = (cpsi * cth, spsi * cth, -sth)
        by = (cpsi * sth * sphi - spsi * cphi, spsi * sth * sphi + cpsi * cphi, cth * sphi)
        bz = (cpsi * sth * cphi + spsi * sphi, spsi * sth * cphi - cpsi * sphi, cth * cphi)
        return (
            bx[0] * ax + bx[1] * ay + bx[2] * az,
            by[0] * ax + by[1] * ay + by[2] * az,
            bz[0] * ax + bz[1] * ay + bz[2] * az,
        )
