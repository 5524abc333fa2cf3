"""The kinematic flight: the unicycle of Eq. (5) closed with the guidance core.

In TRACK and AVOID the vehicle moves along its heading at v_m and turns at omega (Eq. 5),
integrated with the exact constant-(v, omega) step over dt (the chord v dt sinc(omega dt / 2)
along the mean heading), so the only discretisation is the controller's zero-order hold. In
ESCAPE and APPROACH the commanded ENU velocity vector is integrated directly and the heading
by omega. Controller and integrator share one fixed step (1 ms by default) and one clock, the
simulated time t_s, which is also world time (tracking starts at t = 0). Obstacles are sensed
perfectly within D_detect (the guidance core applies the D_detect cut), from the same world
geometry the SITL's range sensor ray-casts (``sitl.world``): a cylinder where its motion
(constant velocity, patrol, route: ``sitl.world.motion``) has it at t; a wall or a box, which
the guidance does not yet take as a shape, as the circle on its point nearest the vehicle, of
radius half the wall's thickness (0 for a box; ``sitl.world.shapes``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.frames import TWO_PI, wrap_pi
from geoavoid_mav.guidance import (
    GuidanceParams,
    GuidanceState,
    Mode,
    Obstacles,
    Reference,
    VehicleState,
    guidance_step,
)
from geoavoid_mav.sim.record import SERIES_NAMES, EpisodeTracker, FlightRecord, StopCause
from geoavoid_mav.sim.summary import ObstacleLike
from sitl.world import Cylinder, world_items
from sitl.world.shapes import Shape

DEFAULT_DT_S = 1e-3
_AVOID = int(Mode.AVOID)
_ARRIVED = int(Mode.ARRIVED)
_BLOCKED = int(Mode.BLOCKED)


@dataclass(frozen=True)
class WorldObstacle:
    """A vertical cylinder of the world: ENU centre (x, y) [m] at t = 0, radius R_ob [m],
    constant ENU velocity (vx, vy) [m/s]. Same fields as the world loader's obstacles."""

    id: str
    x: float
    y: float
    radius_m: float
    vx: float = 0.0
    vy: float = 0.0


@dataclass(frozen=True)
class KinematicScenario:
    """Everything one kinematic flight needs (paper frame, ENU metres, radians).

    reference: the path (length_m, sample). start_xy_m, start_psi_rad: the vehicle at t = 0.
    target_xy_m: T. obstacles: the world's cylinders, walls and boxes, in summary order.
    """

    name: str
    reference: Reference
    start_xy_m: tuple[float, float]
    start_psi_rad: float
    target_xy_m: tuple[float, float]
    obstacles: tuple[ObstacleLike, ...]
    params: GuidanceParams


def default_time_limit_s(scenario: KinematicScenario) -> float:
    """The flight's time limit: twice the reference's run time at v_r, plus 30 s."""
    return 2.0 * scenario.reference.length_m / scenario.params.v_ref_mps + 30.0


