"""The project's exception hierarchy and the exit codes of the external contract.

Exit codes (the interface of README.md and docs/): 0 success; 1 the flight or operation failed;
2 bad input (file, flag, value); 3 no link / vehicle not found in time.
"""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    """Process exit codes of every ``geoavoid`` subcommand."""

    OK = 0
    FAILED = 1
    BAD_INPUT = 2
    NO_LINK = 3


class GeoavoidError(Exception):
    """Base of every error this project raises on purpose."""

    exit_code: ExitCode = ExitCode.FAILED


class ConfigError(GeoavoidError):
    """Bad input: a file, flag or value. The message names the field that is wrong.

    ``problems`` holds one line per problem (``waypoints[2].x: expected a number ...``)
    when a validator found several at once.
    """

    exit_code = ExitCode.BAD_INPUT

    def __init__(self, message: str, problems: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.problems: tuple[str, ...] = problems or (message,)


class PathError(ConfigError):
    """A reference path that cannot be built (fillet does not fit, too few points)."""


class LinkError(GeoavoidError):
    """No MAVLink link, or the peer did not answer in time."""

    exit_code = ExitCode.NO_LINK


class ProtocolError(GeoavoidError):
    """The peer answered, but refused or broke a MAVLink protocol exchange."""

    exit_code = ExitCode.FAILED


class FlightError(GeoavoidError):
    """A flight or operation failed: collision, timeout, vehicle refused."""

    exit_code = ExitCode.FAILED
