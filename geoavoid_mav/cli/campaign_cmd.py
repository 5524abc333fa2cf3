"""``geoavoid campaign --n N --seed S``: the safety campaign on the batch simulator.

``--n N --seed S`` flies scenarios 0..N-1 (geoavoid_mav.campaign.scenarios) in ``--jobs``
processes (``--executor dask``: on a Dask cluster, the scheduler at ``--address`` or a
LocalCluster), writes the JSON report (``--out``, default ./geoavoid-campaign/report.json) and
the mission/world files of every scenario that did not end as expected (next to the report, in
failures/scenario-<i>/), and exits 0 when there was no collision and every feasible scenario
succeeded, else 1 (the report is written either way); 3 when the Dask scheduler cannot be
reached.

``--seed S --replay I`` flies scenario I alone: writes its mission.yaml and world.yaml
(``--out DIR``, default ./geoavoid-campaign/scenario-<I>/), flies them as read back from the
files on the same batch simulator, writes DIR/summary.json, prints it, and prints on stderr the
``geoavoid sim`` line that flies the same files on the full stack. Exit 0 when the scenario
ended as its class expects, else 1.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from geoavoid_mav.campaign.report import build_report, sim_command, write_report
from geoavoid_mav.campaign.runner import (
    Executor,
    Progress,
    ScenarioResult,
    default_chunk,
    default_jobs,
    fly_scenarios,
    run_scenarios,
)
from geoavoid_mav.campaign.scenarios import (
    CampaignScenario,
    generate_scenario,
    write_scenario_files,
)
from geoavoid_mav.errors import ConfigError, ExitCode
from geoavoid_mav.files import load_mission, load_world
from geoavoid_mav.util.paths import check_output_dir

DEFAULT_ROOT = Path("geoavoid-campaign")
MAX_N = 1_000_000


def _check_seed(seed: int) -> None:
    if not 0 <= seed < 2**63:
        raise ConfigError(f"--seed: expected an integer in [0, 2^63), got {seed}")


def _replay(args: argparse.Namespace) -> int:
    index = int(args.replay)
    if index < 0:
        raise ConfigError(f"--replay: expected a scenario index >= 0, got {index}")
    scenario = generate_scenario(args.seed, index)
    out_dir = Path(args.out) if args.out is not None else DEFAULT_ROOT / f"scenario-{index}"
    check_output_dir(out_dir, f"--out {out_dir}")
    mission_path, world_path = write_scenario_files(scenario, out_dir)
    # Fly what the files say, so the replay is the files' flight and not the generator's.
    from_files = CampaignScenario(
        scenario.index, scenario.campaign_seed, scenario.seed, scenario.scenario_class,
        scenario.shape, load_mission(mission_path), load_world(world_path),
    )
    (result,) = fly_scenarios([from_files])
    text = json.dumps({"scenario": _identity(result), **result.summary}, indent=2) + "\n"
    (out_dir / "summary.json").write_text(text, encoding="utf-8")
    print(text, end="")
    print(f"full stack: {sim_command(mission_path, world_path, scenario.seed)}",
          file=sys.stderr)
    return int(ExitCode.OK if result.as_expected else ExitCode.FAILED)


def _identity(result: ScenarioResult) -> dict[str, object]:
    return {
        "index": result.index, "seed": result.seed, "class": result.scenario_class.value,
        "shape": result.shape, "expected": result.expected.value,
        "outcome": result.outcome.value, "stop_cause": result.stop_cause,
        "min_clearance_m": result.min_clearance_m,
    }


def _campaign(args: argparse.Namespace) -> int:
    started = time.monotonic()
    n = int(args.n)
    if not 1 <= n <= MAX_N:
        raise ConfigError(f"--n: expected 1 to {MAX_N} scenarios, got {n}")
    jobs = default_jobs() if args.jobs is None else int(args.jobs)
    if jobs < 1:
        raise ConfigError(f"--jobs: expected at least 1 process, got {jobs}")
    chunk = default_chunk(n, jobs) if args.chunk is None else int(args.chunk)
    out = Path(args.out) if args.out is not None else DEFAULT_ROOT / "report.json"
    # Before the campaign flies: the report (and the failures beside it) must be writable.
    if out.is_dir():
        raise ConfigError(f"--out {out}: is a directory, expected the report's file name")
    check_output_dir(out.parent, f"--out {out}")
    progress = Progress(n)
    results = run_scenarios(args.seed, n, jobs=jobs, chunk=chunk, on_progress=progress.update,
                            executor=Executor(args.executor), address=args.address)
    failure_files = {
        r.index: write_scenario_files(generate_scenario(args.seed, r.index),
                                      out.parent / "failures" / f"scenario-{r.index}")
        for r in results if not r.as_expected
    }
    report = build_report(results, n=n, seed=args.seed, jobs=jobs, chunk=chunk,
                          wall_time_s=time.monotonic() - started, failure_files=failure_files)
    write_report(report, out)
    counts = report["counts"]
    print(
        f"campaign seed {args.seed}: {counts['total']} scenarios, {counts['success']} success, "
        f"{counts['collision']} collision, {counts['safe_stop']} safe stop, "
        f"{counts['timeout']} timeout, {counts['not_reached']} not reached; "
        f"{len(report['failures'])} not as expected; report {out}"
    )
    for failure in report["failures"]:
        print(f"  scenario {failure['index']} ({failure['class']}): {failure['reason']}; "
              f"replay: {failure['replay']}")
    return int(ExitCode.OK if report["passed"] else ExitCode.FAILED)


def _run(args: argparse.Namespace) -> int:
    _check_seed(int(args.seed))
    if args.replay is not None:
        return _replay(args)
    if args.n is None:
        raise ConfigError("--n: required unless --replay is given")
    return _campaign(args)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``campaign``."""
    parser = subparsers.add_parser(
        "campaign",
        help="the safety campaign: N random scenarios on the batch simulator; JSON report",
        description=(
            "Fly N random scenarios (straight and filleted 20-40 m paths, 1-6 cylinders, wind "
            "up to 3 m/s; 20 % infeasible by design) on the batch simulator in parallel and "
            "write a JSON report. Exit 0 when no scenario collided and every feasible one "
            "succeeded, else 1; 2 for bad input. --replay I flies scenario I alone."
        ),
    )
    parser.add_argument("--n", type=int, metavar="N", help="number of scenarios")
    parser.add_argument("--seed", type=int, required=True, metavar="S", help="campaign seed")
    parser.add_argument("--jobs", type=int, metavar="J",
                        help="worker processes (default: the usable cores)")
    parser.add_argument("--chunk", type=int, metavar="K",
                        help="scenarios per batch run (default: N / J, at most 4000)")
    parser.add_argument(
        "--out", metavar="PATH",
        help=("report file (default ./geoavoid-campaign/report.json); with --replay the "
              "scenario's directory (default ./geoavoid-campaign/scenario-<I>)"),
    )
    parser.add_argument(
        "--executor", choices=[e.value for e in Executor], default=Executor.LOCAL.value,
        help=("where the chunks run: local worker processes (default), dask (Dask "
              "distributed: the scheduler at --address, else a LocalCluster of --jobs "
              "workers; the 'cluster' extra), ray (not supported)"),
    )
    parser.add_argument("--address", metavar="URL",
                        help="Dask scheduler, e.g. tcp://10.0.0.5:8786 (with --executor dask)")
    parser.add_argument("--replay", type=int, metavar="I",
                        help="fly scenario I of campaign S alone and write its files")
    parser.set_defaults(func=_run)
