"""One whole kinematic simulated flight from mission and world files to summary.json.

Shared by ``geoavoid sim --model kinematic`` and ``geoavoid demo``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.files import Mission, World, load_mission, load_world
from geoavoid_mav.guidance import GuidanceParams
from geoavoid_mav.resources import configs_dir
from geoavoid_mav.sim.kinematic import (
    DEFAULT_DT_S,
    KinematicScenario,
    default_time_limit_s,
    fly_kinematic,
)
from geoavoid_mav.sim.record import FlightRecord
from geoavoid_mav.sim.summary import Summary, score_flight, write_summary

KINEMATIC_AUTOPILOT = "none"  # summary.json's "autopilot" for the in-process kinematic model

#: ``geoavoid sim --guidance``: the service's defaults (margin 0.2 m, bounded lead) or the
#: paper's setting (Tables 1-2, GuidanceParams.paper()).
GUIDANCE_SETS: tuple[str, ...] = ("default", "paper")
DEFAULT_GUIDANCE = "default"


def guidance_base(name: str) -> GuidanceParams:
    """The parameter set ``name`` of GUIDANCE_SETS (ConfigError naming ``--guidance``)."""
    if name == "paper":
        return GuidanceParams.paper()
    if name == "default":
        return GuidanceParams.defaults()
    raise ConfigError(f"--guidance {name!r}: expected one of {', '.join(GUIDANCE_SETS)}")


def mission_params(mission: Mission, base: GuidanceParams | None = None) -> GuidanceParams:
    """The service defaults (or ``base``) with the mission's v_r, final approach and overrides."""
    params = GuidanceParams.defaults() if base is None else base
    changes: dict[str, float] = {
        "v_ref_mps": mission.speed_mps,
        "final_approach_m": mission.final_approach_m,
    }
    if mission.guidance is not None:
        changes.update(mission.guidance.as_dict())
    try:
        return params.replace(**changes)
    except ConfigError as error:
        raise ConfigError(
            f"mission {mission.name!r}: {error}", tuple(f"guidance: {p}" for p in error.problems)
        ) from error


def scenario_from_files(
    mission: Mission, world: World, base: GuidanceParams | None = None
) -> KinematicScenario:
    """The kinematic flight of ``mission`` in ``world``: path, start, T, obstacles, params."""
    reference = mission.reference_path(world.home)
    return KinematicScenario(
        name=mission.name,
        reference=reference,
        start_xy_m=(world.start.x, world.start.y),
        start_psi_rad=math.radians(world.start.yaw_deg),
        target_xy_m=reference.end_xy_m,
        obstacles=(*world.obstacles, *world.walls, *world.boxes),  # summary.json's order
        params=mission_params(mission, base),
    )


@dataclass(frozen=True)
class SimResult:
    """What a kinematic sim command produced."""

    summary: Summary
    record: FlightRecord
    scenario: KinematicScenario
    summary_path: Path


def run_kinematic(
    mission_path: Path,
    world_path: Path,
    out_dir: Path | None,
    *,
    default_out_root: Path = Path("geoavoid-sim"),
    base_params: GuidanceParams | None = None,
    dt_s: float = DEFAULT_DT_S,
    t_command_start: float | None = None,
) -> SimResult:
    """Load, fly, score, write DIR/summary.json. Wall times from time.monotonic().

    ``out_dir`` None means ``default_out_root / <mission name>``.

    ``t_command_start`` is the monotonic time the command started (for total_wall_time_s).
    """
    start = time.monotonic() if t_command_start is None else t_command_start
    mission = load_mission(mission_path)
    world = load_world(world_path)
    scenario = scenario_from_files(mission, world, base_params)
    limit_s = default_time_limit_s(scenario)
    t0 = time.monotonic()
    record = fly_kinematic(scenario, dt_s=dt_s, t_max_s=limit_s)
    wall = time.monotonic() - t0
    summary = score_flight(
        record,
        scenario.obstacles,
        mission.name,
        vehicle_radius_m=scenario.params.r_mc_m,
        autopilot=KINEMATIC_AUTOPILOT,
        wall_time_s=wall,
        total_wall_time_s=0.0,
        time_limit_s=limit_s,
    )
    summary = summary.with_total_wall_time(time.monotonic() - start)
    path = write_summary(summary, default_out_root / mission.name if out_dir is None else out_dir)
    return SimResult(summary, record, scenario, path)


def example_files(example: int) -> tuple[Path, Path]:
    """configs/missions|worlds/paper_example<N>.yaml as shipped.

    Looked up in the shipped configs (:func:`geoavoid_mav.resources.configs_dir`) first, then
    in the current directory; raises ConfigError naming both places when neither has them.
    """
    name = f"paper_example{example}.yaml"
    candidates = [configs_dir(), Path.cwd() / "configs"]
    for root in candidates:
        mission = root / "missions" / name
        world = root / "worlds" / name
        if mission.is_file() and world.is_file():
            return mission, world
    tried = ", ".join(str(c) for c in candidates)
    raise ConfigError(
        f"--example {example}: missions/{name} and worlds/{name} not found in {tried}"
    )
