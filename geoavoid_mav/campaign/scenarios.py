"""The safety campaign's scenario distribution: seeded, documented, classed by design.

Scenario ``i`` of campaign seed ``S`` is drawn from its own generator, seeded by
:func:`scenario_seed` (numpy's SeedSequence of ``(S, i)``), so one scenario is rebuilt alone
(``geoavoid campaign --seed S --replay i``) without drawing the ones before it.

The distribution (docs/campaign.md repeats it; all positions ENU metres from home):

- Class: ``feasible`` with probability 0.8, ``target_blocked`` 0.1, ``gap_too_narrow`` 0.1.
- Path: S = (0, 0), start heading theta ~ U[-pi, pi). Total waypoint polyline length
  L ~ U[20, 40] m. ``straight`` (p = 0.5): S -> T. ``filleted`` (p = 0.5): 1 or 2 interior
  waypoints, legs sharing L in random proportions (each leg at least 25 % of an equal share),
  turns of +/- U[20, 90] degrees, one fillet radius U[1, 4] m for the path (shrunk until the
  fillets fit, Eq. 6's line-and-arc path).
- Mission: v_r = 2 m/s, h = 5 m, final approach 2 m, hold on arrival, the service's guidance
  defaults (one GuidanceParams per batch).
- Feasible obstacles: 1-6 cylinders (uniform count), radius U[0.3, 1.5] m, centred at arc
  length s ~ U[0, L] of the path and a lateral offset U[-2, 2] m from it; redrawn (up to 200
  tries each) unless the cylinder keeps ``START_KEEPOUT_M`` of surface clearance from S,
  ``TARGET_KEEPOUT_M`` from T, and does not intersect another cylinder. Gaps between them may
  be narrower than the vehicle: there is always room around (the world is open).
- ``target_blocked``: T inside a cylinder (radius U[0.5, 1.5] m, centre within 0.8 radius of
  T), plus 0-5 feasible-rule cylinders elsewhere. No controller can reach T without contact.
- ``gap_too_narrow``: T enclosed by a ring of 4-6 cylinders (radius U[0.6, 1.5] m, random
  phase) whose surface gaps are U[0.1, 0.6] m, narrower than the vehicle's 2 R_mc = 0.7 m;
  T itself is clear of every cylinder by more than R_mc + 0.1 m (so T is not a collision
  point; it may still lie inside a risk circle). No controller can reach T without contact.
- Wind: steady, speed U[0, 3] m/s from U[0, 360) degrees, no gusts (``gust_mps: 0``: the issue
  asks for wind up to 3 m/s; the batch simulator would fly a world's gusts from the
  scenario's own stream).
- Sensor: 72 sectors, 5 m, 10 Hz (one sensor geometry per batch), range noise std
  U[0, 0.05] m written to the world file; the batch simulator and the full stack
  (``geoavoid sim``) both fly it, each from the scenario's seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import msgspec
import numpy as np
import yaml

from geoavoid_mav.files import (
    Frame,
    Home,
    Mission,
    Obstacle,
    OnArrival,
    Sensor,
    Start,
    Waypoint,
    Wind,
    World,
    dump_mission_yaml,
    load_mission,
    load_world,
)
from geoavoid_mav.path import ReferencePath, fillet_problems

P_TARGET_BLOCKED = 0.1
P_GAP_TOO_NARROW = 0.1
P_FILLETED = 0.5
PATH_LENGTH_M = (20.0, 40.0)
TURN_DEG = (20.0, 90.0)
FILLET_RADIUS_M = (1.0, 4.0)
OBSTACLE_COUNT = (1, 6)
OBSTACLE_RADIUS_M = (0.3, 1.5)
LATERAL_OFFSET_M = 2.0
START_KEEPOUT_M = 3.0  # surface clearance from S: no obstacle already active at the start
TARGET_KEEPOUT_M = 2.5  # surface clearance from T of a feasible scenario
GAP_M = (0.1, 0.6)  # ring gaps, all below 2 R_mc = 0.7 m
RING_COUNT = (4, 6)
RING_RADIUS_M = (0.6, 1.5)
WIND_MAX_MPS = 3.0
NOISE_STD_MAX_M = 0.05
SPEED_MPS = 2.0
ALTITUDE_M = 5.0
VEHICLE_RADIUS_M = 0.35  # R_mc of the service defaults (configs/service.yaml)
HOME = Home(lat=47.397742, lon=8.545594, alt_m=488.0)
SENSOR_SECTORS = 72
SENSOR_RANGE_M = 5.0
SENSOR_RATE_HZ = 10.0
_PLACEMENT_TRIES = 200


class ScenarioClass(Enum):
    """Whether a scenario can be flown at all, by design."""

    FEASIBLE = "feasible"
    TARGET_BLOCKED = "target_blocked"  # T inside a cylinder
    GAP_TOO_NARROW = "gap_too_narrow"  # T ringed by cylinders with gaps < 2 R_mc

    @property
    def feasible(self) -> bool:
        return self is ScenarioClass.FEASIBLE


class PathShape(Enum):
    STRAIGHT = "straight"
    FILLETED = "filleted"


@dataclass(frozen=True)
class CampaignScenario:
    """One generated scenario: real Mission and World objects (dumpable to YAML).

    index: position in the campaign. campaign_seed: S. seed: this scenario's own seed (also
    the world's ``seed``, which the full-stack SITL uses for noise). scenario_class, shape:
    see the module docstring. mission, world: the files' contents (ENU frame).
    """

    index: int
    campaign_seed: int
    seed: int
    scenario_class: ScenarioClass
    shape: PathShape
    mission: Mission
    world: World


def scenario_seed(campaign_seed: int, index: int) -> int:
    """Scenario ``index``'s own seed, derived from the campaign seed (a 32-bit integer)."""
    state = np.random.SeedSequence([int(campaign_seed), int(index)]).generate_state(
        1, dtype=np.uint32
    )
    return int(state[0])


