"""How the service is doing: its counters and latency rings, the autopilot's stream rates,
and the received input it dropped. Each a small object the loop calls; none holds more than
a bounded window, so months of flight hold no more than minutes.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable
from dataclasses import dataclass, field

from geoavoid_mav.logsetup import PACED, get_logger
from geoavoid_mav.mavlink.commands import CommandSender, message_interval_command
from geoavoid_mav.mavlink.dispatcher import Dispatcher
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.mavlink.messages import mavlink
from geoavoid_mav.service.config import ServiceConfig
from geoavoid_mav.service.telemetry import Announcer

_log = get_logger("serve")

#: Latency samples the summary's percentiles are taken over: the newest 65 536 (about 22 min
#: at 50 Hz; each ring about 1 MB full). A flight shorter than that sees every sample, as before.
LATENCY_WINDOW = 1 << 16
RX_STATUS_PERIOD_S = 1.0  # wall: NAMED_VALUE_INT "RX_BAD", the dropped-input total
RX_LOG_PERIOD_S = 5.0  # wall: the "rx dropped" log line, when the counts changed


@dataclass(frozen=True)
class LatencyPercentiles:
    """Percentiles of one latency ring, milliseconds (NaN when it is empty)."""

    median_ms: float
    p99_ms: float


@dataclass
class Counters:
    """What the service counted since start (read by tests and the final log line; the
    scans' counts are the ScanQueue's)."""

    setpoints: int = 0
    guidance_steps: int = 0
    timer_setpoints: int = 0
    frames_logged: int = 0
    setpoints_link_down: int = 0  # must stay 0: no setpoint while the heartbeat is lost
    resumes: int = 0  # flights resumed after a blip (HELD -> RESUMING -> FLYING)
    #: Wall seconds from the receive call's return to the setpoint's send, per answered
    #: LOCAL_POSITION_NED: the newest LATENCY_WINDOW only, so months of flight hold no more.
    latency_s: collections.deque[float] = field(
        default_factory=lambda: collections.deque(maxlen=LATENCY_WINDOW)
    )
    #: CPU seconds (this thread) over the same span: what the service itself spends, whatever
    #: the machine's load (same window).
    latency_cpu_s: collections.deque[float] = field(
        default_factory=lambda: collections.deque(maxlen=LATENCY_WINDOW)
    )
    latency_measured: int = 0  # setpoints whose latency was measured since start (not capped)

    def add_latency(self, wall_s: float, cpu_s: float) -> None:
        """One answered position's latency (the rings drop their oldest when full)."""
        self.latency_s.append(wall_s)
        self.latency_cpu_s.append(cpu_s)
        self.latency_measured += 1

    def latency_ms(self, cpu: bool = False) -> LatencyPercentiles:
        """Median and p99 in ms of the window (wall, or CPU with ``cpu``); NaN without samples."""
        values = sorted(self.latency_cpu_s if cpu else self.latency_s)

        def pct(q: float) -> float:
            if not values:
                return math.nan
            return values[min(len(values) - 1, int(q * len(values)))] * 1e3

        return LatencyPercentiles(median_ms=pct(0.5), p99_ms=pct(0.99))


class RateWatch:
    """Asks for LOCAL_POSITION_NED and ATTITUDE at the guidance rate when the link comes up,
    then checks every ``rate_check_s`` that they arrive at it (autopilot clock). A change is
    said; a start is refused while :attr:`problems` is not empty."""

    def __init__(
        self,
        config: ServiceConfig,
        dispatcher: Dispatcher,
        commands: CommandSender,
        announcer: Announcer,
        wall_clock: Callable[[], float],
    ) -> None:
        self._config = config
        self._dispatcher = dispatcher
        self._commands = commands
        self._say = announcer.say
        self._wall = wall_clock
        self._requested_wall_s = math.nan
        self._checked_wall_s = -math.inf
        self._reported = False
        self.problems: tuple[str, ...] = ()

    def request(self) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for both streams; the check waits ``rate_check_s``
        from now."""
        cfg = self._config
        target = (cfg.target_system, cfg.target_component)
        for msg_id in (
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
            mavlink.MAVLINK_MSG_ID_ATTITUDE,
        ):
            self._commands.start(message_interval_command(msg_id, cfg.guidance_rate_hz, target))
        self._requested_wall_s = self._wall()
        self._checked_wall_s = -math.inf
        self._reported = False

    def check(self) -> None:
        """Every rate_check_s after the request: the rates judged, a change said."""
        if math.isnan(self._requested_wall_s):
            return
        cfg = self._config
        now = self._wall()
        if now - self._checked_wall_s < cfg.rate_check_s:
            return
        if now - self._requested_wall_s < cfg.rate_check_s:
            return
        self._checked_wall_s = now
        rate = cfg.guidance_rate_hz
        problems = self._dispatcher.rate_problems(
            {"LOCAL_POSITION_NED": rate, "ATTITUDE": rate},
            tolerance=1.0 - cfg.rate_min_fraction,
        )
        if problems != self.problems or not self._reported:
            self._reported = True
            for problem in problems:
                # "LOCAL_POS: 5.0 Hz < 25 Hz": fits the 50 characters of a STATUSTEXT.
                short = problem.replace("LOCAL_POSITION_NED", "LOCAL_POS")
                self._say(short.replace(", expected", " <"), mavlink.MAV_SEVERITY_WARNING)
            if not problems:
                self._say(f"telemetry at {rate:g} Hz")
        self.problems = problems


class RxReport:
    """Hostile input (issue 6): what was dropped, as a MAVLink status and a log line."""

    def __init__(self, link: MavlinkLink, dispatcher: Dispatcher) -> None:
        self._link = link
        self._dispatcher = dispatcher
        self._status_wall_s = -math.inf
        self._log_wall_s = -math.inf
        self._logged = ""

    def dropped(self) -> dict[str, int]:
        """Received input dropped so far, by reason (link framing and signing, spoofed
        autopilot ids, and messages the dispatcher found invalid)."""
        stats = self._link.stats
        return {
            "bad_data": stats.bad_data,
            "truncated": stats.truncated,
            "unknown": stats.unknown_messages,
            "bad_signature": stats.bad_signature,
            "replayed": stats.replayed,
            "unsigned": stats.unsigned,
            "spoofed": stats.spoofed,
            "invalid": self._dispatcher.invalid_total,
        }

    def report(self, now_wall_s: float, t_s: float) -> None:
        """NAMED_VALUE_INT ``RX_BAD`` (the total, stamped with autopilot time ``t_s``) once a
        wall second; a log line every RX_LOG_PERIOD_S when the counts changed."""
        if now_wall_s - self._status_wall_s >= RX_STATUS_PERIOD_S:
            self._status_wall_s = now_wall_s
            counts = self.dropped()
            total = sum(v for k, v in counts.items() if k not in ("replayed", "unsigned"))
            t_ms = int(t_s * 1000.0) & 0xFFFFFFFF if math.isfinite(t_s) and t_s > 0 else 0
            self._link.send(
                mavlink.MAVLink_named_value_int_message(t_ms, b"RX_BAD", min(total, 2**31 - 1))
            )
        if now_wall_s - self._log_wall_s >= RX_LOG_PERIOD_S:
            self._log_wall_s = now_wall_s
            line = " ".join(f"{k}={v}" for k, v in self.dropped().items())
            if line != self._logged:
                self._logged = line
                counts = self.dropped()
                level = 30 if any(counts.values()) else 20  # WARNING once anything was dropped
                _log.log(level, "rx dropped %s", line, extra={PACED: True})  # every 5 s at most
