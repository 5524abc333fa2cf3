"""``geoavoid mission upload FILE`` and ``geoavoid mission download [-o FILE]``.

Registered into the ``mission`` group by :mod:`geoavoid_mav.cli.mission_cmd` through
``MISSION_EXTENSIONS`` (``register_transfer(mission_subparsers)``). Both speak to the vehicle as
a ground station (by default system 245, component 190) on the ground link, default
``udpin:0.0.0.0:14550`` (the port the autopilot sends its ground stream to).

Upload, in this order, so nothing is sent for a bad file and a failure names its step: see
:mod:`geoavoid_mav.ground.transfer`, which does the work (the full-stack simulation uploads
through it too); this module is the command line around it. A bad file is exit 2 with nothing
sent, no vehicle heard exit 3, a refusal, a cut-off transfer or a read-back that differs exit 1.

Progress (``items sent/total``) goes to stderr only when stderr is a terminal.

Download writes the mission as a mission file (:func:`~geoavoid_mav.files.dump_mission_yaml`,
frame ``enu`` relative to the vehicle's home) to ``-o FILE`` or stdout; ``upload`` takes that
file back and sends the same items.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from geoavoid_mav.cli.mission_control import add_retry_arguments, policy_from_args
from geoavoid_mav.cli.options import add_vehicle_link_options, identity_from_args
from geoavoid_mav.files import dump_mission_yaml
from geoavoid_mav.ground.link import open_ground_link
from geoavoid_mav.ground.transfer import (
    Progress,
    download_from_vehicle,
    load_for_upload,
    upload_to_vehicle,
)


def mission_name_for(path: Path | None) -> str:
    """A valid mission name for a downloaded mission: the output file's stem, cleaned."""
    if path is None:
        return "vehicle_mission"
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", path.stem).strip("_.-")
    return stem[:64] or "vehicle_mission"


def _tty_progress() -> Progress | None:
    if not sys.stderr.isatty():
        return None

    def show(sent: int, total: int) -> None:
        end = "\n" if sent >= total else ""
        print(f"\ruploading: {sent}/{total} items", end=end, file=sys.stderr, flush=True)

    return show


def _upload(args: argparse.Namespace) -> int:
    mission, params = load_for_upload(Path(args.file))
    with open_ground_link(args.connect, args.signing_key, identity_from_args(args)) as link:
        report = upload_to_vehicle(
            link, mission, params, progress=_tty_progress(), policy=policy_from_args(args)
        )
    applied = ", ".join(f"{name}={value:g}" for name, value in report.params) or "none"
    print(
        f"{args.file}: {len(report.items)} items uploaded and read back identical "
        f"(home {report.home.lat:.7f}, {report.home.lon:.7f}); service parameters: {applied}"
    )
    return 0


def _download(args: argparse.Namespace) -> int:
    out = Path(args.output) if args.output is not None else None
    with open_ground_link(args.connect, args.signing_key, identity_from_args(args)) as link:
        mission = download_from_vehicle(
            link, mission_name_for(out), policy=policy_from_args(args)
        )
    text = dump_mission_yaml(mission)
    if out is None:
        sys.stdout.write(text)
    else:
        out.write_text(text, encoding="utf-8")
        print(f"{out}: {len(mission.waypoints)} waypoints from the vehicle", file=sys.stderr)
    return 0


def register_transfer(
    mission_subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
) -> None:
    """Add ``upload`` and ``download`` to the ``mission`` group's subparsers."""
    upload = mission_subparsers.add_parser(
        "upload",
        help="validate a mission file, upload it, read it back, set its guidance parameters",
        description=(
            "Validate FILE (exit 2, nothing sent, when it is bad), upload it with the MAVLink "
            "mission protocol, read it back and compare, and set its guidance: block as the "
            "service's GA_* parameters. Exit 1 when the vehicle or the service refuses or the "
            "transfer is cut off (the vehicle keeps its previous mission), 3 when no vehicle "
            "is heard."
        ),
    )
    upload.add_argument("file", metavar="FILE", type=Path, help="the mission YAML file")
    download = mission_subparsers.add_parser(
        "download",
        help="read the vehicle's mission back as a mission file",
        description=(
            "Download the vehicle's mission and write it as a mission file (frame enu from "
            "the vehicle's home) to FILE or stdout; upload takes it back unchanged."
        ),
    )
    download.add_argument("-o", "--output", metavar="FILE", help="write here (default stdout)")
    for parser, func in ((upload, _upload), (download, _download)):
        add_vehicle_link_options(parser)
        add_retry_arguments(parser)
        parser.set_defaults(func=func)


__all__ = ["mission_name_for", "register_transfer"]
