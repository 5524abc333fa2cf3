"""`geoavoid sim --model kinematic` and `geoavoid demo` as real subprocesses over real files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.tools.contract import SPEC_KEYS
from tests.tools.processes import finish
from tests.tools.processes import popen_geoavoid as geoavoid


def write_files(tmp_path: Path, obstacle: str) -> tuple[Path, Path]:
    mission = tmp_path / "short.yaml"
    mission.write_text(
        "name: short_line\nframe: enu\naltitude_m: 5.0\nspeed_mps: 2.0\n"
        "waypoints:\n  - [0.0, 0.0]\n  - [6.0, 0.0]\n",
        encoding="utf-8",
    )
    world = tmp_path / "world.yaml"
    world.write_text(
        "home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}\n"
        "start: {x: 0.0, y: 0.0, yaw_deg: 0.0}\n"
        f"obstacles:\n  - {obstacle}\n",
        encoding="utf-8",
    )
    return mission, world


def test_sim_kinematic_writes_the_summary_and_succeeds(tmp_path: Path) -> None:
    mission, world = write_files(tmp_path, "{id: P, x: 3.0, y: -0.3, radius_m: 0.5}")
    out = tmp_path / "out"
    code, stdout, err = finish(
        geoavoid("sim", str(mission), "--world", str(world), "--model", "kinematic",
                 "--out", str(out), "--seed", "3", "--no-rrd", cwd=tmp_path)
    )
    assert code == 0, err
    data = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert json.loads(stdout) == data
    assert list(data) == SPEC_KEYS
    assert data["mission"] == "short_line"
    assert data["success"] is True
    assert data["reached_target"] is True
    assert data["collided"] is False
    assert data["arrival_error_m"] <= 0.05
    (obstacle,) = data["obstacles"]
    assert obstacle["side"] == "left"  # P is 0.3 m right of the path
    assert obstacle["min_distance_m"] >= 0.5 + 0.55 - 1e-3  # default margin: R = 1.05 m
    assert [e["obstacle"] for e in data["avoidance_episodes"]] == ["P"]
    assert 0.0 < data["wall_time_s"] <= data["total_wall_time_s"]
    assert data["flight_time_s"] > 3.0


def test_sim_target_inside_an_obstacle_fails_without_collision(tmp_path: Path) -> None:
    mission, world = write_files(tmp_path, "{id: B, x: 6.0, y: 0.3, radius_m: 0.8}")
    code, stdout, err = finish(
        geoavoid("sim", str(mission), "--world", str(world), "--model", "kinematic",
                 "--out", str(tmp_path / "out"), cwd=tmp_path)
    )
    assert code == 1, err
    data = json.loads(stdout)
    assert data["reached_target"] is False
    assert data["collided"] is False
    assert data["success"] is False
    # It stopped (BLOCKED) within D_active of B instead of flying into it.
    assert 0.8 + 0.55 <= data["obstacles"][0]["min_distance_m"] <= 3.0 + 0.01
    assert data["flight_time_s"] < 10.0


def test_sim_default_out_dir_and_bad_input(tmp_path: Path) -> None:
    mission, world = write_files(tmp_path, "{id: P, x: 3.0, y: 3.0, radius_m: 0.5}")
    code, _, err = finish(
        geoavoid("sim", str(mission), "--world", str(world), "--model", "kinematic", cwd=tmp_path)
    )
    assert code == 0, err
    assert (tmp_path / "geoavoid-sim" / "short_line" / "summary.json").is_file()
    code, _, err = finish(
        geoavoid("sim", str(mission), "--world", str(world), "--model", "kinematic",
                 "--realtime", cwd=tmp_path)
    )
    assert code == 2
    assert "--realtime" in err
    broken = tmp_path / "broken.yaml"
    broken.write_text("home: {lat: 47.0, lon: 8.0, alt_m: 1.0}\nstart: {x: 0.0}\n", "utf-8")
    code, _, err = finish(geoavoid("sim", str(mission), "--world", str(broken), cwd=tmp_path))
    assert code == 2
    assert "start" in err


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> dict[int, tuple[int, str, Path]]:
    # Both examples at once: two processes for two cores.
    dirs = {n: tmp_path_factory.mktemp(f"demo{n}") for n in (1, 2)}
    processes = {
        n: geoavoid("demo", "--example", str(n), "--model", "kinematic", cwd=dirs[n])
        for n in (1, 2)
    }
    results = {}
    for n, process in processes.items():
        code, out, err = finish(process)
        assert code == 0, err
        results[n] = (code, out, dirs[n])
    return results


@pytest.mark.parametrize(("example", "t2_s"), [(1, 2.4), (2, 5.6)])
def test_demo_with_the_default_margin(demos, example: int, t2_s: float) -> None:
    code, out, cwd = demos[example]
    data = json.loads((cwd / "geoavoid-demo" / "summary.json").read_text(encoding="utf-8"))
    assert code == 0
    assert data["mission"] == f"paper_example{example}"
    assert data["success"] is True
    sides = {o["id"]: o["side"] for o in data["obstacles"]}
    assert sides == {"O1": "left", "O2": "right"}
    for obstacle in data["obstacles"]:
        # R = R_ob + R_mc + 0.2 m = 1.55 m, ridden but never entered.
        assert 1.55 - 1e-3 <= obstacle["min_distance_m"] <= 1.6
    episodes = data["avoidance_episodes"]
    assert [(e["obstacle"], e["side"]) for e in episodes] == [("O1", "left"), ("O2", "right")]
    assert abs(episodes[0]["t_start_s"] - t2_s) <= 0.5
    assert data["arrival_error_m"] <= 0.05
    # The printed table puts the flight next to the paper's figures.
    assert "first avoidance activation t2 [s]" in out
    assert f"{t2_s}" in out