def unicycle_step(
    x_m: NDArray[np.float64],
    y_m: NDArray[np.float64],
    psi_rad: NDArray[np.float64],
    v_mps: NDArray[np.float64],
    omega_rad_s: NDArray[np.float64],
    dt_s: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Eq. (5) over dt at constant (v, omega), exactly: chord v dt sinc(omega dt / 2) along the
    mean heading."""
    dpsi = omega_rad_s * dt_s
    chord = v_mps * dt_s * np.sinc(dpsi / TWO_PI)
    mid = psi_rad + 0.5 * dpsi
    return x_m + chord * np.cos(mid), y_m + chord * np.sin(mid), wrap_pi(psi_rad + dpsi)


class _WorldView:
    """The world's obstacles at time t as the guidance's circle arrays (module docstring).

    Constant-velocity cylinders are one array operation per step; patrols, routes and shapes
    are evaluated one by one (a world has a handful)."""

    def __init__(self, obstacles: Sequence[ObstacleLike]) -> None:
        items = world_items(obstacles)
        m = len(items)
        self.xy0 = np.zeros((m, 2))
        self.vel = np.zeros((m, 2))
        self.radius = np.array([item.radius_m for item in items], dtype=np.float64)
        self._paths: list[tuple[int, Cylinder]] = []
        self._shapes: list[tuple[int, Shape]] = []
        for i, item in enumerate(items):
            if isinstance(item, Cylinder):
                motion = item.path
                if motion.waypoints:
                    self._paths.append((i, item))
                else:
                    self.xy0[i] = (motion.x0_m, motion.y0_m)
                    self.vel[i] = (motion.vx_mps, motion.vy_mps)
            else:
                self._shapes.append((i, item))

    def at(self, t_s: float, x_m: NDArray[np.float64],
           y_m: NDArray[np.float64]) -> NDArray[np.float64]:
        """Centres (M, 2) ENU at world time t_s, seen from the vehicle at (x_m[0], y_m[0])."""
        xy = self.xy0 + self.vel * t_s
        if self._paths or self._shapes:
            for i, cylinder in self._paths:
                xy[i] = cylinder.position_at(t_s)
            for i, shape in self._shapes:
                nx, ny = shape.nearest_point(float(x_m[0]), float(y_m[0]))
                xy[i] = (float(nx), float(ny))
        return xy


def fly_kinematic(
    scenario: KinematicScenario,
    *,
    dt_s: float = DEFAULT_DT_S,
    t_max_s: float | None = None,
) -> FlightRecord:
    """Fly one vehicle from S until it stops (ARRIVED / BLOCKED) or t_max_s runs out.

    Returns the truth record sampled every dt_s (the state at the start of each step, plus the
    final state), with the guidance's avoidance episodes. Tracking starts at t = 0.
    """
    if not (math.isfinite(dt_s) and 0.0 < dt_s <= 0.1):
        raise ConfigError(f"dt_s: must be in (0, 0.1] s, got {dt_s!r}")
    limit_s = default_time_limit_s(scenario) if t_max_s is None else float(t_max_s)
    if not (math.isfinite(limit_s) and limit_s > 0.0):
        raise ConfigError(f"t_max_s: must be a positive number of seconds, got {t_max_s!r}")
    params = scenario.params
    reference = scenario.reference
    view = _WorldView(scenario.obstacles)
    radius = view.radius
    m = radius.shape[0]
    valid = np.ones((1, m), dtype=bool)
    radius_nm = radius[None, :]
    target = np.asarray(scenario.target_xy_m, dtype=np.float64)

    steps = math.ceil(limit_s / dt_s)
    t_hist = np.empty(steps + 1)
    x_hist = np.empty(steps + 1)
    y_hist = np.empty(steps + 1)
    vx_hist = np.zeros(steps + 1)
    vy_hist = np.zeros(steps + 1)
    psi_hist = np.empty(steps + 1)
    mode_hist = np.full(steps + 1, -1, dtype=np.int8)
    series = {name: np.zeros(steps + 1) for name in SERIES_NAMES}

    x = np.array([scenario.start_xy_m[0]], dtype=np.float64)
    y = np.array([scenario.start_xy_m[1]], dtype=np.float64)
    psi = np.array([scenario.start_psi_rad], dtype=np.float64)
    vx = np.zeros(1)
    vy = np.zeros(1)
    state = GuidanceState.initial(1)
    tracker = EpisodeTracker()
    cause = StopCause.TIMEOUT
    t_stop: float | None = None
    k = 0
    for k in range(steps):
        t = k * dt_s
        obstacle_xy = view.at(t, x, y)
        state, cmd, diag = guidance_step(
            state,
            VehicleState(x, y, psi, vx, vy),
            Obstacles(obstacle_xy[None, :, 0], obstacle_xy[None, :, 1], radius_nm, valid),
            reference,
            target,
            params,
            dt_s,
        )
        mode = int(cmd.mode[0])
        governing = int(state.governing[0])
        sensed = (
            (float(obstacle_xy[governing, 0]), float(obstacle_xy[governing, 1]))
            if governing >= 0
            else (math.nan, math.nan)
        )
        tracker.update(t, mode, governing, int(state.side[0]), sensed)
        if mode <= _AVOID:
            vx = cmd.speed_mps * np.cos(psi)
            vy = cmd.speed_mps * np.sin(psi)
        else:
            vx = cmd.vx_mps
            vy = cmd.vy_mps
        t_hist[k] = t
        x_hist[k] = x[0]
        y_hist[k] = y[0]
        psi_hist[k] = psi[0]
        vx_hist[k] = vx[0]
        vy_hist[k] = vy[0]
        mode_hist[k] = mode
        for name, value in (
            ("e1_m", diag.e1_m), ("e2_m", diag.e2_m), ("e3_rad", diag.e3_rad),
            ("d_m", diag.d_m), ("r_m", diag.r_m), ("alpha_rad", diag.alpha_rad),
            ("beta_rad", diag.beta_rad), ("e_rad", diag.e_rad), ("speed_mps", cmd.speed_mps),
            ("omega_rad_s", cmd.omega_rad_s), ("avoid_law", diag.avoid_law),
        ):
            series[name][k] = value[0]
        if mode in (_ARRIVED, _BLOCKED):
            cause = StopCause.ARRIVED if mode == _ARRIVED else StopCause.BLOCKED
            t_stop = t
            break
        if not (np.isfinite(x[0]) and np.isfinite(y[0]) and np.isfinite(psi[0])):
            cause = StopCause.INVALID_STATE
            break
        if mode <= _AVOID:
            x, y, psi = unicycle_step(x, y, psi, cmd.speed_mps, cmd.omega_rad_s, dt_s)
        else:
            x = x + cmd.vx_mps * dt_s
            y = y + cmd.vy_mps * dt_s
            psi = wrap_pi(psi + cmd.omega_rad_s * dt_s)
    else:
        k = steps
        t_hist[k] = steps * dt_s
        x_hist[k] = x[0]
        y_hist[k] = y[0]
        psi_hist[k] = psi[0]
        mode_hist[k] = mode_hist[k - 1] if k > 0 else -1
    end = k + 1
    return FlightRecord(
        t_s=t_hist[:end].copy(),
        x_m=x_hist[:end].copy(),
        y_m=y_hist[:end].copy(),
        vx_mps=vx_hist[:end].copy(),
        vy_mps=vy_hist[:end].copy(),
        psi_rad=psi_hist[:end].copy(),
        mode=mode_hist[:end].copy(),
        t_track_start_s=0.0,
        t_stop_s=t_stop,
        target_xy_m=(float(target[0]), float(target[1])),
        episodes=tracker.finish(),
        stop_cause=cause,
        series={name: values[:end].copy() for name, values in series.items()},
    )
