"""The pipeline's last stage: the machine's setpoint kind and the shaped setpoint on the wire
(SET_POSITION_TARGET_LOCAL_NED through the SetpointWriter's checks), and what the loop needs
to know of the stream (since when it runs, when the last went)."""

from __future__ import annotations

import math
from collections.abc import Callable

from geoavoid_mav.mavlink.dispatcher import Dispatcher
from geoavoid_mav.mavlink.setpoints import SetpointWriter
from geoavoid_mav.service.health import Counters
from geoavoid_mav.shaping import ShapedSetpoint


class SetpointSender:
    """Sends one setpoint per tick (or pauses the stream) and counts it."""

    def __init__(
        self,
        writer: SetpointWriter,
        dispatcher: Dispatcher,
        counters: Counters,
        heartbeat_timeout_s: float,
        wall_clock: Callable[[], float],
    ) -> None:
        self.writer = writer
        self._dispatcher = dispatcher
        self._counters = counters
        self._heartbeat_timeout_s = heartbeat_timeout_s
        self._wall = wall_clock
        self.stream_since_t_s = math.nan  # autopilot s the setpoint stream began (NaN: none)
        self.last_wall_s = -math.inf
        self.last_t_s = -math.inf

    def pause(self) -> None:
        """No setpoint this tick (SetpointKind.NONE): the stream has ended."""
        self.stream_since_t_s = math.nan

    def send(self, t_ms: int, setpoint: ShapedSetpoint) -> None:
        """``setpoint`` (already shaped: a hover for HOVER) stamped ``t_ms``."""
        t_s = t_ms / 1000.0
        if math.isnan(self.stream_since_t_s):
            self.stream_since_t_s = t_s
        self.writer.send(
            setpoint.vx_enu_mps,
            setpoint.vy_enu_mps,
            setpoint.yaw_rate_enu_rad_s,
            time_boot_ms=t_ms,
            vz_enu_mps=setpoint.vz_enu_mps,
        )
        self._counters.setpoints += 1
        now = self._wall()
        if self._dispatcher.link_age_s(now) >= self._heartbeat_timeout_s:
            self._counters.setpoints_link_down += 1
        self.last_wall_s = now
        self.last_t_s = t_s

    def streaming_s(self, t_s: float) -> float:
        """How long the stream has run at autopilot time ``t_s`` (0 while none runs)."""
        return 0.0 if math.isnan(self.stream_since_t_s) else t_s - self.stream_since_t_s
