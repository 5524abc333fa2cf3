"""``geoavoid demo [--example 1|2]``: the paper's example, kinematic model, no other argument.

Flies configs/missions/paper_exampleN.yaml in configs/worlds/paper_exampleN.yaml with the
service's default guidance (R_safe = R_mc + 0.2 m) and the mission's gains, writes
./geoavoid-demo/summary.json, prints it and a table next to the paper's figures.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from geoavoid_mav.errors import ExitCode
from geoavoid_mav.sim.run import SimResult, example_files, run_kinematic

OUT_DIR = Path("geoavoid-demo")

# What the paper reports (Section 5.2): first activation t2, and the sides of Fig. 7/8.
PAPER_FIGURES: dict[int, dict[str, object]] = {
    1: {"t2_s": 2.4, "sides": {"O1": "left", "O2": "right"}},
    2: {"t2_s": 5.6, "sides": {"O1": "left", "O2": "right"}},
}


def results_table(example: int, result: SimResult) -> str:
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
    result = run_kinematic(mission, world, OUT_DIR, t_command_start=started)
    print(result.summary.to_json(), end="")
    print()
    print(results_table(args.example, result), end="")
    return int(ExitCode.OK if result.summary.success else ExitCode.FAILED)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``demo``."""
    parser = subparsers.add_parser(
        "demo",
        help="fly the paper's example (kinematic model); writes ./geoavoid-demo/",
        description=(
            "Fly the paper's example 1 or 2 on the kinematic model with the service's default "
            "guidance, write ./geoavoid-demo/summary.json, print it and a table of results "
            "next to the paper's figures. Exit 0 on success, 1 otherwise."
        ),
    )
    parser.add_argument(
        "--example", type=int, choices=(1, 2), default=1, help="which example (default 1)"
    )
    parser.set_defaults(func=_run)