def _path_waypoints(
    rng: np.random.Generator, shape: PathShape
) -> tuple[list[tuple[float, float]], float]:
    """Waypoints (S first) and the path's fillet radius [m]."""
    length = rng.uniform(*PATH_LENGTH_M)
    theta = rng.uniform(-math.pi, math.pi)
    if shape is PathShape.STRAIGHT:
        return [(0.0, 0.0), (length * math.cos(theta), length * math.sin(theta))], 0.0
    corners = int(rng.integers(1, 3))
    weights = rng.uniform(0.25, 1.0, corners + 1)
    legs = length * weights / weights.sum()
    turns = [math.radians(rng.uniform(*TURN_DEG)) * (1 if rng.random() < 0.5 else -1)
             for _ in range(corners)]
    radius = rng.uniform(*FILLET_RADIUS_M)
    points = [(0.0, 0.0)]
    heading = theta
    for k, leg in enumerate(legs):
        x, y = points[-1]
        points.append((x + leg * math.cos(heading), y + leg * math.sin(heading)))
        if k < corners:
            heading += turns[k]
    # Shrink the fillet until Eq. (6)'s arcs fit between the corners (never below 0.25 m).
    while fillet_problems(points, [radius] * len(points)) and radius > 0.25:
        radius *= 0.8
    if fillet_problems(points, [radius] * len(points)):
        radius = 0.0
    return points, radius


def _clear(x: float, y: float, r: float, point: tuple[float, float], keepout_m: float) -> bool:
    return math.hypot(x - point[0], y - point[1]) - r >= keepout_m


def _place_near_path(
    rng: np.random.Generator,
    path: ReferencePath,
    count: int,
    placed: list[tuple[float, float, float]],
    start: tuple[float, float],
    target: tuple[float, float],
) -> None:
    """Add up to ``count`` feasible-rule cylinders (x, y, r) to ``placed``."""
    for _ in range(count):
        for _ in range(_PLACEMENT_TRIES):
            r = rng.uniform(*OBSTACLE_RADIUS_M)
            s = rng.uniform(0.0, path.length_m)
            offset = rng.uniform(-LATERAL_OFFSET_M, LATERAL_OFFSET_M)
            p = path.sample(s)
            psi = float(p.psi_rad)
            x = float(p.x_m) - offset * math.sin(psi)
            y = float(p.y_m) + offset * math.cos(psi)
            if not (_clear(x, y, r, start, START_KEEPOUT_M)
                    and _clear(x, y, r, target, TARGET_KEEPOUT_M)):
                continue
            if any(math.hypot(x - ox, y - oy) < r + orad for ox, oy, orad in placed):
                continue
            placed.append((x, y, r))
            break


def _ring(rng: np.random.Generator, target: tuple[float, float]) -> list[tuple[float, float,
                                                                                 float]]:
    """4-6 cylinders around T with surface gaps narrower than the vehicle."""
    while True:
        count = int(rng.integers(RING_COUNT[0], RING_COUNT[1] + 1))
        r = rng.uniform(*RING_RADIUS_M)
        gap = rng.uniform(*GAP_M)
        rho = (2.0 * r + gap) / (2.0 * math.sin(math.pi / count))
        if rho - r > VEHICLE_RADIUS_M + 0.1:
            break
    phase = rng.uniform(0.0, 2.0 * math.pi)
    return [
        (target[0] + rho * math.cos(phase + 2 * math.pi * k / count),
         target[1] + rho * math.sin(phase + 2 * math.pi * k / count), r)
        for k in range(count)
    ]


