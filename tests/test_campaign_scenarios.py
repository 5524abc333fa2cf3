"""The campaign's scenario generator: seeded per scenario, the documented distribution, classes
that are infeasible by construction, files that read back equal (no flight: fast)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from geoavoid_mav.campaign import scenarios as dist
from geoavoid_mav.campaign.scenarios import (
    PathShape,
    ScenarioClass,
    generate_scenario,
    scenario_seed,
    write_scenario_files,
)
from geoavoid_mav.files import load_mission, load_world
from geoavoid_mav.sim.fullstack import service_params

N_DRAWS = 600


@pytest.fixture(scope="module")
def drawn() -> list[dist.CampaignScenario]:
    return [generate_scenario(11, i) for i in range(N_DRAWS)]


def test_a_scenario_is_its_own_seed_whatever_was_drawn_before() -> None:
    late_first = generate_scenario(5, 37)
    for i in range(5):
        generate_scenario(5, i)
    assert generate_scenario(5, 37) == late_first
    assert late_first.seed == scenario_seed(5, 37) == late_first.world.seed
    # Neighbouring indices and campaigns give different scenarios.
    assert generate_scenario(5, 38).world != late_first.world
    assert generate_scenario(6, 37).world != late_first.world


def test_the_shares_and_ranges_are_the_documented_ones(drawn: list[dist.CampaignScenario]) -> None:
    classes = [s.scenario_class for s in drawn]
    # Binomial(600, 0.1): 4 sigma is about 29 either side of 60.
    for klass, p in ((ScenarioClass.TARGET_BLOCKED, dist.P_TARGET_BLOCKED),
                     (ScenarioClass.GAP_TOO_NARROW, dist.P_GAP_TOO_NARROW)):
        assert abs(classes.count(klass) - p * N_DRAWS) < 4 * math.sqrt(N_DRAWS * p * (1 - p))
    filleted = sum(s.shape is PathShape.FILLETED for s in drawn)
    assert abs(filleted - N_DRAWS / 2) < 4 * math.sqrt(N_DRAWS / 4)
    for s in drawn:
        pts = np.array([(w.x, w.y) for w in s.mission.waypoints])
        polyline = float(np.hypot(*np.diff(pts, axis=0).T).sum())
        assert dist.PATH_LENGTH_M[0] - 1e-9 <= polyline <= dist.PATH_LENGTH_M[1] + 1e-9
        assert (len(pts) == 2) == (s.shape is PathShape.STRAIGHT)
        assert not list(s.mission.field_problems())
        assert 1 <= len(s.world.obstacles) <= 6
        assert all(0.3 <= o.radius_m <= 1.5 for o in s.world.obstacles)
        assert 0.0 <= s.world.wind.speed_mps <= dist.WIND_MAX_MPS
        assert s.world.wind.gust_mps == 0.0
        assert 0.0 <= s.world.sensor.noise_std_m <= dist.NOISE_STD_MAX_M
        # Nothing already inside D_active at the start.
        assert all(math.hypot(o.x, o.y) - o.radius_m >= dist.START_KEEPOUT_M - 1e-9
                   for o in s.world.obstacles)


def test_feasible_scenarios_keep_t_clear_and_obstacles_near_the_path(
    drawn: list[dist.CampaignScenario],
) -> None:
    feasible = [s for s in drawn if s.scenario_class is ScenarioClass.FEASIBLE]
    near = 0
    total = 0
    for s in feasible:
        path = s.mission.reference_path()
        tx, ty = path.end_xy_m
        arc = np.linspace(0.0, path.length_m, 400)
        p = path.sample(arc)
        for o in s.world.obstacles:
            assert math.hypot(o.x - tx, o.y - ty) - o.radius_m >= dist.TARGET_KEEPOUT_M - 1e-9
            offset = float(np.min(np.hypot(p.x_m - o.x, p.y_m - o.y)))
            assert offset <= dist.LATERAL_OFFSET_M + 0.05
            total += 1
            # The risk circle (R_ob + R_safe) reaches the path: avoidance is needed.
            near += offset < o.radius_m + 0.55
        for a, b in ((a, b) for i, a in enumerate(s.world.obstacles)
                     for b in s.world.obstacles[i + 1:]):
            assert math.hypot(a.x - b.x, a.y - b.y) >= a.radius_m + b.radius_m - 1e-9
    assert near / total > 0.4  # most obstacles are in the way, not decoration


def test_infeasible_scenarios_cannot_be_flown_by_construction(
    drawn: list[dist.CampaignScenario],
) -> None:
    r_mc = service_params().r_mc_m
    assert r_mc == dist.VEHICLE_RADIUS_M
    blocked = [s for s in drawn if s.scenario_class is ScenarioClass.TARGET_BLOCKED]
    gaps = [s for s in drawn if s.scenario_class is ScenarioClass.GAP_TOO_NARROW]
    assert blocked
    assert gaps
    for s in blocked:
        tx, ty = s.mission.reference_path().end_xy_m
        assert any(math.hypot(o.x - tx, o.y - ty) < o.radius_m for o in s.world.obstacles)
    for s in gaps:
        tx, ty = s.mission.reference_path().end_xy_m
        ring = sorted(s.world.obstacles, key=lambda o: math.atan2(o.y - ty, o.x - tx))
        assert 4 <= len(ring) <= 6
        for a, b in zip(ring, ring[1:] + ring[:1], strict=True):
            gap = math.hypot(a.x - b.x, a.y - b.y) - a.radius_m - b.radius_m
            assert 0.0 < gap < 2.0 * r_mc  # the vehicle's disc does not fit through
        # T itself is not a collision point: only the ring makes it unreachable.
        assert all(math.hypot(o.x - tx, o.y - ty) - o.radius_m > r_mc for o in ring)


def test_files_read_back_as_the_scenario(tmp_path: Path) -> None:
    s = generate_scenario(3, 2)
    mission_path, world_path = write_scenario_files(s, tmp_path / "sc")
    assert load_mission(mission_path) == s.mission
    assert load_world(world_path) == s.world
    assert "campaign seed 3, scenario 2" in world_path.read_text(encoding="utf-8")
