"""Assemble the service from its parts: config, link, parameters, perception, mission source."""

from __future__ import annotations

import time
from collections.abc import Callable

from geoavoid_mav.files import Home
from geoavoid_mav.logsetup import get_logger
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.service.config import ServiceConfig
from geoavoid_mav.service.feeds import MavlinkMissionSource, PerceptionFeed, home_from_origin
from geoavoid_mav.service.params import ParamStore
from geoavoid_mav.service.ports import Notifier
from geoavoid_mav.service.runner import Service, open_link
from geoavoid_mav.state import PersistentParamStore

_log = get_logger("serve")


def build_service(
    config: ServiceConfig,
    *,
    url: str | None = None,
    rerun: str | None = None,
    notifier: Notifier | None = None,
    link: MavlinkLink | None = None,
    wall_clock: Callable[[], float] = time.monotonic,
) -> Service:
    """A ready-to-run :class:`Service` listening on ``url`` (default: the config's), or on
    ``link`` when given (``geoavoid replay`` passes its own, with the log's clock)."""
    params = (
        PersistentParamStore(config.guidance, config.state_dir)
        if config.state_dir
        else ParamStore(config.guidance)
    )
    link = open_link(config, url) if link is None else link
    target = (config.target_system, config.target_component)
    holder: list[Service] = []

    def home() -> Home | None:
        origin = holder[0].dispatcher.latest("GPS_GLOBAL_ORIGIN") if holder else None
        return home_from_origin(origin) if origin is not None else None

    def with_home_item() -> bool:
        profile = holder[0].flight.profile if holder else None
        return bool(profile and profile.home_item_at_seq0)

    source = MavlinkMissionSource(
        link,
        target=target,
        home=home,
        with_home_item=with_home_item,
        timeout_s=config.command_timeout_s,
        retries=max(1, int(config.mission_timeout_s / config.command_timeout_s)),
    )
    target_rerun = rerun if rerun is not None else config.rerun
    sink = None
    if target_rerun:
        from geoavoid_mav.service.visual import (  # noqa: PLC0415 - rerun is heavy
            VIEWER_ADDRESS,
            RerunSink,
            viewer_reachable,
        )

        if target_rerun == "connect" and not viewer_reachable():
            # Visualisation is never worth a flight: without a viewer the service flies
            # unwatched (rerun would buffer, then hold SIGTERM for seconds).
            host, port = VIEWER_ADDRESS
            _log.warning("--rerun connect: no viewer at %s:%d; not visualising", host, port)
        else:
            sink = RerunSink(target_rerun)
    service = Service(
        config,
        link,
        params=params,
        obstacles=PerceptionFeed(config.perception.to_config()),
        mission_source=source,
        notifier=notifier,
        sink=sink,
        wall_clock=wall_clock,
    )
    holder.append(service)
    return service
