"""The ``geoavoid`` console script: one dispatcher, one module per subcommand.

Each subcommand module exposes ``register(subparsers)``, which adds its parser and sets
``func`` (taking the parsed ``argparse.Namespace`` and returning an exit code). Errors from the
project's hierarchy become a one-line message on stderr and the exit code of the contract
(``geoavoid_mav.errors.ExitCode``); nothing else is caught, so a bug still shows its traceback.
``--log-level`` (before the subcommand) sets the one logging handler of every subcommand
(:mod:`geoavoid_mav.logsetup`: journald priorities under systemd, rate-limited warnings).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from geoavoid_mav import __version__
from geoavoid_mav.errors import ConfigError, ExitCode, GeoavoidError
from geoavoid_mav.logsetup import DEFAULT_LEVEL, LEVELS, configure, get_logger

# Subcommand modules, in the order ``geoavoid --help`` lists them.
SUBCOMMAND_MODULES: tuple[str, ...] = (
    "geoavoid_mav.cli.mission_cmd",
    "geoavoid_mav.cli.serve_cmd",
    "geoavoid_mav.cli.sitl_cmd",
    "geoavoid_mav.cli.sim_cmd",
    "geoavoid_mav.cli.demo_cmd",
    "geoavoid_mav.cli.campaign_cmd",
    "geoavoid_mav.cli.review_cmd",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="geoavoid",
        description="Path tracking with geometric collision avoidance over MAVLink.",
    )
    parser.add_argument("--version", action="version", version=f"geoavoid {__version__}")
    parser.add_argument(
        "--log-level", choices=LEVELS, default=DEFAULT_LEVEL,
        help=f"least level logged to stderr (default {DEFAULT_LEVEL})",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def report_error(error: GeoavoidError) -> ExitCode:
    """Print an error of the project's hierarchy the way every subcommand does."""
    if isinstance(error, ConfigError) and len(error.problems) > 1:
        print(f"geoavoid: {error}", file=sys.stderr)
        for problem in error.problems:
            print(f"  {problem}", file=sys.stderr)
    else:
        print(f"geoavoid: {error}", file=sys.stderr)
    return error.exit_code


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure(args.log_level)
    try:
        return int(args.func(args))
    except GeoavoidError as error:
        get_logger("cli").debug("%s: exit %d", error, int(error.exit_code))
        return int(report_error(error))
    except KeyboardInterrupt:
        return int(ExitCode.FAILED)
