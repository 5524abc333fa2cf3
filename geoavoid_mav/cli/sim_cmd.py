"""``geoavoid sim MISSION --world WORLD ...``: one whole simulated flight, scored in summary.json.

``--model full`` (the default) flies the real stack: ``geoavoid sitl`` and ``geoavoid serve`` as
separate processes over UDP loopback, the mission uploaded and started over MAVLink
(geoavoid_mav/sim/fullstack.py); ``--model kinematic`` flies the guidance core on the unicycle
of Eq. 5 in one process, no MAVLink. Prints summary.json and exits 0 when the flight
succeeded, 1 when it did not.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from geoavoid_mav.errors import ConfigError, ExitCode
from geoavoid_mav.sim.run import DEFAULT_GUIDANCE, GUIDANCE_SETS, guidance_base, run_kinematic
from geoavoid_mav.util.paths import check_output_dir
from sitl.netem import CUT_DIRECTIONS, LinkFaults

MODELS = ("full", "kinematic")
DEFAULT_MODEL = "full"


DEFAULT_OUT_ROOT = Path("geoavoid-sim")


def _run(args: argparse.Namespace) -> int:
    started = time.monotonic()
    if args.model == "full":
        return run_full_model(args, started)
    if args.realtime:
        raise ConfigError("--realtime: only the full-stack model paces to wall-clock time")
    if link_faults_from_args(args) is not None:
        raise ConfigError("--link-*: link faults need the full-stack model (--model full)")
    out_dir = Path(args.out) if args.out is not None else None
    if out_dir is not None:
        check_output_dir(out_dir, f"--out {out_dir}")
    result = run_kinematic(
        Path(args.mission),
        Path(args.world),
        out_dir,
        default_out_root=DEFAULT_OUT_ROOT,
        base_params=guidance_base(args.guidance),
        t_command_start=started,
    )
    print(result.summary.to_json(), end="")
    return int(ExitCode.OK if result.summary.success else ExitCode.FAILED)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``sim``."""
    parser = subparsers.add_parser(
        "sim",
        help="one whole simulated flight; writes DIR/summary.json",
        description=(
            "Fly MISSION in WORLD and write DIR/summary.json (printed too). Exit 0 when the "
            "vehicle stopped within 0.2 m of T without collision inside the time limit "
            "(2 x path length / v_r + 30 s of simulated time), else 1; 2 for bad input."
        ),
    )
    parser.add_argument("mission", metavar="MISSION", help="mission YAML file")
    parser.add_argument("--world", required=True, metavar="WORLD", help="world YAML file")
    parser.add_argument(
        "--out", metavar="DIR", help="output directory (default ./geoavoid-sim/<mission name>)"
    )
    parser.add_argument(
        "--autopilot",
        choices=("px4", "ardupilot"),
        default="px4",
        help="autopilot flavour of the full-stack model (the kinematic model has none)",
    )
    parser.add_argument(
        "--model",
        choices=MODELS,
        default=DEFAULT_MODEL,
        help=(
            "full (default): SITL and service as processes over MAVLink/UDP; kinematic: the "
            "guidance core on the unicycle of Eq. (5), in one process"
        ),
    )
    parser.add_argument(
        "--guidance",
        choices=GUIDANCE_SETS,
        default=DEFAULT_GUIDANCE,
        help=(
            "guidance parameter set: default (the service's: 0.2 m margin, bounded lead) or "
            "paper (GuidanceParams.paper(), Tables 1-2; the full model sets the service's "
            "GA_* to it, its lead stays bounded: no GA_* parameter carries lead_max_m)"
        ),
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        metavar="N",
        help=(
            "random seed: replaces the world's seed (sensor noise, dropout, gusts) in the full "
            "model; the kinematic model senses perfectly and has no random element"
        ),
    )
    parser.add_argument(
        "--no-rrd", action="store_true", help="do not write DIR/flight.rrd (full model)"
    )
    parser.add_argument(
        "--realtime", action="store_true", help="pace the full-stack model to wall-clock time"
    )
    add_link_fault_arguments(parser)
    parser.set_defaults(func=_run)


# --------------------------------------------------------------------------- link faults (H11)
# ``--link-*``: a fault-injecting relay between SITL and service (sitl/netem.py), full model.

LINK_FLAGS = (
    ("loss", "P", "probability a datagram is lost (each direction independently)"),
    ("burst", "B", "losses in bursts of B datagrams on average (Gilbert-Elliott; 1: "
     "independent, the default)"),
    ("delay_ms", "D", "wall-clock delay of every datagram, ms (the SITL then runs real-time)"),
    ("jitter_ms", "J", "delay varies uniformly in [D - J, D + J] ms"),
    ("duplicate", "P", "probability a datagram is sent twice"),
    ("reorder", "P", "probability a datagram is swapped with its successor"),
    ("cut_at_s", "T", "cut the link T s of simulated time after tracking starts"),
    ("cut_s", "S", "for S s of simulated time (0: no cut)"),
)
#: flags whose default is not 0 (a mean burst of one datagram: independent losses)
LINK_DEFAULTS = {"burst": 1.0}


def add_link_fault_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``--link-*`` flags (full model only; the seed is ``--seed``, else 0)."""
    group = parser.add_argument_group("link faults (full model; sitl/netem.py)")
    for name, metavar, text in LINK_FLAGS:
        group.add_argument(
            f"--link-{name.replace('_', '-')}", dest=f"link_{name}", type=float,
            default=LINK_DEFAULTS.get(name, 0.0), metavar=metavar, help=text,
        )
    group.add_argument(
        "--link-cut-dir", dest="link_cut_direction", choices=CUT_DIRECTIONS, default="both",
        help="which way the cut drops datagrams (default both; to_service: the autopilot's "
        "stream, to_vehicle: the service's setpoints and answers)",
    )


def link_faults_from_args(args: argparse.Namespace) -> LinkFaults | None:
    """The relay's LinkFaults, or None when no ``--link-*`` flag asks for a fault."""
    values = {
        name: float(getattr(args, f"link_{name}", LINK_DEFAULTS.get(name, 0.0)))
        for name, _, _ in LINK_FLAGS
    }
    direction = str(getattr(args, "link_cut_direction", "both"))
    faults = LinkFaults(**values, cut_direction=direction, seed=int(args.seed or 0))
    return faults if faults.active else None


# --------------------------------------------------------------------------- full model (H9)
# ``--model full``: SITL and service as subprocesses over UDP (geoavoid_mav/sim/fullstack.py).


def run_full_model(args: argparse.Namespace, started: float) -> int:
    """Fly the full stack; print summary.json; exit 0 on success, 1 otherwise."""
    from geoavoid_mav.sim.fullstack import FullStackOptions, run_fullstack  # noqa: PLC0415

    mission = Path(args.mission)
    if args.out is not None:
        out_dir = Path(args.out)
    else:
        from geoavoid_mav.files import load_mission  # noqa: PLC0415

        out_dir = DEFAULT_OUT_ROOT / load_mission(mission).name
    check_output_dir(out_dir, f"--out {out_dir}")  # before anything flies
    options = FullStackOptions(
        mission_path=mission,
        world_path=Path(args.world),
        out_dir=out_dir,
        autopilot=args.autopilot,
        seed=args.seed,
        rrd=not args.no_rrd,
        realtime=bool(args.realtime),
        link_faults=link_faults_from_args(args),
        guidance=args.guidance,
    )
    result = run_fullstack(options, t_command_start=started)
    print(result.summary_path.read_text(encoding="utf-8"), end="")
    return int(ExitCode.OK if result.summary.success else ExitCode.FAILED)
