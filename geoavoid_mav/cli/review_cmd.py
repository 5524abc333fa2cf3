"""``geoavoid report LOG.tlog [-o DIR]`` and ``geoavoid replay LOG.tlog``: review a flight.

Both read a flight record of ``geoavoid serve`` (:mod:`geoavoid_mav.tlog`) and replay it
through the service (:mod:`geoavoid_mav.review`) with the service config found as ``serve``
finds it (``--config``, ``$GEOAVOID_CONFIG``, ``/etc/geoavoid/service.yaml``, the packaged one):
give the config the flight ran with (``geoavoid sim`` leaves it as DIR/service.yaml).

- report: DIR/summary.json and DIR/report.png (the eight panels of the paper's Figure 7),
  obstacles as the service perceived them (a real flight has no truth file); default DIR: the
  log's directory. Exit 0 written, 2 bad input.
- replay: compares the replayed setpoints with the logged ones; exit 0 when every one agrees,
  1 (and the first differences) when not, 2 bad input. ``--param GA_K1=1.0`` tries a change.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from geoavoid_mav.errors import ConfigError, ExitCode
from geoavoid_mav.logsetup import get_logger
from geoavoid_mav.util.paths import check_output_dir

if TYPE_CHECKING:
    from geoavoid_mav.review import Replay
    from geoavoid_mav.service.config import ServiceConfig

_log = get_logger("cli")


def _config(path: str | None) -> ServiceConfig:
    from geoavoid_mav.service.config import (  # noqa: PLC0415
        load_service_config,
        resolve_config_path,
    )

    found, source = resolve_config_path(path)
    _log.info("config %s (%s)", found, source)
    return load_service_config(found)


def _params(pairs: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        try:
            if not sep:
                raise ValueError(pair)
            out[name.strip()] = float(value)
        except ValueError:
            raise ConfigError(f"--param {pair!r}: expected NAME=NUMBER (GA_K1=1.0)") from None
    return out


def _replay(args: argparse.Namespace) -> Replay:
    from geoavoid_mav.review import load_records, replay_flight  # noqa: PLC0415

    config = _config(args.config)
    records = load_records(args.log)
    return replay_flight(records, config, _params(args.param))


def run_report(args: argparse.Namespace) -> int:
    from geoavoid_mav.review import review_report  # noqa: PLC0415

    log = Path(args.log)
    out = Path(args.output) if args.output is not None else log.parent
    check_output_dir(out, f"-o {out}")
    replay = _replay(args)
    summary, report = review_report(replay, out, log.stem)
    print(summary.read_text(encoding="utf-8"), end="")
    print(f"geoavoid report: {summary}" + (f", {report}" if report else ""))
    return int(ExitCode.OK)


def run_replay(args: argparse.Namespace) -> int:
    replay = _replay(args)
    result = replay.result
    print(
        f"geoavoid replay: {result.compared} setpoints compared, {result.disagreements} differ "
        f"(logged {result.logged_answers}, replayed {result.replayed_answers})"
    )
    for d in result.first[:5]:
        print(f"  time_boot_ms {d.time_boot_ms}: {d.field} logged {d.logged!r}, "
              f"replayed {d.replayed!r}")
    if result.compared == 0:
        print("geoavoid replay: no setpoint to compare (the log has no flight)")
    return int(ExitCode.OK if result.agrees else ExitCode.FAILED)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    for name, func, text in (
        ("report", run_report, "summary.json and report.png of a flight from its .tlog"),
        ("replay", run_replay, "replay a .tlog through the guidance; exit 0 when it agrees"),
    ):
        parser = subparsers.add_parser(name, help=text, description=text)
        parser.add_argument("log", metavar="LOG.tlog", help="flight record of geoavoid serve")
        parser.add_argument("--config", metavar="FILE", help="the service config it flew with")
        if name == "report":
            parser.add_argument("-o", "--output", metavar="DIR",
                                help="output directory (default: the log's)")
        parser.add_argument("--param", action="append", default=[], metavar="GA_NAME=VALUE",
                            help="set a service parameter before the replay (repeatable)")
        parser.set_defaults(func=func)
