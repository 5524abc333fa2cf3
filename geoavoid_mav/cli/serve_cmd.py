"""``geoavoid serve [--config FILE] [--connect URL] [--log-dir DIR] [--rerun ...]``.

The offboard guidance service (the systemd unit's ExecStart). Comes up in IDLE and waits for
MAV_CMD_MISSION_START addressed to component 191; SIGTERM or SIGINT holds the vehicle and exits
within 2 s. Exit codes: 0 clean exit, 2 bad config, 3 the link could not be opened.

The config is the first of ``--config``, ``$GEOAVOID_CONFIG``, ``/etc/geoavoid/service.yaml``
(when it exists) and the packaged default; the log says which. Every MAVLink frame received and
sent goes to ``DIR/service.tlog`` (``--log-dir``, else the config's ``log_dir``; none when both
are empty).
"""

from __future__ import annotations

import argparse
import json
import signal
import threading
from types import FrameType
from typing import TYPE_CHECKING

from geoavoid_mav.logsetup import get_logger
from geoavoid_mav.service.config import CONFIG_ENV, load_service_config, resolve_config_path

if TYPE_CHECKING:
    from geoavoid_mav.service.runner import Service

_log = get_logger("serve")


def run(args: argparse.Namespace) -> int:
    from geoavoid_mav.service.app import build_service  # noqa: PLC0415 - heavy imports
    from geoavoid_mav.service.sdnotify import SdNotifier  # noqa: PLC0415
    from geoavoid_mav.tlog import TlogWriter, check_log_dir  # noqa: PLC0415

    path, source = resolve_config_path(args.config)
    config = load_service_config(path)
    _log.info("config %s (%s)", path, source)
    log_dir = args.log_dir if args.log_dir is not None else config.log_dir
    recorder = None
    if log_dir:
        check_log_dir(log_dir)
    rerun = args.rerun if args.rerun is not None else config.rerun
    if rerun:
        from geoavoid_mav.service.visual import check_rerun_target  # noqa: PLC0415

        check_rerun_target(rerun)
    # Signals before the (seconds long) start-up: a SIGTERM then still ends in a clean exit.
    holder: list[Service] = []
    stop_requested: list[bool] = []

    def on_signal(_signum: int, _frame: FrameType | None) -> None:
        if holder:
            holder[0].request_shutdown()
        else:
            stop_requested.append(True)

    if threading.current_thread() is threading.main_thread():  # (a test may call main in a thread)
        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
    service = build_service(config, url=args.connect, rerun=args.rerun, notifier=SdNotifier())
    if log_dir:
        recorder = TlogWriter(
            log_dir, max_bytes=config.log_max_bytes, backups=config.log_backups
        )
        service.link.recorder = recorder.write
    holder.append(service)
    if stop_requested:
        service.request_shutdown()  # SIGTERM while starting up: hold, then leave at once
    try:
        code = service.run()
    finally:
        if recorder is not None:
            service.link.recorder = None
            recorder.close()
    print("geoavoid serve: stats " + json.dumps(service.summary()), flush=True)
    return code


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "serve",
        help="run the offboard guidance service",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    parser.add_argument(
        "--config",
        metavar="FILE",
        help=f"service config (default: ${CONFIG_ENV}, /etc/geoavoid/service.yaml, "
        "the packaged one)",
    )
    parser.add_argument("--connect", metavar="URL", help="MAVLink URL (default: the config's)")
    parser.add_argument(
        "--log-dir",
        metavar="DIR",
        help="write the flight record DIR/service.tlog (default: the config's log_dir)",
    )
    parser.add_argument(
        "--rerun",
        metavar="spawn|connect|save:FILE",
        help="log the flight to rerun (default: the config's, usually off)",
    )
    parser.set_defaults(func=run)
