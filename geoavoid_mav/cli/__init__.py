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


#: The commands whose module registers only that one command: ``geoavoid sitl`` and
#: ``geoavoid serve`` (the children of every ``geoavoid sim``) then import their own module
#: alone, not all seven with their dependencies (~0.1 s of start-up each).
_COMMAND_MODULES: dict[str, str] = {
    "serve": "geoavoid_mav.cli.serve_cmd",
    "sitl": "geoavoid_mav.cli.sitl_cmd",
    "sim": "geoavoid_mav.cli.sim_cmd",
    "campaign": "geoavoid_mav.cli.campaign_cmd",
}


def _command_of(argv: Sequence[str] | None) -> str | None:
    """The subcommand named on the command line (the first word after the global options),
    or None (no command, ``--help``/``--version``, or an option the parser must judge)."""
    words = list(sys.argv[1:] if argv is None else argv)
    i = 0
    while i < len(words):
        word = words[i]
        if word == "--log-level":
            i += 2
        elif word.startswith("--log-level="):
            i += 1
        elif word.startswith("-"):
            return None
        else:
            return word
    return None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; given the command line, only what its command needs (``_COMMAND_MODULES``:
    the usage and errors of that command are the same, the other commands are not listed)."""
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
    command = _command_of(argv) if argv is not None else None
    modules = (_COMMAND_MODULES[command],) if command in _COMMAND_MODULES else SUBCOMMAND_MODULES
    for name in modules:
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
    words = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(words).parse_args(words)
    configure(args.log_level)
    try:
        return int(args.func(args))
    except GeoavoidError as error:
        get_logger("cli").debug("%s: exit %d", error, int(error.exit_code))
        return int(report_error(error))
    except KeyboardInterrupt:
        return int(ExitCode.FAILED)