def generate_scenario(campaign_seed: int, index: int) -> CampaignScenario:
    """Scenario ``index`` of campaign ``campaign_seed`` (see the module docstring)."""
    seed = scenario_seed(campaign_seed, index)
    rng = np.random.default_rng(seed)
    u = rng.random()
    if u < P_TARGET_BLOCKED:
        klass = ScenarioClass.TARGET_BLOCKED
    elif u < P_TARGET_BLOCKED + P_GAP_TOO_NARROW:
        klass = ScenarioClass.GAP_TOO_NARROW
    else:
        klass = ScenarioClass.FEASIBLE
    shape = PathShape.FILLETED if rng.random() < P_FILLETED else PathShape.STRAIGHT
    points, radius = _path_waypoints(rng, shape)
    path = ReferencePath.from_waypoints(points, [radius] * len(points))
    start, target = points[0], points[-1]
    placed: list[tuple[float, float, float]] = []
    if klass is ScenarioClass.TARGET_BLOCKED:
        r = rng.uniform(0.5, 1.5)
        d = rng.uniform(0.0, 0.8 * r)
        a = rng.uniform(0.0, 2.0 * math.pi)
        placed.append((target[0] + d * math.cos(a), target[1] + d * math.sin(a), r))
        extra = int(rng.integers(0, OBSTACLE_COUNT[1]))
    elif klass is ScenarioClass.GAP_TOO_NARROW:
        placed.extend(_ring(rng, target))
        extra = 0
    else:
        extra = int(rng.integers(OBSTACLE_COUNT[0], OBSTACLE_COUNT[1] + 1))
    _place_near_path(rng, path, extra, placed, start, target)
    wind_speed = rng.uniform(0.0, WIND_MAX_MPS)
    wind_from = rng.uniform(0.0, 360.0)
    noise = rng.uniform(0.0, NOISE_STD_MAX_M)
    name = f"campaign_{int(campaign_seed)}_{index}"
    mission = Mission(
        name=name,
        frame=Frame.ENU,
        altitude_m=ALTITUDE_M,
        speed_mps=SPEED_MPS,
        turn_radius_m=float(radius),
        final_approach_m=2.0,
        on_arrival=OnArrival.HOLD,
        waypoints=tuple(Waypoint(x=float(x), y=float(y)) for x, y in points),
    )
    world = World(
        home=HOME,
        start=Start(x=0.0, y=0.0, yaw_deg=math.degrees(path.start_heading_rad)),
        obstacles=tuple(
            Obstacle(id=f"O{k + 1}", x=float(x), y=float(y), radius_m=float(r))
            for k, (x, y, r) in enumerate(placed)
        ),
        wind=Wind(speed_mps=float(wind_speed), from_deg=float(wind_from), gust_mps=0.0),
        sensor=Sensor(sectors=SENSOR_SECTORS, max_range_m=SENSOR_RANGE_M,
                      rate_hz=SENSOR_RATE_HZ, noise_std_m=float(noise)),
        seed=seed,
    )
    return CampaignScenario(index, int(campaign_seed), seed, klass, shape, mission, world)


def dump_world_yaml(world: World) -> str:
    """The world as a world file that ``load_world`` reads back equal to ``world``."""
    data = msgspec.to_builtins(world)
    header = "# geoavoid world file (enu metres from home; see interface.md).\n"
    return header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)


def write_scenario_files(scenario: CampaignScenario, directory: Path) -> tuple[Path, Path]:
    """Write DIR/mission.yaml and DIR/world.yaml; both are read back and checked equal."""
    directory.mkdir(parents=True, exist_ok=True)
    mission_path = directory / "mission.yaml"
    world_path = directory / "world.yaml"
    comment = (f"# campaign seed {scenario.campaign_seed}, scenario {scenario.index} "
               f"(seed {scenario.seed}): {scenario.scenario_class.value}, "
               f"{scenario.shape.value} path\n")
    mission_path.write_text(comment + dump_mission_yaml(scenario.mission), encoding="utf-8")
    world_path.write_text(comment + dump_world_yaml(scenario.world), encoding="utf-8")
    if load_mission(mission_path) != scenario.mission or load_world(world_path) != scenario.world:
        raise RuntimeError(f"scenario {scenario.index}: the YAML files do not read back equal")
    return mission_path, world_path
