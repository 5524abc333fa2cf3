"""World files: the shipped paper worlds, defaults, and broken worlds naming their field."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.files import (
    Home,
    Obstacle,
    Sensor,
    Start,
    Wind,
    World,
    load_world,
    load_world_text,
)

REPO = Path(__file__).resolve().parents[1]
WORLDS = REPO / "configs" / "worlds"
BAD = REPO / "tests" / "data" / "bad_worlds"


def test_paper_example1_world() -> None:
    w = load_world(WORLDS / "paper_example1.yaml")
    assert w == World(
        home=Home(lat=47.397742, lon=8.545594, alt_m=488.0),
        start=Start(x=0.0, y=0.0, yaw_deg=35.54),
        obstacles=(
            Obstacle(id="O1", x=6.5, y=4.0, radius_m=1.0),
            Obstacle(id="O2", x=11.0, y=8.5, radius_m=1.0),
        ),
        wind=Wind(),
        sensor=Sensor(sectors=72, max_range_m=5.0, rate_hz=10.0, noise_std_m=0.0),
    )
    assert w.start.psi_rad == pytest.approx(math.radians(35.54))
    assert w.seed is None


def test_paper_example2_world() -> None:
    w = load_world(WORLDS / "paper_example2.yaml")
    assert (w.start.x, w.start.y, w.start.yaw_deg) == (-5.0, 1.0, 0.0)
    assert [(o.id, o.x, o.y, o.radius_m) for o in w.obstacles] == [
        ("O1", 5.0, 8.0, 1.0),
        ("O2", 7.0, 14.0, 1.0),
    ]
    assert w.home == load_world(WORLDS / "paper_example1.yaml").home


def test_defaults_and_optional_fields() -> None:
    text = (
        "home: {lat: -33.9, lon: 151.2, alt_m: 20}\n"
        "start: {x: 1, y: 2}\n"
        "obstacles:\n"
        "  - {id: bus, x: 10, y: 0, radius_m: 2.5, vx: -1.5, vy: 0.25}\n"
        "sensor: {sectors: 36, dropout: 0.1, distance_sensor: true, min_range_m: 0}\n"
        "seed: 42\n"
    )
    w = load_world_text(text, "w.yaml")
    assert w.start == Start(x=1.0, y=2.0, yaw_deg=0.0)
    assert w.obstacles[0] == Obstacle(id="bus", x=10.0, y=0.0, radius_m=2.5, vx=-1.5, vy=0.25)
    assert w.sensor == Sensor(
        sectors=36, max_range_m=5.0, min_range_m=0.0, rate_hz=10.0, dropout=0.1,
        distance_sensor=True,
    )
    assert w.wind == Wind(speed_mps=0.0, from_deg=0.0, gust_mps=0.0)
    assert w.seed == 42


def test_start_heading_is_wrapped() -> None:
    assert Start(x=0, y=0, yaw_deg=270.0).psi_rad == pytest.approx(-math.pi / 2)
    assert Start(x=0, y=0, yaw_deg=-180.0).psi_rad == pytest.approx(math.pi)


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        (
            "duplicate_id.yaml",
            ["duplicate_id.yaml:6: obstacles[2].id: duplicate obstacle id 'O1' "
             "(already used by obstacles[0])"],
        ),
        ("negative_radius.yaml", ["negative_radius.yaml:7: obstacles[0].radius_m: must be > 0"]),
        (
            "unknown_key.yaml",
            ["unknown_key.yaml:5: sensor.noise_stddev_m: unknown key 'noise_stddev_m'; "
             "did you mean 'noise_std_m'?"],
        ),
        (
            "bad_sensor.yaml",
            [
                "bad_sensor.yaml:4: sensor.sectors: must be <= 72, got 100",
                "bad_sensor.yaml:7: sensor.dropout: must be <= 1, got 1.5",
                "bad_sensor.yaml:8: sensor.distance_sensor: expected true or false, got 'maybe'",
            ],
        ),
        ("missing_home.yaml", ["missing_home.yaml:1: home: required, but missing"]),
    ],
)
def test_bad_worlds_name_the_field_and_line(
    name: str, expected: list[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(BAD)
    with pytest.raises(ConfigError) as info:
        load_world(name)
    assert len(info.value.problems) == len(expected), info.value.problems
    for got, want in zip(info.value.problems, expected, strict=True):
        assert got.startswith(want), got


def test_every_bad_world_is_covered() -> None:
    assert {p.name for p in BAD.glob("*.yaml")} == {
        "duplicate_id.yaml", "negative_radius.yaml", "unknown_key.yaml", "bad_sensor.yaml",
        "missing_home.yaml",
    }


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("sensor: {min_range_m: 5, max_range_m: 5}", "w.yaml:3: sensor.min_range_m: must be below"),
        ("home: {lat: 91, lon: 0, alt_m: 0}", "w.yaml:3: home.lat: must be <= 90, got 91"),
        ("home: {lat: 0, lon: -181, alt_m: 0}", "w.yaml:3: home.lon: must be >= -180, got -181"),
        ("wind: {speed_mps: -1}", "w.yaml:3: wind.speed_mps: must be >= 0, got -1"),
        ("seed: -1", "w.yaml:3: seed: must be >= 0, got -1"),
        ("sensor: {rate_hz: 0}", "w.yaml:3: sensor.rate_hz: must be > 0, got 0"),
        ("obstacles: [{id: 'a b', x: 0, y: 0, radius_m: 1}]", "w.yaml:3: obstacles[0].id: 'a b'"),
        ("obstacles: [{x: 0, y: 0, radius_m: 1}]", "w.yaml:3: obstacles[0].id: required"),
    ],
)
def test_world_value_checks(line: str, expected: str) -> None:
    lines = ["home: {lat: 47.4, lon: 8.5, alt_m: 488}", "start: {x: 0, y: 0}"]
    if line.startswith("home:"):
        lines[0] = "# home below"
    text = "\n".join([*lines, line]) + "\n"
    with pytest.raises(ConfigError) as info:
        load_world_text(text, "w.yaml")
    assert len(info.value.problems) == 1, info.value.problems
    assert info.value.problems[0].startswith(expected), info.value.problems
