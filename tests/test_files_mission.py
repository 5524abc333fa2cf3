"""Mission files: the shipped paper configs, frames, fillet checks, and the dump round trip."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.files import (
    Frame,
    GuidanceOverrides,
    Home,
    Mission,
    OnArrival,
    Waypoint,
    dump_mission_yaml,
    load_mission,
    load_mission_text,
    load_world,
)
from geoavoid_mav.frames import geodetic_from_local_ned
from geoavoid_mav.path import ReferencePath

REPO = Path(__file__).resolve().parents[1]
MISSIONS = REPO / "configs" / "missions"
WORLDS = REPO / "configs" / "worlds"
HOME = Home(lat=47.397742, lon=8.545594, alt_m=488.0)


def problems_of(text: str) -> tuple[str, ...]:
    with pytest.raises(ConfigError) as info:
        load_mission_text(text, "m.yaml")
    return info.value.problems


def test_paper_example1_is_table2() -> None:
    m = load_mission(MISSIONS / "paper_example1.yaml")
    assert m.name == "paper_example1"
    assert m.frame is Frame.ENU
    assert (m.altitude_m, m.speed_mps, m.final_approach_m) == (5.0, 2.0, 2.0)
    assert m.on_arrival is OnArrival.HOLD
    assert m.waypoints_enu_m() == [(0.0, 0.0), (21.0, 15.0)]
    assert m.guidance == GuidanceOverrides(k1=0.8, k2=1.2, k3=1.8, k_avoid=10.0)
    path = m.reference_path()
    assert path.length_m == pytest.approx(math.hypot(21.0, 15.0), abs=1e-12)
    assert math.degrees(path.start_heading_rad) == pytest.approx(35.54, abs=0.005)


def test_paper_example2_is_table3_with_the_line_and_arc_path() -> None:
    m = load_mission(MISSIONS / "paper_example2.yaml")
    assert m.guidance == GuidanceOverrides(k1=0.5, k2=0.8, k3=2.8, k_avoid=10.0)
    assert m.waypoints_enu_m() == [(-5.0, 1.0), (1.6, 1.0), (8.2, 16.0), (13.5, 16.0), (17.6, 14.6)]
    assert m.turn_radii_m() == [1.5] * 5
    path = m.reference_path()
    assert path.start_heading_rad == 0.0
    assert path.length_m == pytest.approx(32.169482, abs=1e-6)
    # omega_r on the arcs is +/- v_r / R_ref = +/- 1.333 rad/s (Table 3).
    omegas = sorted({seg.curvature_1_m * m.speed_mps for seg in path.segments})
    assert omegas == pytest.approx([-4.0 / 3.0, 0.0, 4.0 / 3.0])


def test_example2_world_obstacles_sit_right_and_left_of_the_mission_path() -> None:
    path = load_mission(MISSIONS / "paper_example2.yaml").reference_path()
    world = load_world(WORLDS / "paper_example2.yaml")
    offsets = {}
    for obstacle in world.obstacles:
        p = path.sample(path.closest_s(obstacle.x, obstacle.y))
        # Signed offset of the obstacle from the path, + to the left of the direction of travel.
        offsets[obstacle.id] = math.cos(p.psi_rad) * (obstacle.y - p.y_m) - math.sin(
            p.psi_rad
        ) * (obstacle.x - p.x_m)
    assert offsets["O1"] == pytest.approx(-0.293, abs=0.001)  # just right of the path
    assert offsets["O2"] == pytest.approx(0.293, abs=0.001)  # just left of it
    # The vehicle starts on S facing along the first line.
    assert (world.start.x, world.start.y) == path.start_xy_m
    assert world.start.psi_rad == path.start_heading_rad


def test_example1_world_obstacles_sit_left_and_right_of_the_line() -> None:
    path = load_mission(MISSIONS / "paper_example1.yaml").reference_path()
    world = load_world(WORLDS / "paper_example1.yaml")
    c, s = math.cos(path.start_heading_rad), math.sin(path.start_heading_rad)
    offsets = [c * o.y - s * o.x for o in world.obstacles]
    # Cross product of the unit direction (21, 15) / |(21, 15)| with each obstacle centre.
    norm = math.hypot(21, 15)
    by_hand = [(21 * 4.0 - 15 * 6.5) / norm, (21 * 8.5 - 15 * 11.0) / norm]
    assert offsets == pytest.approx(by_hand, abs=1e-12)
    assert by_hand == pytest.approx([-0.523, 0.523], abs=5e-4)  # the paper's example 1 angles
    assert world.start.psi_rad == pytest.approx(path.start_heading_rad, abs=1e-4)


def test_ned_waypoints_are_swapped_into_enu() -> None:
    text = "frame: ned\naltitude_m: 5\nspeed_mps: 2\nwaypoints: [[0, 0], [10, 3], [10, 20]]\n"
    m = load_mission_text(text, "ned_square.yaml")
    assert m.name == "ned_square"  # no name: the file's stem
    assert m.waypoints_enu_m() == [(0.0, 0.0), (3.0, 10.0), (20.0, 10.0)]
    assert m.waypoints_enu_m(HOME) == m.waypoints_enu_m()


def test_global_waypoints_are_placed_relative_to_home() -> None:
    north_lat, _, _ = geodetic_from_local_ned(100.0, 0.0, 0.0, HOME.lat, HOME.lon, HOME.alt_m)
    _, east_lon, _ = geodetic_from_local_ned(0.0, 50.0, 0.0, HOME.lat, HOME.lon, HOME.alt_m)
    text = (
        "frame: global\naltitude_m: 5\nspeed_mps: 2\nwaypoints:\n"
        f"  - [{HOME.lat!r}, {HOME.lon!r}]\n  - [{north_lat!r}, {HOME.lon!r}]\n"
        f"  - [{north_lat!r}, {east_lon!r}]\n"
    )
    m = load_mission_text(text, "g.yaml")
    enu = m.waypoints_enu_m(HOME)
    assert enu[0] == pytest.approx((0.0, 0.0), abs=1e-9)
    assert enu[1] == pytest.approx((0.0, 100.0), abs=1e-6)
    assert enu[2] == pytest.approx((50.0, 100.0), abs=1e-6)
    # 0.001 degree of latitude is about 111.2 m here.
    assert (north_lat - HOME.lat) * 111_200 == pytest.approx(100.0, rel=2e-3)
    with pytest.raises(ConfigError, match="frame global: placing it needs the home position"):
        m.waypoints_enu_m()


def test_global_fillets_are_checked_in_metres() -> None:
    # Legs of about 11 m and 7.6 m around a right angle: a 20 m fillet cannot fit.
    text = (
        "frame: global\naltitude_m: 5\nspeed_mps: 2\nturn_radius_m: 20\nwaypoints:\n"
        "  - [47.3977, 8.5455]\n  - [47.3978, 8.5455]\n  - [47.3978, 8.5456]\n"
    )
    (problem,) = problems_of(text)
    assert problem.startswith("m.yaml:7: waypoints[1]: fillet radius 20 m at a 90.0 degree turn")
    assert "between waypoints 0 and 1 is 11.1" in problem


def test_per_waypoint_radius_overrides_the_mission_radius() -> None:
    text = (
        "frame: enu\naltitude_m: 5\nspeed_mps: 2\nturn_radius_m: 1.0\nwaypoints:\n"
        "  - [0, 0]\n  - {x: 10, y: 0, turn_radius_m: 0}\n  - [10, 10]\n  - [20, 10]\n"
    )
    m = load_mission_text(text, "m.yaml")
    assert m.turn_radii_m() == [1.0, 0.0, 1.0, 1.0]
    assert m.waypoints[1] == Waypoint(x=10.0, y=0.0, turn_radius_m=0.0)
    expected = ReferencePath.from_waypoints(m.waypoints_enu_m(), [1.0, 0.0, 1.0, 1.0])
    assert m.reference_path() == expected
    # Sharp at (10, 0), one 1 m fillet at (10, 10): 30 m of polyline less 2 m plus pi/2 m.
    assert m.reference_path().length_m == pytest.approx(30.0 - 2.0 + math.pi / 2, abs=1e-12)


def test_override_that_does_not_fit_is_reported_at_its_field() -> None:
    text = (
        "frame: enu\naltitude_m: 5\nspeed_mps: 2\nwaypoints:\n"
        "  - [0, 0]\n  - {x: 10, y: 0, turn_radius_m: 12}\n  - [10, 10]\n"
    )
    (problem,) = problems_of(text)
    assert problem.startswith("m.yaml:6: waypoints[1].turn_radius_m: fillet radius 12 m")


def test_reversal_is_reported_at_the_waypoint() -> None:
    text = "frame: enu\naltitude_m: 5\nspeed_mps: 2\nwaypoints: [[0, 0], [10, 0], [2, 0]]\n"
    assert problems_of(text) == (
        "m.yaml:4: waypoints[1]: the path reverses by 180 degrees here; no turn fits",
    )


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("altitude_m: 0", "m.yaml:1: altitude_m: must be > 0, got 0"),
        ("altitude_m: 120.5", "m.yaml:1: altitude_m: must be <= 120, got 120.5"),
        ("speed_mps: 20.01", "m.yaml:1: speed_mps: must be <= 20, got 20.01"),
        ("turn_radius_m: -1", "m.yaml:1: turn_radius_m: must be >= 0, got -1"),
        ("final_approach_m: -0.1", "m.yaml:1: final_approach_m: must be >= 0, got -0.1"),
        ("on_arrival: hover", "m.yaml:1: on_arrival: expected one of hold, land, got 'hover'"),
        ("guidance: {omega_max_rad_s: -2}", "m.yaml:1: guidance.omega_max_rad_s: must be > 0"),
        ("guidance: 5", "m.yaml:1: guidance: expected a mapping, got 5"),
        ("name: my mission/1", "m.yaml:1: name: 'my mission/1' does not match the pattern"),
    ],
)
def test_value_ranges(line: str, expected: str) -> None:
    base = {"frame": "frame: enu", "altitude_m": "altitude_m: 5", "speed_mps": "speed_mps: 2"}
    base.pop(line.split(":", maxsplit=1)[0], None)
    text = line + "\n" + "\n".join(base.values()) + "\nwaypoints: [[0, 0], [1, 1]]\n"
    problems = problems_of(text)
    assert len(problems) == 1, problems
    assert problems[0].startswith(expected), problems


def test_d_active_must_not_exceed_d_detect() -> None:
    text = (
        "frame: enu\naltitude_m: 5\nspeed_mps: 2\nwaypoints: [[0, 0], [1, 1]]\n"
        "guidance:\n  d_active_m: 6\n  d_detect_m: 5\n"
    )
    assert problems_of(text) == (
        "m.yaml:6: guidance.d_active_m: must not exceed d_detect_m (5 m), got 6",
    )


def test_guidance_overrides_as_dict_has_only_what_is_set() -> None:
    g = GuidanceOverrides(k1=0.5, r_safe_margin_m=0.0)
    assert g.as_dict() == {"k1": 0.5, "r_safe_margin_m": 0.0}
    assert GuidanceOverrides().as_dict() == {}


@pytest.mark.parametrize(
    "mission",
    [
        Mission(
            name="all-features_1",
            frame=Frame.NED,
            altitude_m=12.5,
            speed_mps=3.3,
            turn_radius_m=0.7,
            final_approach_m=0.0,
            on_arrival=OnArrival.LAND,
            waypoints=(
                Waypoint(x=0.0, y=0.0),
                Waypoint(x=10.1, y=-3.0, turn_radius_m=0.0),
                Waypoint(x=20.0, y=0.1 + 0.2),  # 0.30000000000000004: repr round trip
                Waypoint(x=30.0, y=5.0, turn_radius_m=2.25),
                Waypoint(x=40.0, y=5.0),
            ),
            guidance=GuidanceOverrides(k1=0.5, r_safe_margin_m=0.0, omega_max_rad_s=2.0),
        ),
        Mission(
            name="g",
            frame=Frame.GLOBAL,
            altitude_m=5.0,
            speed_mps=2.0,
            waypoints=(Waypoint(x=47.397742, y=8.545594), Waypoint(x=47.3978, y=8.5457)),
        ),
        Mission(
            name="empty_guidance",
            frame=Frame.ENU,
            altitude_m=5.0,
            speed_mps=2.0,
            waypoints=(Waypoint(x=0.0, y=0.0), Waypoint(x=1.0, y=0.0)),
            guidance=GuidanceOverrides(),
        ),
    ],
)
def test_dump_mission_yaml_round_trips(mission: Mission, tmp_path: Path) -> None:
    text = dump_mission_yaml(mission)
    path = tmp_path / "dumped.yaml"
    path.write_text(text)
    back = load_mission(path)
    if mission.guidance is not None and not mission.guidance.as_dict():
        # An empty guidance block is not written; reading gives "no overrides".
        assert back.guidance is None
        mission = Mission(**{**{f: getattr(mission, f) for f in mission.__struct_fields__},
                             "guidance": None})
    assert back == mission
    assert dump_mission_yaml(back) == text
    assert "!!" not in text


def test_dump_of_a_shipped_config_reads_back_equal() -> None:
    for config in sorted(MISSIONS.glob("*.yaml")):
        m = load_mission(config)
        assert load_mission_text(dump_mission_yaml(m), "x.yaml") == m


def test_local_waypoints_far_from_home_are_rejected() -> None:
    text = "frame: ned\naltitude_m: 5\nspeed_mps: 2\nwaypoints: [[0, 0], [150000, 10]]\n"
    assert problems_of(text) == (
        "m.yaml:4: waypoints[1].x: 150000 m is more than 100 km from home; a mission is local",
    )


def test_global_waypoints_far_apart_or_far_from_home_are_rejected() -> None:
    text = "frame: global\naltitude_m: 5\nspeed_mps: 2\nwaypoints: [[47.0, 8.5], [49.0, 8.5]]\n"
    (problem,) = problems_of(text)
    assert problem == (
        "m.yaml:4: waypoints[1]: 222 km from the first waypoint; a mission spans at most 100 km"
    )
    m = load_mission_text(
        "frame: global\naltitude_m: 5\nspeed_mps: 2\n"
        "waypoints: [[-33.9, 151.2], [-33.9, 151.21]]\n",
        "sydney.yaml",
    )
    with pytest.raises(ConfigError, match=r"waypoint 0 is \d+ km from home \(47.3977, 8.54559\)"):
        m.waypoints_enu_m(HOME)


def test_random_missions_round_trip_through_dump(tmp_path: Path) -> None:
    rng = np.random.default_rng(2024)
    for trial in range(40):
        n = int(rng.integers(2, 7))
        frame = [Frame.ENU, Frame.NED, Frame.GLOBAL][trial % 3]
        if frame is Frame.GLOBAL:
            lat = rng.uniform(-60, 60) + rng.uniform(-1e-3, 1e-3, n)
            lon = rng.uniform(-170, 170) + rng.uniform(-1e-3, 1e-3, n)
            xy = np.column_stack((lat, lon))
        else:
            xy = rng.uniform(-1e3, 1e3, (n, 2)) * 10.0 ** rng.integers(-3, 2)
        waypoints = tuple(
            Waypoint(
                x=float(x),
                y=float(y),
                turn_radius_m=None if rng.random() < 0.7 else 0.0,
            )
            for x, y in xy
        )
        guidance = GuidanceOverrides(
            k1=float(rng.uniform(0.01, 5)), k_avoid=float(10 ** rng.uniform(-8, 3))
        ) if trial % 2 else None
        mission = Mission(
            name=f"trial_{trial}",
            frame=frame,
            altitude_m=float(rng.uniform(1e-6, 120)),
            speed_mps=float(rng.uniform(1e-6, 20)),
            turn_radius_m=0.0,
            final_approach_m=float(rng.uniform(0, 5)),
            on_arrival=OnArrival.LAND if trial % 4 == 1 else OnArrival.HOLD,
            waypoints=waypoints,
            guidance=guidance,
        )
        path = tmp_path / f"trial_{trial}.yaml"
        path.write_text(dump_mission_yaml(mission))
        assert load_mission(path) == mission, path.read_text()


@pytest.mark.parametrize(
    ("source", "name"),
    [("my mission (v2).yaml", "my_mission__v2"), ("<mission>", "mission"), ("__.yaml", "mission")],
)
def test_missing_name_comes_from_the_file_stem_made_valid(source: str, name: str) -> None:
    text = "frame: enu\naltitude_m: 5\nspeed_mps: 2\nwaypoints: [[0, 0], [1, 1]]\n"
    assert load_mission_text(text, source).name == name
