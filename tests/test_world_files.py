"""World files with moving obstacles, patrols, a second vehicle, walls and boxes: the shipped
example worlds, what they parse to, and broken ones naming their field and line."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.files import Box, PathMotion, Wall, load_world, load_world_text
from sitl.world import Cylinder, load_sim_world
from sitl.world.motion import MotionKind
from sitl.world.shapes import Block, Slab

pytestmark = [pytest.mark.unit]

WORLDS = Path(__file__).resolve().parents[1] / "configs" / "worlds"
HEAD = "home: {lat: 47.4, lon: 8.5, alt_m: 488}\nstart: {x: 0, y: 0}\n"


def problems(text: str) -> tuple[str, ...]:
    with pytest.raises(ConfigError) as caught:
        load_world_text(HEAD + text, "w.yaml")
    return caught.value.problems


def test_every_shipped_world_loads_and_the_paper_worlds_gain_nothing() -> None:
    names = sorted(p.stem for p in WORLDS.glob("*.yaml"))
    assert {"headon_1.5", "crossing_1.0", "overtaking_0.5", "patrol", "wall", "corridor",
            "gap_narrow", "boxes"} <= set(names)
    for name in names:
        load_sim_world(WORLDS / f"{name}.yaml")
    paper = load_world(WORLDS / "paper_example1.yaml")
    assert (paper.walls, paper.boxes) == ((), ())
    assert all(o.patrol is None and o.route is None for o in paper.obstacles)


def test_patrol_route_walls_and_boxes_parse_to_their_geometry() -> None:
    world = load_world(WORLDS / "patrol.yaml")
    p1, v2 = world.obstacles
    assert p1.patrol == PathMotion(waypoints=((8.0, 4.0),), speed_mps=1.0)
    assert v2.route == PathMotion(waypoints=((5.0, 6.0),), speed_mps=2.0)
    sim = load_sim_world(WORLDS / "patrol.yaml")
    assert isinstance(sim.obstacles[0], Cylinder)
    assert sim.obstacles[0].path.kind is MotionKind.PATROL
    assert sim.obstacles[1].path.kind is MotionKind.ROUTE
    assert sim.obstacles[1].path.length_m == pytest.approx(math.hypot(10.0, 12.0))

    wall = load_world(WORLDS / "wall.yaml").walls[0]
    assert wall == Wall(id="W1", start=(10.0, -1.5), end=(10.0, 6.0), thickness_m=0.2)
    assert load_sim_world(WORLDS / "wall.yaml").walls == (
        Slab("W1", (10.0, -1.5), (10.0, 6.0), 0.2),
    )
    boxes = load_world(WORLDS / "boxes.yaml").boxes
    assert boxes[0] == Box(id="B1", x=8.0, y=0.4, length_m=3.0, width_m=2.0, yaw_deg=30.0)
    assert boxes[1].yaw_deg == 0.0  # the default
    block = load_sim_world(WORLDS / "boxes.yaml").boxes[0]
    assert isinstance(block, Block)
    assert block.yaw_rad == pytest.approx(math.radians(30.0))


def test_bad_worlds_name_the_field_and_line() -> None:
    found = problems(
        "obstacles:\n"
        "  - {id: A, x: 1, y: 1, radius_m: 1, vx: 1, patrol: {waypoints: [[1, 5]], "
        "speed_mps: 1}}\n"
        "  - {id: B, x: 1, y: 1, radius_m: 1, route: {waypoints: [[1, 1]], speed_mps: 1}}\n"
        "walls:\n"
        "  - {id: W, from: [0, 0], to: [0, 0], thickness_m: 0.2}\n"
        "  - {id: A, from: [0, 0], to: [1, 0], thickness_m: 0.2}\n"
    )
    assert found == (
        "w.yaml:4: obstacles[0].patrol: one motion per obstacle, got vx/vy and patrol",
        "w.yaml:5: obstacles[1].route.waypoints[0]: repeats the point before it [1.0, 1.0]",
        "w.yaml:7: walls[0].to: equals from [0.0, 0.0]: a wall needs a length",
        "w.yaml:8: walls[1].id: duplicate obstacle id 'A' (already used by obstacles[0])",
    )
    found = problems(
        "obstacles:\n"
        "  - {id: A, x: 1, y: 1, radius_m: 1, route: {waypoints: [[1, 2, 3]], speed_mps: 0}}\n"
        "walls:\n"
        "  - {id: W, from: [0, 0], to: [1, 0], thickness_m: 0, colour: red}\n"
        "boxes:\n"
        "  - {id: B, x: 0, y: 0, length_m: 2, widht_m: 1}\n"
    )
    assert found == (
        "w.yaml:4: obstacles[0].route.waypoints[0]: expected a list of 2 items, "
        "got a list of 3 items",
        "w.yaml:4: obstacles[0].route.speed_mps: must be > 0, got 0",
        "w.yaml:6: walls[0].colour: unknown key 'colour'; allowed: id, from, to, thickness_m",
        "w.yaml:6: walls[0].thickness_m: must be > 0, got 0",
        "w.yaml:8: boxes[0].widht_m: unknown key 'widht_m'; did you mean 'width_m'?",
        "w.yaml:8: boxes[0].width_m: required, but missing (expected a number)",
    )
