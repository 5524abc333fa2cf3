"""The batch simulator: N whole flights in one process, vectorised over vehicles, no MAVLink.

What ``geoavoid sim --model full`` runs as three processes over UDP, here as numpy over N
vehicles at once, on one simulated clock:

- the SITL's vehicle: Eq. (1)-(2) physics (RK4, fused over the batch, at 500 Hz by default:
  held to the SITL's 1 kHz within 1e-7 m, see :func:`run_batch`) and the inner cascade at
  500 Hz (:class:`sitl.control.batch.BatchVehicles`, the same equations as ``SimVehicle``),
  steady wind and each scenario's own gusts (:class:`sitl.dynamics.wind.BatchGustProcess`);
- the SITL's range sensor: the ray-cast's closed form (:mod:`geoavoid_mav.sim.batch_sensing`)
  at the world's sensor rate, with the world's sectors and range, each scenario's range noise
  and dropout, and the wire's centimetres;
- the service's guidance tick at 50 Hz of simulated time (one per LOCAL_POSITION_NED, as the
  SITL streams them): :func:`geoavoid_mav.guidance.guidance_step` (Eq. 7-33) over all N at
  once between the service's own setpoint shaping, :mod:`geoavoid_mav.shaping` on (N,)
  arrays (the heading psi of Eq. (5), obstacles grown by the lag margin, the velocity led
  along omega, the yaw P, the altitude hold, the SetpointWriter's saturation), with the
  commanded heading starting as the path's at S, as the service's does on entering FLYING;
  then the SITL's own saturation (its ``SetpointLimits``);
- after ARRIVED the vehicle holds position (the service's HOLD) for ``settle_s``, then its
  record ends; BLOCKED ends it at once; the time limit is the kinematic model's.

Each vehicle's truth (sampled at the guidance rate) and the guidance's avoidance episodes go
into a :class:`geoavoid_mav.sim.record.FlightRecord`, scored by the shared
:func:`geoavoid_mav.sim.summary.score_flight`, so a batch flight gives the same summary.json
fields as ``geoavoid sim`` of the same scenario (tests/test_batch_sim.py holds them together).

Simplifications against the full stack, and why they stay within the tolerances tested:

- Flights start hovering at the flight altitude h over S, heading as the world's start: the
  take-off is not flown (summary times count from the start of tracking in both).
- Perception, by default (``tracker=False``, vectorised,
  :mod:`geoavoid_mav.sim.batch_sensing`): each obstacle's returns in a scan (the ray-cast says
  which obstacle a return is from) give the tracker's own FIT estimate of its centre and
  radius, from the noisy readings, and the tracker's filter (smoothing, evidence rules,
  alpha-beta velocity, 2 s timeout) tracks it; the tracker's clustering and association are
  not redone (a cluster is one obstacle's returns: no merged or ghost tracks). With
  ``tracker=True`` each vehicle's scan goes, as OBSTACLE_DISTANCE's fields (centimetres),
  through its own :class:`geoavoid_mav.perception.Perception` -- the service's tracker -- at
  about 3 ms per vehicle-scan: the faithful mode for small batches and for holding the fast
  mode to it.
- Randomness: a scenario's gusts, range noise and dropout come from streams seeded by its own
  seed (the world's ``seed``) and the run's, one generator per vehicle
  (:class:`sitl.dynamics.wind.VehicleStreams`): a flight does not depend on its batch.
- A flight whose record has ended leaves the batch (its rows are dropped), so a batch costs
  the sum of its flights, not N x the longest.
- The SITL's zero-climb altitude latch is the flight altitude h.

Scenarios in one batch may differ in path, obstacles (padded to the largest count), start,
altitude, wind, gusts, range noise, dropout and seed; they share the guidance parameters, the
vehicle and the sensor's geometry and rate.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.files import Mission, World
from geoavoid_mav.frames import wrap_pi
from geoavoid_mav.guidance import (
    GuidanceParams,
    GuidanceState,
    Mode,
    Obstacles,
    VehicleState,
    guidance_step,
)
from geoavoid_mav.path.reference import PathPoint, ReferencePath, _evaluate
from geoavoid_mav.perception import (
    Perception,
    PerceptionConfig,
    PoseEnu,
    RangeScan,
    ScanFrame,
)
from geoavoid_mav.shaping import (
    ShapingParams,
    altitude_hold_vz,
    grown_radius_m,
    heading_rad,
    hover,
    shape_guidance,
)
from geoavoid_mav.sim.batch_sensing import (
    SENSOR_NOISE_MODELLED,
    SENSOR_NOISE_NOTE,
    BatchTracks,
    estimate_scan,
    noisy_returns,
    owned_returns,
)
from geoavoid_mav.sim.kinematic import KinematicScenario, default_time_limit_s
from geoavoid_mav.sim.record import EpisodeTracker, FlightRecord, StopCause
from geoavoid_mav.sim.run import scenario_from_files
from geoavoid_mav.sim.summary import ObstacleLike, Summary, score_flight
from geoavoid_mav.util.ops import NUMPY_OPS
from geoavoid_mav.util.rates import positive_rate_hz, steps_per
from sitl.autopilot.core import SetpointLimits
from sitl.autopilot.runner import (
    CONTROL_RATE_HZ,
    INNER_CONTROL_RATE_HZ,
    PHYSICS_RATE_HZ,
    wind_model,
)
from sitl.control.batch import BatchVehicles
from sitl.control.cascade import Target
from sitl.dynamics.state import STATE_SIZE, hover_state
from sitl.dynamics.wind import BatchGustProcess, VehicleStreams, WindModel
from sitl.sensors.range import RangeSensorConfig
from sitl.vehicle import VehicleParams

FloatArray = NDArray[np.float64]

BATCH_AUTOPILOT = "batch"  # summary.json's "autopilot" of a batch flight
__all__ = ["SENSOR_NOISE_MODELLED", "SENSOR_NOISE_NOTE", "BatchReference", "BatchResult",
           "BatchScenarios", "ServiceLoop", "run_batch"]
_AVOID = int(Mode.AVOID)
_ESCAPE = int(Mode.ESCAPE)
_ARRIVED = int(Mode.ARRIVED)
_BLOCKED = int(Mode.BLOCKED)
_SCAN_BLOCK = 8  # scans of noise drawn ahead per vehicle (VehicleStreams)
BATCH_PHYSICS_RATE_HZ = 500  # see run_batch


@dataclass(frozen=True)
class ServiceLoop:
    """The service's parameters around the guidance core (configs/service.yaml, GA_*).

    guidance_rate_hz: guidance ticks per simulated second (one per LOCAL_POSITION_NED).
    shaping: the setpoint shaping's gains and limits (:class:`geoavoid_mav.shaping.
    ShapingParams`: GA_YAW_KP, GA_LEAD_T, GA_LAG_MARG, GA_ALT_KP, GA_VZ_MAX, GA_V_MAX,
    GA_W_MAX). The batch's vehicle flies the setpoint without an autopilot's velocity shaping,
    so the service's response allowance (extra lead and margin for a measured shaping time
    constant) is zero here, as the service finds it on the bundled SITL. perception: the
    tracker's settings (service.yaml's ``perception:``; its ``max_obstacles`` cuts the tracker
    mode's arrays).
    """

    guidance_rate_hz: float = 50.0
    shaping: ShapingParams = field(default_factory=ShapingParams)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)

    @classmethod
    def from_service_config(cls) -> ServiceLoop:
        """The defaults of configs/service.yaml's guidance block (what ``geoavoid sim`` runs)."""
        from geoavoid_mav.service.config import (  # noqa: PLC0415 - only for this constructor
            default_config_path,
            load_service_config,
        )

        path = default_config_path()
        if not path.is_file():
            return cls()
        config = load_service_config(path)
        g = config.guidance
        # The GA_* fields share ShapingParams' names; heading_speed_mps is no parameter.
        values: dict[str, float] = {
            f.name: float(g[f.name]) for f in dataclasses.fields(ShapingParams) if f.name in g
        }
        return cls(guidance_rate_hz=float(config.guidance_rate_hz),
                   shaping=ShapingParams(**values), perception=config.perception.to_config())


class BatchReference:
    """N line-and-arc reference paths of Eq. (6), padded to the longest segment list.

    Implements the guidance core's ``Reference`` for N vehicles: ``length_m`` is (N,) and
    ``sample(s_m)`` with s_m of shape (N,) samples path i at s_m[i], with the same clamp,
    segment choice and closed form as :meth:`ReferencePath.sample`.
    """

    def __init__(self, paths: Sequence[ReferencePath]) -> None:
        if not paths:
            raise ConfigError("BatchReference: no paths")
        n = len(paths)
        width = max(len(p.segments) for p in paths)
        self.length_m: FloatArray = np.array([p.length_m for p in paths], dtype=np.float64)
        self._s0 = np.full((n, width), np.inf)
        self._len = np.zeros((n, width))
        self._x0 = np.zeros((n, width))
        self._y0 = np.zeros((n, width))
        self._psi0 = np.zeros((n, width))
        self._kappa = np.zeros((n, width))
        for i, path in enumerate(paths):
            for j, seg in enumerate(path.segments):
                self._s0[i, j] = seg.s0_m
                self._len[i, j] = seg.length_m
                self._x0[i, j], self._y0[i, j] = seg.start_xy_m
                self._psi0[i, j] = seg.start_psi_rad
                self._kappa[i, j] = seg.curvature_1_m
        self._count = np.array([len(p.segments) for p in paths], dtype=np.int64)
        self._rows = np.arange(n)

    def sample(self, s_m: FloatArray) -> PathPoint:
        """R(s) per vehicle: s_m shape (N,), clamped to [0, length_m[i]]."""
        s = np.asarray(s_m, dtype=np.float64)
        if not np.all(np.isfinite(s)):
            raise ValueError("BatchReference.sample: arc length s_m must be finite")
        s = np.minimum(np.maximum(s, 0.0), self.length_m)
        # The last segment starting at or before s (bisect_right - 1 of the scalar path).
        index = np.minimum(np.maximum((self._s0 <= s[:, None]).sum(axis=1) - 1, 0),
                           self._count - 1)
        r = self._rows
        ds = np.minimum(np.maximum(s - self._s0[r, index], 0.0), self._len[r, index])
        kappa = self._kappa[r, index]
        x, y, psi = _evaluate(self._x0[r, index], self._y0[r, index], self._psi0[r, index],
                              kappa, ds)
        return PathPoint(x, y, psi, kappa)

    def select(self, index: NDArray[np.int64]) -> BatchReference:
        """The paths ``index`` (in that order) as a new BatchReference."""
        out = object.__new__(BatchReference)
        for name in ("length_m", "_s0", "_len", "_x0", "_y0", "_psi0", "_kappa", "_count"):
            setattr(out, name, getattr(self, name)[index])
        out._rows = np.arange(len(index))
        return out


@dataclass(frozen=True)
class BatchScenarios:
    """N scenarios as padded arrays (ENU metres, radians, m/s; shapes in brackets).

    scenarios: the N kinematic scenarios (paths, start, T, world obstacles, shared params).
    altitude_m [N]: flight altitude h. wind_mean_enu_mps [N, 2]: mean air velocity.
    gust_std_mps [N]: gust standard deviation per scenario (the world's ``gust_mps``).
    sensor: the range sensor's geometry and rate (shared by the batch).
    noise_std_m [N], dropout_prob [N]: the range noise std [m] and the per-sector dropout
    probability of each scenario's sensor (the world's ``noise_std_m``, ``dropout``).
    seeds [N]: each scenario's own random seed (the world's ``seed``, 0 without one): its
    gusts, noise and dropout come from streams of this seed alone, whatever the batch.
    obstacle_x_m, obstacle_y_m, obstacle_vx_mps, obstacle_vy_mps, obstacle_radius_m [N, M]:
    world obstacles at t = 0 (padding: radius 0, valid False). obstacle_valid [N, M].
    time_limit_s [N]: the flight's limit (2 x length / v_r + 30 s).
    """

    scenarios: tuple[KinematicScenario, ...]
    altitude_m: FloatArray
    wind_mean_enu_mps: FloatArray
    gust_std_mps: FloatArray
    sensor: RangeSensorConfig
    noise_std_m: FloatArray
    dropout_prob: FloatArray
    seeds: NDArray[np.int64]
    obstacle_x_m: FloatArray
    obstacle_y_m: FloatArray
    obstacle_vx_mps: FloatArray
    obstacle_vy_mps: FloatArray
    obstacle_radius_m: FloatArray
    obstacle_valid: NDArray[np.bool_]
    time_limit_s: FloatArray
    reference: BatchReference = field(repr=False)

    @property
    def n(self) -> int:
        return len(self.scenarios)

    @classmethod
    def build(
        cls,
        scenarios: Sequence[KinematicScenario],
        altitude_m: Sequence[float],
        wind_mean_enu_mps: Sequence[tuple[float, float]] | None = None,
        gust_std_mps: float | Sequence[float] = 0.0,
        sensor: RangeSensorConfig | None = None,
        *,
        noise_std_m: float | Sequence[float] | None = None,
        dropout_prob: float | Sequence[float] | None = None,
        seeds: Sequence[int] | None = None,
    ) -> BatchScenarios:
        """Pad N scenarios into arrays; ConfigError names the scenario that does not fit.

        ``noise_std_m`` / ``dropout_prob``: one value or N (None: the sensor's own);
        ``seeds``: N scenario seeds (None: all 0)."""
        n = len(scenarios)
        if n == 0:
            raise ConfigError("batch: no scenarios")
        sensor = sensor or RangeSensorConfig()
        gust = _per_scenario("gust_std_mps", gust_std_mps, n, 30.0)
        noise = _per_scenario("noise_std_m", sensor.noise_std_m if noise_std_m is None
                              else noise_std_m, n, 10.0)
        dropout = _per_scenario("dropout_prob", sensor.dropout_prob if dropout_prob is None
                                else dropout_prob, n, 1.0)
        seed_arr = np.zeros(n, dtype=np.int64) if seeds is None else np.asarray(
            seeds, dtype=np.int64).reshape(-1)
        if seed_arr.shape != (n,) or np.any(seed_arr < 0):
            raise ConfigError(f"seeds: expected {n} seeds >= 0, got {seeds!r}")
        params = scenarios[0].params
        for i, sc in enumerate(scenarios):
            if sc.params != params:
                raise ConfigError(
                    f"scenarios[{i}] ({sc.name}): guidance parameters differ from "
                    f"scenarios[0]'s; one batch shares one GuidanceParams"
                )
            if not isinstance(sc.reference, ReferencePath):
                raise ConfigError(f"scenarios[{i}] ({sc.name}): reference is not a ReferencePath")
        alt = np.asarray(altitude_m, dtype=np.float64).reshape(-1)
        if alt.shape != (n,) or not np.all(np.isfinite(alt)) or np.any(alt <= 0.0):
            raise ConfigError(f"altitude_m: expected {n} finite altitudes > 0 m, got {alt}")
        wind = np.zeros((n, 2)) if wind_mean_enu_mps is None else np.asarray(
            wind_mean_enu_mps, dtype=np.float64)
        if wind.shape != (n, 2) or not np.all(np.isfinite(wind)):
            raise ConfigError(f"wind_mean_enu_mps: expected finite ({n}, 2), got {wind.shape}")
        m = max(1, *(len(sc.obstacles) for sc in scenarios))
        ox, oy, ovx, ovy, orad = (np.zeros((n, m)) for _ in range(5))
        valid = np.zeros((n, m), dtype=bool)
        for i, sc in enumerate(scenarios):
            for j, o in enumerate(sc.obstacles):
                ox[i, j], oy[i, j], orad[i, j] = o.x, o.y, o.radius_m
                ovx[i, j], ovy[i, j] = o.vx, o.vy
                valid[i, j] = True
        limits = np.array([default_time_limit_s(sc) for sc in scenarios])
        return cls(
            scenarios=tuple(scenarios), altitude_m=alt, wind_mean_enu_mps=wind,
            gust_std_mps=gust, sensor=sensor, noise_std_m=noise, dropout_prob=dropout,
            seeds=seed_arr,
            obstacle_x_m=ox, obstacle_y_m=oy, obstacle_vx_mps=ovx, obstacle_vy_mps=ovy,
            obstacle_radius_m=orad, obstacle_valid=valid, time_limit_s=limits,
            reference=BatchReference([sc.reference for sc in scenarios]),  # type: ignore[misc]
        )

    @classmethod
    def from_files(
        cls, pairs: Sequence[tuple[Mission, World]], base: GuidanceParams | None = None
    ) -> BatchScenarios:
        """Mission and world files, as ``geoavoid sim`` reads them (service guidance defaults
        unless ``base``). The sensor's geometry and rate are shared by the batch (ConfigError
        names a world whose differ); gusts, noise, dropout and seed are each world's own."""
        if not pairs:
            raise ConfigError("batch: no scenarios")
        shape = ("sectors", "min_range_m", "max_range_m", "rate_hz")
        for i, (_, world) in enumerate(pairs):
            for name in shape:
                if getattr(world.sensor, name) != getattr(pairs[0][1].sensor, name):
                    raise ConfigError(
                        f"worlds[{i}].sensor.{name}: {getattr(world.sensor, name)!r} differs "
                        f"from worlds[0]'s {getattr(pairs[0][1].sensor, name)!r}; one batch "
                        "shares one sensor geometry and rate"
                    )
        if base is None:
            from geoavoid_mav.sim.fullstack import service_params  # noqa: PLC0415

            base = service_params()
        scenarios = [scenario_from_files(mission, world, base) for mission, world in pairs]
        winds = [wind_model(world) for _, world in pairs]
        first = pairs[0][1].sensor
        sensor = RangeSensorConfig(
            sectors=first.sectors, min_range_m=first.min_range_m,
            max_range_m=first.max_range_m, rate_hz=first.rate_hz,
        )
        return cls.build(
            scenarios,
            [mission.altitude_m for mission, _ in pairs],
            [(w.mean_east_mps, w.mean_north_mps) for w in winds],
            gust_std_mps=[w.gust_std_mps for w in winds],
            sensor=sensor,
            noise_std_m=[world.sensor.noise_std_m for _, world in pairs],
            dropout_prob=[world.sensor.dropout for _, world in pairs],
            seeds=[0 if world.seed is None else world.seed for _, world in pairs],
        )


def _per_scenario(name: str, value: float | Sequence[float], n: int, upper: float
                  ) -> FloatArray:
    """One value or N values in [0, upper) (upper itself for a probability) as an (N,) array;
    ConfigError names the field and the scenario."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ConfigError(f"{name}: expected one value or {n}, got shape {arr.shape}")
    bad = ~np.isfinite(arr) | (arr < 0.0) | (arr > upper)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ConfigError(f"{name}[{i}]: {arr[i]!r} not in [0, {upper:g}]")
    return arr


@dataclass(frozen=True)
class BatchResult:
    """What a batch run produced: per scenario its FlightRecord and Summary (input order).

    vehicle_steps: vehicle-steps of 1 kHz physics over the flights flown (the sum over the
    scenarios of each record's duration x 1000; the issue's unit, whatever rate the physics
    ran at). wall_time_s: wall time of the flight loop [s]. sim_time_s: simulated time run
    [s]. cpu_time_s: this process's CPU time in the flight loop [s] (on a shared machine the
    wall time also counts waiting for a core). physics_steps: vehicle x physics steps
    actually integrated (finished flights leave the batch). physics_rate_hz: their rate.
    """

    records: tuple[FlightRecord, ...]
    summaries: tuple[Summary, ...]
    vehicle_steps: int
    wall_time_s: float
    sim_time_s: float
    cpu_time_s: float = math.nan
    physics_steps: int = 0
    physics_rate_hz: int = PHYSICS_RATE_HZ

    @property
    def vehicle_steps_per_s(self) -> float:
        return self.vehicle_steps / self.wall_time_s if self.wall_time_s > 0 else math.inf


def _target(
    n: int, control: Any, vx: FloatArray, vy: FloatArray, vz: FloatArray, omega: FloatArray,
    hold_z: FloatArray, hold: NDArray[np.bool_], hold_xy_psi: tuple[FloatArray, ...],
) -> Target:
    """The cascade Target of a VelocityYawRate per vehicle (``target_from_setpoint``'s fields,
    vectorised), or of a PositionHold where ``hold`` (the service's HOLD after ARRIVED)."""
    c = control
    level = np.abs(vz) < 1e-3  # the SITL's zero-climb rule: hold the latched altitude
    hx, hy, hpsi = hold_xy_psi
    zero = np.zeros(n)
    kz = np.where(level | hold, c.pos_z_p_per_s, 0.0)
    return Target(
        active=np.ones(n),
        vx_ff=np.where(hold, 0.0, vx),
        vy_ff=np.where(hold, 0.0, vy),
        vxy_max=np.full(n, c.max_speed_xy_mps),
        kxy=np.where(hold, c.pos_xy_p_per_s, 0.0),
        x_r=np.where(hold, hx, 0.0),
        y_r=np.where(hold, hy, 0.0),
        kz=kz,
        z_r=np.where(level | hold, hold_z, 0.0),
        vz_ff=np.where(level | hold, 0.0, vz),
        vz_min=np.full(n, -c.max_descent_mps),
        vz_max=np.full(n, c.max_climb_mps),
        r_ff=np.where(hold, 0.0, omega),
        kpsi=np.where(hold, c.heading_p_per_s, 0.0),
        psi_r=np.where(hold, hpsi, 0.0),
        att=zero,
        phi_c=zero,
        theta_c=zero,
    )


def _track(
    perceptions: Sequence[Perception], ranges_m: FloatArray, sensor: RangeSensorConfig,
    bearings_rad: FloatArray, half_width_rad: float, t_s: float, x: FloatArray, y: FloatArray,
    psi: FloatArray,
) -> None:
    """Each vehicle's scan through OBSTACLE_DISTANCE's fields into its own tracker."""
    for i, perception in enumerate(perceptions):
        scan = RangeScan(
            t_s=t_s, bearings_rad=bearings_rad, distances_m=ranges_m[i], frame=sensor.frame,
            min_range_m=sensor.min_range_m, max_range_m=sensor.max_range_m,
            sector_width_rad=2.0 * half_width_rad,
        )
        f = scan.to_obstacle_distance_fields()
        wire = RangeScan.from_obstacle_distance_fields(
            f.distances_cm, f.increment_deg, f.increment_f_deg, f.angle_offset_deg,
            f.min_distance_cm, f.max_distance_cm, f.frame, t_s,
        )
        perception.add_scan(wire, PoseEnu(t_s, float(x[i]), float(y[i]), float(psi[i])))


def _tracked(
    perceptions: Sequence[Perception], t_s: float, x: FloatArray, y: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """The trackers' obstacles nearest to each vehicle (ENU ``x``, ``y``) as padded
    (N, max_obstacles) arrays (what the service's feed hands its guidance, before the lag
    margin)."""
    rows = [
        p.guidance_obstacles(t_s, PoseEnu(t_s, float(x[i]), float(y[i]), math.nan))
        for i, p in enumerate(perceptions)
    ]
    width = max(1, *(r.x_m.shape[1] for r in rows))
    n = len(rows)
    ox, oy, rad = np.zeros((n, width)), np.zeros((n, width)), np.zeros((n, width))
    valid = np.zeros((n, width), dtype=bool)
    for i, r in enumerate(rows):
        m = r.x_m.shape[1]
        ox[i, :m], oy[i, :m] = r.x_m[0], r.y_m[0]
        rad[i, :m], valid[i, :m] = r.radius_m[0], r.valid[0]
    return ox, oy, rad, valid


def run_batch(
    batch: BatchScenarios,
    *,
    vehicle: VehicleParams | None = None,
    loop: ServiceLoop | None = None,
    settle_s: float = 3.0,
    seed: int = 0,
    t_max_s: float | None = None,
    tracker: bool = False,
    scan_phase_ticks: int = 0,
    physics_rate_hz: int = BATCH_PHYSICS_RATE_HZ,
) -> BatchResult:
    """Fly all N scenarios together and score each (see the module docstring).

    ``physics_rate_hz``: the RK4 step rate, a multiple of the cascade's 500 Hz. The SITL's is
    1000 Hz; the batch default 500 Hz (one RK4 step per cascade step, the motor command held
    over it as at 1 kHz) stays within 1e-7 m of it over 10 s of aggressive flight
    (tests/test_batch_physics.py) at half the cost.

    ``tracker``: sense through the service's perception tracker per vehicle (faithful, slow)
    instead of its vectorised arithmetic (:mod:`geoavoid_mav.sim.batch_sensing`).
    ``scan_phase_ticks``: the first scan comes this many guidance ticks after the start of
    tracking (the SITL scans on its own clock).

    ``t_max_s`` caps the simulated time of the whole batch (None: the longest time limit).
    """
    if not (math.isfinite(settle_s) and settle_s >= 0.0):
        raise ConfigError(f"settle_s: must be a finite number >= 0 s, got {settle_s!r}")
    vp = vehicle or VehicleParams()
    lp = loop or ServiceLoop.from_service_config()
    params = batch.scenarios[0].params
    n = batch.n
    steps_per("the SITL's step", CONTROL_RATE_HZ, "guidance_rate_hz", lp.guidance_rate_hz)
    tick_s = 1.0 / lp.guidance_rate_hz
    scan_every = steps_per("guidance_rate_hz", lp.guidance_rate_hz, "sensor rate_hz",
                           batch.sensor.rate_hz)
    limit_s = float(np.max(batch.time_limit_s)) if t_max_s is None else float(t_max_s)
    if not (math.isfinite(limit_s) and limit_s > 0.0):
        raise ConfigError(f"t_max_s: must be a positive number of seconds, got {t_max_s!r}")
    ticks = math.ceil(limit_s / tick_s - 1e-9)

    air = vp.airframe
    ctl = vp.control
    sp_limits = SetpointLimits()
    start = np.array([sc.start_xy_m for sc in batch.scenarios], dtype=np.float64)
    psi0 = np.array([sc.start_psi_rad for sc in batch.scenarios], dtype=np.float64)
    targets = np.array([sc.target_xy_m for sc in batch.scenarios], dtype=np.float64)
    h = batch.altitude_m
    states = np.empty((n, STATE_SIZE))
    for i in range(n):
        states[i] = hover_state(start[i, 0], start[i, 1], h[i], psi0[i], air.hover_motor_rad_s)
    if batch.sensor.frame is not ScanFrame.BODY_FRD or abs(
            batch.sensor.increment_deg * batch.sensor.sectors - 360.0) > 1e-6:
        raise ConfigError("sensor: the batch simulator senses a full-circle BODY_FRD scan "
                          f"(got {batch.sensor.sectors} x {batch.sensor.increment_deg:g} deg, "
                          f"{batch.sensor.frame.value})")
    # Each vehicle's randomness from its scenario's seed alone (and the run's): streams 0
    # gusts, 1 range noise, 2 dropout.
    def streams(key: int) -> list[np.random.SeedSequence]:
        return [np.random.SeedSequence([int(v), int(seed)], spawn_key=(key,))
                for v in batch.seeds]

    gusts = BatchGustProcess(batch.wind_mean_enu_mps, batch.gust_std_mps,
                             WindModel().gust_time_constant_s, 1.0 / INNER_CONTROL_RATE_HZ,
                             streams(0))
    zero = np.zeros(n)
    no_hold = np.zeros(n, dtype=bool)
    hover_target = _target(n, ctl, zero, zero, zero, zero, h, no_hold, (zero, zero, zero))
    # BatchVehicles checks that the cascade's 500 Hz divides the physics rate.
    steps_per_tick = steps_per("physics_rate_hz", positive_rate_hz("physics_rate_hz",
                                                                   physics_rate_hz),
                               "guidance_rate_hz", lp.guidance_rate_hz)
    sim = BatchVehicles(air, ctl, states, hover_target, physics_rate_hz, INNER_CONTROL_RATE_HZ,
                        gusts=gusts)
    # Vehicles start hovering: the motors at the hover speed, as SimVehicle(start_z_m=h).
    w = np.full(n, air.hover_motor_rad_s)
    sim.w_cmd = (w, w.copy(), w.copy(), w.copy())

    bearings = batch.sensor.bearings_rad()
    sectors = bearings.shape[0]
    noise_streams = (VehicleStreams(streams(1), sectors, "normal", _SCAN_BLOCK)
                     if np.any(batch.noise_std_m > 0.0) else None)
    dropout_streams = (VehicleStreams(streams(2), sectors, "uniform", _SCAN_BLOCK)
                       if np.any(batch.dropout_prob > 0.0) else None)
    half_width = math.radians(batch.sensor.increment_deg) / 2.0
    max_range = batch.sensor.max_range_m
    ox0, oy0 = batch.obstacle_x_m, batch.obstacle_y_m
    ovx, ovy = batch.obstacle_vx_mps, batch.obstacle_vy_mps
    orad, ovalid = batch.obstacle_radius_m, batch.obstacle_valid
    m = ox0.shape[1]
    tracks = BatchTracks(n, m, lp.perception)
    perceptions = [Perception(lp.perception) for _ in range(n)] if tracker else []

    gstate = GuidanceState.initial(n)
    sp = lp.shaping
    # The service enters FLYING with the path's own heading at S as the commanded heading (a
    # hovering vehicle has no ground track; the nose may point anywhere).
    psi_cmd = np.array(batch.reference.sample(np.zeros(n)).psi_rad, dtype=np.float64)
    first_tick = True  # the service's hover tick on entering FLYING
    hold = np.zeros(n, dtype=bool)
    hold_x = np.zeros(n)
    hold_y = np.zeros(n)
    hold_psi = np.zeros(n)
    prev_avoid = np.zeros(n, dtype=bool)
    prev_gov = np.full(n, -1, dtype=np.int64)
    prev_side = np.zeros(n, dtype=np.int8)
    prev_t = 0.0
    prev_sensed_gov = np.zeros((n, 2))
    noise_std, dropout = batch.noise_std_m, batch.dropout_prob
    # Per scenario, indexed by scenario (all N): when and why each flight ended.
    stop_t = np.full(n, np.nan)
    end_t = batch.time_limit_s.copy()
    done = np.zeros(n, dtype=bool)
    end_k = np.full(n, -1, dtype=np.int64)
    cause = [StopCause.TIMEOUT] * n
    trackers = [EpisodeTracker() for _ in range(n)]
    # The active set: scenarios still flying (rows of every per-vehicle array above and of the
    # simulator). A finished flight leaves it (at most every 1/16 of the set), so the
    # batch stops paying for it; at least two rows stay, so the guidance keeps its vectorised
    # path (its N = 1 path agrees to 1e-9, not bit for bit).
    act = np.arange(n)

    hist: list[tuple[NDArray[np.int64], NDArray[Any]]] = []  # (act, (6, A) sample) per tick
    # One vehicle: its own path (a float length_m), as the service flies it; the guidance
    # core may take a scalar path for N = 1 that expects exactly that.
    reference: Any = batch.scenarios[0].reference if n == 1 else batch.reference
    physics_steps = 0
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    k = 0
    for k in range(ticks + 1):
        t = k * tick_s
        s = np.array(sim.dynamics.s)  # a copy: the fused physics steps in place
        psi_meas = wrap_pi(s[8])  # the batch state's psi is not wrapped
        sample = np.empty((6, act.size), dtype=np.float32)
        sample[0:2] = s[0:2]
        sample[2:4] = s[3:5]
        sample[4] = psi_meas
        sample[5] = -1 if first_tick else gstate.mode
        hist.append((act, sample))
        # Flights that end at this sample (arrival settled, or the limit).
        live = ~done[act]
        ending = live & (t >= end_t[act] - 1e-9)
        if ending.any():
            end_k[act[ending]] = k
            done[act[ending]] = True
            live &= ~ending
        if done.all() or k == ticks:
            break
        gone = act.size - int(live.sum())
        if gone and act.size > 2 and 16 * gone >= act.size:
            keep = np.flatnonzero(live)
            if keep.size < 2:
                keep = np.sort(np.r_[keep, np.flatnonzero(~live)[: 2 - keep.size]])
            act = act[keep]
            s, psi_meas, live = s[:, keep], psi_meas[keep], live[keep]
            sim.select(keep)
            tracks.select(keep)
            for streams_ in (noise_streams, dropout_streams):
                if streams_ is not None:
                    streams_.select(keep)
            perceptions = [perceptions[i] for i in keep] if tracker else perceptions
            reference = reference.select(keep)
            gstate = GuidanceState(**{f.name: getattr(gstate, f.name)[keep]
                                      for f in dataclasses.fields(GuidanceState)})
            (h, targets, ox0, oy0, ovx, ovy, orad, ovalid, noise_std, dropout, psi_cmd, hold,
             hold_x, hold_y, hold_psi, prev_avoid, prev_gov, prev_side, prev_sensed_gov) = (
                a[keep] for a in (h, targets, ox0, oy0, ovx, ovy, orad, ovalid, noise_std,
                                  dropout, psi_cmd, hold, hold_x, hold_y, hold_psi, prev_avoid,
                                  prev_gov, prev_side, prev_sensed_gov))
        na = act.size
        rows = np.arange(na)
        x, y, z = s[0], s[1], s[2]
        vx, vy = s[3], s[4]

        if (k - scan_phase_ticks) % scan_every == 0:
            ox = ox0 + ovx * t
            oy = oy0 + ovy * t
            full, owner = owned_returns(x, y, psi_meas, ox, oy, orad, ovalid, bearings,
                                        half_width, max_range)
            readings = noisy_returns(
                full, noise_std, dropout,
                None if noise_streams is None else noise_streams.draw(),
                None if dropout_streams is None else dropout_streams.draw(),
                batch.sensor.min_range_m, max_range)
            if tracker:
                _track(perceptions, readings, batch.sensor, bearings, half_width, t, x, y,
                       psi_meas)
            else:
                tracks.update(t, estimate_scan(
                    x, y, psi_meas, readings, owner, ox, oy, orad,
                    math.radians(batch.sensor.angle_offset_deg),
                    math.radians(batch.sensor.increment_deg), max_range))
        if tracker:
            sensed_x, sensed_y, sensed_r, sensed = _tracked(perceptions, t, x, y)
        else:
            sensed_x, sensed_y, sensed_r, sensed = tracks.obstacles(t)
        grown = grown_radius_m(sensed_r, sp)

        psi = heading_rad(vx, vy, psi_cmd, psi_meas, sp, ops=NUMPY_OPS)
        guide = ~hold & live & (not first_tick)
        # The service's first guided tick already has the hover tick before it: dt = a period.
        dt = tick_s
        new_state, cmd, _ = guidance_step(
            gstate,
            VehicleState(x, y, psi, vx, vy),
            Obstacles(sensed_x, sensed_y, grown, sensed),
            reference,
            targets,
            params,
            dt,
        )
        # Only vehicles being guided take the step (the others keep their state).
        gstate = GuidanceState(**{
            f.name: np.where(guide, getattr(new_state, f.name), getattr(gstate, f.name))
            for f in dataclasses.fields(GuidanceState)
        })
        mode = cmd.mode.astype(np.int64)
        vz = altitude_hold_vz(z, h, sp, ops=NUMPY_OPS)
        if first_tick:
            # The service's hover tick on entering FLYING: no horizontal motion, no yaw rate.
            out = hover(vz, psi_cmd, sp, ops=NUMPY_OPS)
        else:
            # The service's setpoint shaping (lead, yaw P, its SetpointWriter's saturation).
            # A row not guided is holding (its PositionHold target ignores the velocity) or
            # has ended (its record is closed; it leaves at the next cut): it may fly this.
            out = shape_guidance(psi, psi_meas, mode, cmd.speed_mps, cmd.omega_rad_s,
                                 cmd.vx_mps, cmd.vy_mps, vz, dt, sp, ops=NUMPY_OPS)
            psi_cmd = np.where(guide, out.psi_cmd_rad, psi_cmd)
        # Then the SITL's own saturation of what it accepts.
        sat = sp_limits.apply(out.vx_enu_mps, out.vy_enu_mps, out.vz_enu_mps,
                              out.yaw_rate_enu_rad_s, ops=NUMPY_OPS)
        cvx, cvy, vz, yaw_rate = sat.vx_mps, sat.vy_mps, sat.vz_mps, sat.omega_rad_s

        # Avoidance episodes, fed to each vehicle's tracker only when its state changes.
        g = gstate.governing
        avoiding = guide & ((mode == _AVOID) | (mode == _ESCAPE)) & (g >= 0)
        g_safe = np.maximum(g, 0)
        sensed_gov = np.stack((sensed_x[rows, g_safe], sensed_y[rows, g_safe]), axis=1)
        changed = guide & ((avoiding != prev_avoid) | (avoiding & (g != prev_gov)))
        for i in np.flatnonzero(changed):
            tr = trackers[act[i]]
            if prev_avoid[i]:
                tr.update(prev_t, _AVOID, int(prev_gov[i]), int(prev_side[i]),
                          (float(prev_sensed_gov[i, 0]), float(prev_sensed_gov[i, 1])))
            tr.update(t, int(mode[i]), int(g[i]), int(gstate.side[i]),
                      (float(sensed_gov[i, 0]), float(sensed_gov[i, 1])))
        prev_avoid = np.where(guide, avoiding, prev_avoid)
        prev_gov = np.where(guide, g, prev_gov)
        prev_side = np.where(guide, gstate.side, prev_side)
        prev_sensed_gov = np.where(guide[:, None], sensed_gov, prev_sensed_gov)
        prev_t = t

        # Stops: ARRIVED -> HOLD here for settle_s; BLOCKED -> the record ends now.
        arrived = guide & (mode == _ARRIVED)
        blocked = guide & (mode == _BLOCKED)
        for i in np.flatnonzero(arrived | blocked):
            cause[act[i]] = StopCause.ARRIVED if arrived[i] else StopCause.BLOCKED
        stop_t[act[arrived | blocked]] = t
        hold_x = np.where(arrived, x, hold_x)
        hold_y = np.where(arrived, y, hold_y)
        hold_psi = np.where(arrived, psi_meas, hold_psi)
        end_t[act[arrived]] = np.minimum(end_t[act[arrived]], t + settle_s)
        end_t[act[blocked]] = t
        hold |= arrived | blocked
        first_tick = False

        sim.target = _target(na, ctl, cvx, cvy, vz, yaw_rate, h, hold, (hold_x, hold_y,
                                                                         hold_psi))
        sim.advance(tick_s)
        physics_steps += na * steps_per_tick
        if not np.all(np.isfinite(sim.dynamics.s[0])):
            bad = int(act[np.flatnonzero(~np.isfinite(sim.dynamics.s[0]))[0]])
            raise ConfigError(
                f"scenarios[{bad}] ({batch.scenarios[bad].name}): the vehicle state became "
                f"non-finite at t = {t + tick_s:.3f} s"
            )
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    last_k = k
    end_k = np.where(end_k < 0, last_k, end_k)
    t_all = np.arange(last_k + 1) * tick_s
    # Each vehicle's samples side by side: a vehicle is in the active set from tick 0 until it
    # leaves (after its record's end), so its j-th sample is tick j's. One stable sort of the
    # samples by vehicle instead of a (6, ticks, N) matrix: memory is what was flown.
    owner = np.concatenate([rows_k for rows_k, _ in hist])
    order = np.argsort(owner, kind="stable")
    cols = np.concatenate([sample_k for _, sample_k in hist], axis=1)[:, order]
    del hist
    first = np.searchsorted(owner[order], np.arange(n))
    records: list[FlightRecord] = []
    summaries: list[Summary] = []
    per_vehicle_wall = wall / n
    all_targets = np.array([sc.target_xy_m for sc in batch.scenarios], dtype=np.float64)
    for i, sc in enumerate(batch.scenarios):
        e = int(end_k[i]) + 1
        own = cols[:, first[i]:first[i] + e]
        episodes = trackers[i].finish()
        t_stop = float(stop_t[i]) if math.isfinite(stop_t[i]) else None
        record = FlightRecord(
            t_s=t_all[:e].copy(),
            x_m=own[0].astype(np.float64),
            y_m=own[1].astype(np.float64),
            vx_mps=own[2].astype(np.float64),
            vy_mps=own[3].astype(np.float64),
            psi_rad=own[4].astype(np.float64),
            mode=own[5].astype(np.int8),
            t_track_start_s=0.0,
            t_stop_s=t_stop,
            target_xy_m=(float(all_targets[i, 0]), float(all_targets[i, 1])),
            episodes=episodes,
            stop_cause=cause[i],
        )
        records.append(record)
        obstacles: tuple[ObstacleLike, ...] = sc.obstacles
        summaries.append(score_flight(
            record, obstacles, sc.name, vehicle_radius_m=sc.params.r_mc_m,
            autopilot=BATCH_AUTOPILOT, wall_time_s=per_vehicle_wall,
            total_wall_time_s=per_vehicle_wall, time_limit_s=float(batch.time_limit_s[i]),
        ))
    # The unit: vehicle-steps of 1 kHz physics over the flights flown (each flight
    # to the end of its own record), whatever rate the physics ran at.
    flown_s = float(np.sum(end_k)) * tick_s
    return BatchResult(tuple(records), tuple(summaries), round(flown_s * 1000.0), wall,
                       last_k * tick_s, cpu, physics_steps=physics_steps,
                       physics_rate_hz=physics_rate_hz)
