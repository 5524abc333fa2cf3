"""``geoavoid mission validate FILE`` run as a subprocess of the real console script.

Each broken file in tests/data/bad_missions must give exit code 2, a message naming the exact
field path and line, and no traceback; the shipped paper configs must validate with exit 0.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from geoavoid_mav.files import MAX_FILE_BYTES

REPO = Path(__file__).resolve().parents[1]
BAD = REPO / "tests" / "data" / "bad_missions"
GEOAVOID = Path(sys.executable).with_name("geoavoid")

# file -> problem lines expected on stderr (each "<file>:<line>: <field path>: <message start>").
EXPECTED: dict[str, list[str]] = {
    "missing_frame.yaml": ["missing_frame.yaml:2: frame: required, but missing"],
    "one_waypoint.yaml": ["one_waypoint.yaml:5: waypoints: needs at least 2 entries, got 1"],
    "negative_speed.yaml": ["negative_speed.yaml:4: speed_mps: must be > 0, got -2.0"],
    "fillet_too_big.yaml": [
        "fillet_too_big.yaml:12: waypoints[3].turn_radius_m: fillet radius 30 m at a 18.9 "
        "degree turn needs 4.981 m of straight line, but the segment between waypoints 2 and 3 "
        "is 5.300 m long"
    ],
    "unknown_key.yaml": [
        "unknown_key.yaml:5: turn_raduis_m: unknown key 'turn_raduis_m'; "
        "did you mean 'turn_radius_m'?"
    ],
    "wrong_type_x.yaml": ["wrong_type_x.yaml:8: waypoints[2].x: expected a number, got 'abc'"],
    # The wording after the position is PyYAML's (or libyaml's).
    "syntax_error.yaml": ["syntax_error.yaml:7: YAML syntax error (column 5): "],
    "python_tag.yaml": [
        "python_tag.yaml:3: altitude_m: YAML tag !!python/object/apply:os.system is not allowed"
    ],
    "empty.yaml": ["empty.yaml: the mission file is empty"],
    "global_lat_95.yaml": [
        "global_lat_95.yaml:7: waypoints[1].x: latitude must be in [-90, 90] degrees, got 95"
    ],
    "bad_frame.yaml": [
        "bad_frame.yaml:2: frame: expected one of enu, ned, global, got 'ENU-local'"
    ],
    "duplicate_key.yaml": [
        "duplicate_key.yaml:5: speed_mps: duplicate key (first given on line 4)"
    ],
    "repeated_waypoint.yaml": [
        "repeated_waypoint.yaml:8: waypoints[2]: is the same point as waypoint 1"
    ],
    "top_level_list.yaml": [
        "top_level_list.yaml:1: expected a mapping of keys at the top level, got a list"
    ],
    "many_problems.yaml": [
        "many_problems.yaml: 8 problems in the mission file",
        "many_problems.yaml:3: altitude_m: must be <= 120, got 150.0",
        "many_problems.yaml:4: speed_mps: must be <= 20, got 25.0",
        "many_problems.yaml:5: final_approach_m: must be >= 0, got -1.0",
        "many_problems.yaml:6: on_arrival: expected one of hold, land, got 'crash'",
        "many_problems.yaml:9: waypoints[1]: expected [x, y] or {x: .., y: .., "
        "turn_radius_m: ..}, got a list of 3 items",
        "many_problems.yaml:10: waypoints[2].y: expected a finite number, got nan",
        "many_problems.yaml:12: guidance.k1: must be > 0, got 0.0",
        "many_problems.yaml:13: guidance.k_avoidance: unknown key 'k_avoidance'; "
        "did you mean 'k_avoid'?",
    ],
    "huge.yaml": [f"huge.yaml: the mission file is larger than {MAX_FILE_BYTES} bytes"],
}


def _geoavoid() -> str:
    if GEOAVOID.exists():
        return str(GEOAVOID)
    found = shutil.which("geoavoid")
    if found is None:
        pytest.fail("the geoavoid console script is not installed (pip install -e .)")
    return found


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bad files copied next to a generated huge one; commands run with this as cwd."""
    work = tmp_path_factory.mktemp("bad_missions")
    for source in BAD.glob("*.yaml"):
        shutil.copy(source, work / source.name)
    # A valid mission padded with a comment to just over 1 MiB.
    body = (REPO / "configs" / "missions" / "paper_example1.yaml").read_text()
    (work / "huge.yaml").write_text(body + "#" * (MAX_FILE_BYTES - len(body)) + "\n")
    return work


@pytest.fixture(scope="module")
def runs(workdir: Path) -> dict[str, subprocess.CompletedProcess[str]]:
    """Every validate run, a few at a time (each is a fresh interpreter), keyed by file name."""

    def run(name: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [_geoavoid(), "mission", "validate", name],
            cwd=workdir,
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )

    with ThreadPoolExecutor(max_workers=4) as pool:
        return dict(zip(sorted(EXPECTED), pool.map(run, sorted(EXPECTED)), strict=True))


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bad_mission_exits_2_naming_field_and_line(
    name: str, runs: dict[str, subprocess.CompletedProcess[str]]
) -> None:
    result = runs[name]
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    # One problem: one line "geoavoid: <problem>"; several: a headline and one indented each.
    expected = EXPECTED[name]
    if len(expected) == 1:
        assert len(lines) == 1, result.stderr
        assert lines[0].startswith("geoavoid: " + expected[0]), result.stderr
    else:
        assert lines[0] == "geoavoid: " + expected[0]
        assert len(lines) == len(expected)
        for got, want in zip(lines[1:], expected[1:], strict=True):
            assert got == "  " + want


def test_python_tag_constructs_nothing(
    workdir: Path, runs: dict[str, subprocess.CompletedProcess[str]]
) -> None:
    assert runs["python_tag.yaml"].returncode == 2
    assert not (workdir / "geoavoid-python-tag-ran").exists()


def test_every_bad_file_is_covered() -> None:
    on_disk = {path.name for path in BAD.glob("*.yaml")}
    assert on_disk == set(EXPECTED) - {"huge.yaml"}


@pytest.mark.parametrize(
    ("config", "summary"),
    [
        ("paper_example1.yaml", "ok (2 waypoints, path 25.81 m)"),
        ("paper_example2.yaml", "ok (5 waypoints, path 32.17 m)"),
    ],
)
def test_shipped_missions_validate(config: str, summary: str) -> None:
    path = REPO / "configs" / "missions" / config
    result = subprocess.run(
        [_geoavoid(), "mission", "validate", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout == f"{path}: {summary}\n"
    assert result.stderr == ""


def test_missing_file_is_bad_input(tmp_path: Path) -> None:
    result = subprocess.run(
        [_geoavoid(), "mission", "validate", str(tmp_path / "nope.yaml")],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 2
    assert result.stderr == f"geoavoid: {tmp_path / 'nope.yaml'}: no such mission file\n"
