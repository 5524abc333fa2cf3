"""``geoavoid demo [--example 1|2]``: the paper's example, no other argument.

Flies configs/missions/paper_exampleN.yaml in configs/worlds/paper_exampleN.yaml with the
service's default guidance (R_safe = R_mc + 0.2 m) and the mission's gains, writes
./geoavoid-demo/summary.json, prints it and a table next to the paper's figures. By default on
the full stack (``geoavoid sim --model full``: SITL and service over MAVLink, also
report.png and flight.rrd); ``--model kinematic`` flies the unicycle of Eq. (5) in one process.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from geoavoid_mav.errors import ExitCode
from geoavoid_mav.sim.run import SimResult, example_files, run_kinematic

if TYPE_CHECKING:
    from geoavoid_mav.sim.fullstack import FullStackResult

OUT_DIR = Path("geoavoid-demo")

# What the paper reports (Section 5.2): first activation t2, and the sides of Fig. 7/8.
PAPER_FIGURES: dict[int, dict[str, object]] = {
    1: {"t2_s": 2.4, "sides": {"O1": "left", "O2": "right"}},
    2: {"t2_s": 5.6, "sides": {"O1": "left", "O2": "right"}},
}


def results_table(example: int, result: SimResult | FullStackResult) -> str:
    """A small plain-text table: this flight next to the paper's figures."""
    paper = PAPER_FIGURES[example]
    summary = result.summary
    r_safe = result.scenario.params.r_safe_m
    lines = [f"paper example {example}: this flight vs the paper", ""]
    lines.append(f"{'quantity':<34}{'this flight':>14}{'paper':>12}")
    first = min((e.t_start_s for e in summary.avoidance_episodes), default=float("nan"))
    lines.append(f"{'first avoidance activation t2 [s]':<34}{first:>14.2f}{paper['t2_s']:>12}")
    sides: dict[str, str] = paper["sides"]  # type: ignore[assignment]
    for obstacle in summary.obstacles:
        r = obstacle.radius_m + r_safe
        lines.append(
            f"{'side of ' + obstacle.id:<34}{obstacle.side:>14}{sides.get(obstacle.id, '-'):>12}"
        )
        lines.append(
            f"{'min D_t to ' + obstacle.id + f' (R = {r:.2f} m)':<34}"
            f"{obstacle.min_distance_m:>14.3f}{'>= R':>12}"
        )
    lines.append(f"{'avoidance episodes':<34}{len(summary.avoidance_episodes):>14}{2:>12}")
    lines.append(f"{'arrival error [m]':<34}{summary.arrival_error_m:>14.3f}{'-':>12}")
    lines.append(f"{'flight time [s]':<34}{summary.flight_time_s:>14.2f}{'-':>12}")
    lines.append(f"{'path length [m]':<34}{summary.path_length_m:>14.2f}{'-':>12}")
    return "\n".join(lines) + "\n"


def _run(args: argparse.Namespace) -> int:
    started = time.monotonic()
    mission, world = example_files(args.example)
    result: SimResult | FullStackResult
    if getattr(args, "model", "kinematic") == "full":
        result = run_full_demo(mission, world, started)
    else:
        result = run_kinematic(mission, world, OUT_DIR, t_command_start=started)
    print(result.summary.to_json(), end="")
    print()
    print(results_table(args.example, result), end="")
    return int(ExitCode.OK if result.summary.success else ExitCode.FAILED)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``demo``."""
    parser = subparsers.add_parser(
        "demo",
        help="fly the paper's example (full stack by default); writes ./geoavoid-demo/",
        description=(
            "Fly the paper's example 1 or 2 with the service's default guidance, write "
            "./geoavoid-demo/summary.json, print it and a table of results next to the "
            "paper's figures. Exit 0 on success, 1 otherwise."
        ),
    )
    parser.add_argument(
        "--example", type=int, choices=(1, 2), default=1, help="which example (default 1)"
    )
    add_model_option(parser)
    parser.set_defaults(func=_run)


# --------------------------------------------------------------------------- full model (H9)
# The demo on the full stack (geoavoid_mav/sim/fullstack.py), as ``geoavoid sim --model full``.


def add_model_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--model",
        choices=("full", "kinematic"),
        default="full",
        help=(
            "full (default): SITL and service as processes over MAVLink/UDP, px4 personality; "
            "kinematic: the unicycle of Eq. (5) in one process"
        ),
    )


def run_full_demo(mission: Path, world: Path, started: float) -> FullStackResult:
    """The example on the full stack into ./geoavoid-demo/ (PX4 personality, lockstep)."""
    from geoavoid_mav.sim.fullstack import FullStackOptions, run_fullstack  # noqa: PLC0415

    options = FullStackOptions(mission_path=mission, world_path=world, out_dir=OUT_DIR)
    result = run_fullstack(options, t_command_start=started)
    print(f"report: {result.report_path}, recording: {result.rrd_path}", file=sys.stderr)
    return result
