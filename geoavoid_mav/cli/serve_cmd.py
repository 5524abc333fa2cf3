"""``geoavoid serve [--config FILE] [--connect URL] [--rerun spawn|connect|save:FILE]``.

The offboard guidance service (the systemd unit's ExecStart). Comes up in IDLE and waits for
MAV_CMD_MISSION_START addressed to component 191; SIGTERM or SIGINT holds the vehicle and exits
within 2 s. Exit codes: 0 clean exit, 2 bad config, 3 the link could not be opened.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
from pathlib import Path
from types import FrameType

from geoavoid_mav.service.config import ServiceConfig, default_config_path, load_service_config


def _load(path: str | None) -> ServiceConfig:
    if path is not None:
        return load_service_config(path)
    default = default_config_path()
    return load_service_config(default) if Path(default).is_file() else ServiceConfig()


def run(args: argparse.Namespace) -> int:
    from geoavoid_mav.service.app import build_service  # noqa: PLC0415 - heavy imports
    from geoavoid_mav.service.sdnotify import SdNotifier  # noqa: PLC0415

    # The service's messages in full (a STATUSTEXT holds 50 characters), to stderr / journald.
    logging.basicConfig(level=logging.INFO, format="geoavoid serve: %(levelname)s %(message)s")
    config = _load(args.config)
    service = build_service(config, url=args.connect, rerun=args.rerun, notifier=SdNotifier())

    def on_signal(_signum: int, _frame: FrameType | None) -> None:
        service.request_shutdown()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    code = service.run()
    print("geoavoid serve: stats " + json.dumps(service.summary()), flush=True)
    return code


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "serve",
        help="run the offboard guidance service",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    parser.add_argument(
        "--config", metavar="FILE", help="service config (default: configs/service.yaml)"
    )
    parser.add_argument("--connect", metavar="URL", help="MAVLink URL (default: the config's)")
    parser.add_argument(
        "--rerun",
        metavar="spawn|connect|save:FILE",
        help="log the flight to rerun (default: the config's, usually off)",
    )
    parser.set_defaults(func=run)
