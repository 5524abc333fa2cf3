"""``geoavoid sitl``: run the bundled SITL quadcopter behind a PX4 or ArduPilot personality.

    geoavoid sitl [--world FILE] [--vehicle FILE] [--autopilot px4|ardupilot] [--out URL]...
                  [--lockstep | --speedup X] [--truth FILE]

Runs until SIGTERM or SIGINT (exit 0, truth file flushed). Bad flags or files exit 2 naming
the field. See docs/sitl.md.
"""

from __future__ import annotations

import argparse
import signal
from pathlib import Path
from types import FrameType

from geoavoid_mav.errors import ConfigError, ExitCode
from geoavoid_mav.logsetup import get_logger
from geoavoid_mav.mavlink.signing import add_signing_arguments, load_signing_key


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "sitl",
        help="run the bundled SITL vehicle (MAVLink over UDP)",
        description="Run the bundled SITL quadcopter; MAVLink over UDP to every --out.",
    )
    parser.add_argument("--world", type=Path, help="world YAML (default: empty world)")
    parser.add_argument("--vehicle", type=Path, help="vehicle YAML (default: quad_table1)")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="ardupilot")
    parser.add_argument(
        "--out", action="append", metavar="URL",
        help="udpout:HOST:PORT endpoint (repeatable; default 127.0.0.1:14550 and :14540)",
    )
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument("--lockstep", action="store_true",
                      help="wait for the companion's setpoint after each LOCAL_POSITION_NED")
    pace.add_argument("--speedup", type=float, default=1.0,
                      help="simulated seconds per wall second (default 1)")
    parser.add_argument("--lockstep-timeout", type=float, default=0.2, metavar="SECONDS",
                        help="lockstep: wall time to wait for a setpoint (default 0.2)")
    parser.add_argument("--lockstep-pipeline", action="store_true",
                        help="lockstep: apply each answer one period later and simulate that "
                             "period while the companion computes (docs/sitl.md)")
    parser.add_argument("--truth", type=Path, help="write the true state (CSV) to FILE")
    parser.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                        help="stop after this much simulated time (default: run until killed)")
    add_signing_arguments(parser, link_id=True)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # imported here so ``geoavoid --help`` does not pay for the simulator
    from sitl.autopilot.runner import DEFAULT_OUT_URLS, SitlOptions, build_sitl  # noqa: PLC0415
    from sitl.vehicle import DEFAULT_VEHICLE_FILE, load_vehicle_params  # noqa: PLC0415
    from sitl.world import DEFAULT_WORLD, load_sim_world  # noqa: PLC0415

    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration!r}: expected a positive number of seconds")
    if not 0.0 < args.lockstep_timeout <= 60.0:
        raise ConfigError(
            f"--lockstep-timeout {args.lockstep_timeout!r}: expected seconds in (0, 60]"
        )
    from sitl.autopilot.endpoints import SitlSigning  # noqa: PLC0415

    signing = None
    if args.signing_key is not None:
        if not 0 <= args.signing_link_id <= 255:
            raise ConfigError(f"--signing-link-id {args.signing_link_id}: expected 0..255")
        key = load_signing_key(args.signing_key, what="--signing-key")
        signing = SitlSigning(key.secret, args.signing_link_id, bool(args.accept_unsigned))
    elif args.accept_unsigned:
        raise ConfigError("--accept-unsigned: only meaningful with --signing-key FILE")
    if args.lockstep_pipeline and not args.lockstep:
        raise ConfigError("--lockstep-pipeline: only meaningful with --lockstep")
    world = load_sim_world(args.world) if args.world is not None else DEFAULT_WORLD
    vehicle = load_vehicle_params(args.vehicle or DEFAULT_VEHICLE_FILE)
    options = SitlOptions(
        world=world,
        vehicle=vehicle,
        autopilot=args.autopilot,
        out_urls=tuple(args.out) if args.out else DEFAULT_OUT_URLS,
        lockstep=bool(args.lockstep),
        speedup=float(args.speedup),
        truth_path=args.truth,
        lockstep_timeout_s=float(args.lockstep_timeout),
        signing=signing,
        lockstep_pipeline=bool(args.lockstep_pipeline),
    )
    sitl = build_sitl(options)

    def on_signal(signum: int, frame: FrameType | None) -> None:  # noqa: ARG001
        sitl.stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    log = get_logger("sitl")
    log.info(
        "%s on %s (%s)%s", options.autopilot, ", ".join(options.out_urls),
        "lockstep" if options.lockstep else f"speedup {options.speedup:g}",
        f", signing on (key file {args.signing_key})" if signing is not None else "",
    )
    try:
        sitl.run(until_s=args.duration)
    finally:
        sitl.close()
        log.info("stopped")
    return int(ExitCode.OK)
