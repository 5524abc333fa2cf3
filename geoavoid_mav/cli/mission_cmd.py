"""``geoavoid mission ...``: the mission subcommand group.

This module owns the group and ``validate``; the other actions (``upload``, ``download``,
``start``, ``abort``) live in their own modules and join the group through
``MISSION_EXTENSIONS``: each entry names a module and its function taking the group's
subparsers (``argparse._SubParsersAction``) and adding its parsers there.

``geoavoid mission validate FILE`` prints ``FILE: ok (N waypoints, path L m)`` and exits 0, or
raises ConfigError with every problem as ``FILE:LINE: field.path: message`` (exit code 2; the
dispatcher prints them).
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable
from pathlib import Path

from geoavoid_mav.files import load_mission
from geoavoid_mav.ground.transfer import mission_path_for_validation
from geoavoid_mav.util.paths import check_output_file

# (module, function) pairs that add more actions to the ``mission`` group, in help order.
MISSION_EXTENSIONS: tuple[tuple[str, str], ...] = (
    ("geoavoid_mav.cli.mission_transfer", "register_transfer"),
    ("geoavoid_mav.cli.mission_control", "register_control"),
)


def _validate(args: argparse.Namespace) -> int:
    mission = load_mission(args.file)
    path = mission_path_for_validation(mission)
    print(f"{args.file}: ok ({len(mission.waypoints)} waypoints, path {path.length_m:.2f} m)")
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``mission`` group with ``validate`` and every action of MISSION_EXTENSIONS."""
    parser = subparsers.add_parser(
        "mission",
        help="check, upload, download, start or abort a mission",
        description="Mission files and the mission on the vehicle.",
    )
    actions = parser.add_subparsers(dest="mission_action", required=True, metavar="ACTION")
    validate = actions.add_parser(
        "validate",
        help="check a mission file; print each problem with its field path and line",
        description=(
            "Check a mission file (interface.md, 'Mission file'): schema, value ranges and "
            "that every fillet fits. Exit 0 when it is good, 2 with every problem listed."
        ),
    )
    validate.add_argument("file", metavar="FILE", type=Path, help="the mission YAML file")
    validate.set_defaults(func=_validate)
    for module_name, function_name in MISSION_EXTENSIONS:
        getattr(importlib.import_module(module_name), function_name)(actions)
    download = actions.choices.get("download")
    if download is not None:
        download.set_defaults(func=_output_checked_first(download.get_default("func")))


def _output_checked_first(
    func: Callable[[argparse.Namespace], int],
) -> Callable[[argparse.Namespace], int]:
    """``download -o FILE``: the file must be writable before anything is transferred (a
    missing directory used to fail after the whole download, the mission read for nothing)."""

    def checked(args: argparse.Namespace) -> int:
        output = getattr(args, "output", None)
        if output is not None:
            check_output_file(output, f"-o {output}")
        return func(args)

    return checked
