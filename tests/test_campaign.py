"""``geoavoid campaign`` end to end, as subprocesses: a 20-scenario campaign on the batch
simulator, the same campaign again in another chunking, and one scenario replayed alone.

The three commands run at the same time (each is CPU-bound; the machine has 2 cores).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from geoavoid_mav.campaign.scenarios import ScenarioClass, generate_scenario
from geoavoid_mav.cli import main
from geoavoid_mav.files import load_mission, load_world

SEED = 7  # 15 feasible, 2 target_blocked, 3 gap_too_narrow among scenarios 0..19
N = 20
TIMEOUT_S = 900


def _geoavoid(*args: str) -> list[str]:
    return [sys.executable, "-m", "geoavoid_mav", *args]


def _shortest(seed: int, n: int) -> int:
    """The scenario with the shortest path: the quickest one to replay alone."""
    return min(range(n), key=lambda i: generate_scenario(seed, i).mission.reference_path()
               .length_m)


@dataclass(frozen=True)
class Runs:
    rc: int
    stdout: str
    stderr: str
    report: dict[str, Any]
    again: dict[str, Any]
    again_rc: int
    replay_index: int
    replay_rc: int
    replay_stdout: str
    replay_stderr: str
    replay_dir: Path
    out: Path


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Runs:
    root = tmp_path_factory.mktemp("campaign")
    out = root / "a" / "report.json"
    again = root / "b" / "report.json"
    replay_index = _shortest(SEED, N)
    replay_dir = root / "replay"
    commands = [
        _geoavoid("campaign", "--n", str(N), "--seed", str(SEED), "--jobs", "2",
                  "--chunk", "10", "--out", str(out)),
        _geoavoid("campaign", "--n", str(N), "--seed", str(SEED), "--jobs", "1",
                  "--out", str(again)),
        _geoavoid("campaign", "--seed", str(SEED), "--replay", str(replay_index),
                  "--out", str(replay_dir)),
    ]
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              cwd=root) for c in commands]
    try:
        outputs = [p.communicate(timeout=TIMEOUT_S) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return Runs(
        rc=procs[0].returncode, stdout=outputs[0][0], stderr=outputs[0][1],
        report=json.loads(out.read_text(encoding="utf-8")),
        again=json.loads(again.read_text(encoding="utf-8")), again_rc=procs[1].returncode,
        replay_index=replay_index, replay_rc=procs[2].returncode,
        replay_stdout=outputs[2][0], replay_stderr=outputs[2][1], replay_dir=replay_dir,
        out=out,
    )


def test_the_report_is_complete_and_its_counts_add_up(runs: Runs) -> None:
    r = runs.report
    assert runs.rc in (0, 1), runs.stderr
    assert runs.rc == (0 if r["passed"] else 1)
    counts = r["counts"]
    outcomes = ("success", "collision", "safe_stop", "timeout", "not_reached")
    assert counts["total"] == N == len(r["scenarios"])
    assert sum(counts[o] for o in outcomes) == N
    assert [s["index"] for s in r["scenarios"]] == list(range(N))
    by_class = counts["by_class"]
    assert sum(c["total"] for c in by_class.values()) == N
    for klass, c in by_class.items():
        assert sum(c[o] for o in outcomes) == c["total"]
        members = [s for s in r["scenarios"] if s["class"] == klass]
        assert c["total"] == len(members)
        assert c["as_expected"] == sum(s["outcome"] == c["expected"] for s in members)
    assert by_class["feasible"]["total"] == 15
    assert by_class["target_blocked"]["total"] == 2
    assert by_class["gap_too_narrow"]["total"] == 3
    for o in outcomes:
        assert counts[o] == sum(s["outcome"] == o for s in r["scenarios"])
    assert math.isclose(r["success_rate"], counts["success"] / N, abs_tol=1e-6)
    # Each scenario's outcome agrees with its summary.
    for s in r["scenarios"]:
        summary = s["summary"]
        assert (s["outcome"] == "collision") == summary["collided"]
        assert (s["outcome"] == "success") == summary["success"]
        clearance = min(o["min_distance_m"] - o["radius_m"] - summary["vehicle_radius_m"]
                        for o in summary["obstacles"])
        assert s["min_clearance_m"] == pytest.approx(clearance, abs=1e-4)
        assert "wall_time_s" not in summary
    # Most feasible flights are flown through (a regression in the stack would show here).
    assert by_class["feasible"]["success"] >= 12
    # The honest note on the simulator.
    assert r["simulator"]["sensor_noise_modelled"] is True
    assert r["timing"]["wall_time_s"] > 0
    assert r["timing"]["scenarios_per_s"] == pytest.approx(N / r["timing"]["wall_time_s"],
                                                           rel=1e-3)
    # Not a TTY: plain progress lines on stderr, the last one complete.
    assert f"campaign: {N}/{N} scenarios flown" in runs.stderr


def test_the_clearance_distribution_is_the_scenarios(runs: Runs) -> None:
    values = sorted(s["min_clearance_m"] for s in runs.report["scenarios"])
    dist = runs.report["clearance_m"]["all"]
    assert dist["count"] == N
    p = dist["percentiles_m"]
    assert p["p0"] == pytest.approx(values[0], abs=1e-4)
    assert p["p100"] == pytest.approx(values[-1], abs=1e-4)
    ordered = [p[k] for k in ("p0", "p1", "p5", "p10", "p25", "p50", "p75", "p90", "p95",
                              "p99", "p100")]
    assert ordered == sorted(ordered)
    hist = dist["histogram"]
    assert sum(hist["counts"]) == N
    assert len(hist["counts"]) == len(hist["edges_m"]) - 1
    per_class = sum(runs.report["clearance_m"][k.value]["count"] for k in ScenarioClass)
    assert per_class == N


def test_every_failure_is_listed_with_a_replay_that_exists(runs: Runs) -> None:
    r = runs.report
    unexpected = [s for s in r["scenarios"]
                  if s["outcome"] != ("success" if s["class"] == "feasible" else "safe_stop")]
    assert [f["index"] for f in r["failures"]] == [s["index"] for s in unexpected]
    for f in r["failures"]:
        assert f["reason"] in ("collision", "timeout", "not_reached", "safe_stop", "reached")
        assert f["replay"] == f"geoavoid campaign --seed {SEED} --replay {f['index']}"
        parts = f["sim"].split()
        assert parts[:2] == ["geoavoid", "sim"]
        mission, world = Path(parts[2]), Path(parts[4])
        assert parts[3] == "--world"
        assert parts[5:] == ["--seed", str(f["seed"])]
        scenario = generate_scenario(SEED, f["index"])
        assert load_mission(mission) == scenario.mission
        assert load_world(world) == scenario.world
        assert f"scenario {f['index']} ({f['class']}): {f['reason']}" in runs.stdout
        diagnosis = f["diagnosis"]
        assert diagnosis["mechanism"].startswith("collision") == (f["reason"] == "collision")
        assert diagnosis["distance_to_target_m"] == pytest.approx(f["arrival_error_m"],
                                                                  abs=1e-3)
    mechanisms = r["failure_mechanisms"]
    assert sum(sum(m.values()) for m in mechanisms.values()) == len(r["failures"])


def test_infeasible_by_design_scenarios_end_without_collision(runs: Runs) -> None:
    infeasible = [s for s in runs.report["scenarios"] if s["class"] != "feasible"]
    assert len(infeasible) == 5
    for s in infeasible:
        assert s["outcome"] != "collision", s
        assert not s["summary"]["collided"]
        assert not s["summary"]["reached_target"]
        assert s["min_clearance_m"] > 0.0


def test_the_same_seed_gives_the_same_report_in_another_chunking(runs: Runs) -> None:
    a = {k: v for k, v in runs.report.items() if k != "timing"}
    b = {k: v for k, v in runs.again.items() if k != "timing"}
    # Failures' "sim" lines name each run's own files.
    for report in (a, b):
        for f in report["failures"]:
            f.pop("sim")
    assert a == b
    assert runs.again_rc == runs.rc
    assert runs.report["timing"]["chunk"] == 10
    assert runs.again["timing"]["chunk"] == N


def test_a_replay_flies_the_campaign_scenario_alone(runs: Runs) -> None:
    index = runs.replay_index
    in_campaign = runs.report["scenarios"][index]
    replayed = json.loads(runs.replay_stdout)
    on_disk = json.loads((runs.replay_dir / "summary.json").read_text(encoding="utf-8"))
    assert replayed == on_disk
    ident = replayed.pop("scenario")
    assert ident["index"] == index
    assert ident["seed"] == in_campaign["seed"]
    assert ident["outcome"] == in_campaign["outcome"]
    assert replayed == in_campaign["summary"]
    expected_ok = ident["outcome"] == ident["expected"]
    assert runs.replay_rc == (0 if expected_ok else 1)
    mission = runs.replay_dir / "mission.yaml"
    world = runs.replay_dir / "world.yaml"
    assert (f"geoavoid sim {mission} --world {world} --seed {in_campaign['seed']}"
            in runs.replay_stderr)
    assert load_mission(mission) == generate_scenario(SEED, index).mission


def test_bad_flags_exit_2_naming_the_flag(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    for args, flag in ((("--n", "0", "--seed", "1"), "--n"),
                       (("--n", "3", "--seed", "1", "--jobs", "0"), "--jobs"),
                       (("--n", "3", "--seed", "1", "--chunk", "0"), "--chunk"),
                       (("--n", "3", "--seed", "-4"), "--seed"),
                       (("--seed", "1"), "--n"),
                       (("--seed", "1", "--replay", "-1"), "--replay")):
        assert main(["campaign", *args]) == 2, args
        assert flag in capsys.readouterr().err
    assert not (tmp_path / "geoavoid-campaign").exists()
