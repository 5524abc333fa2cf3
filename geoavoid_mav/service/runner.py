"""The service's I/O shell: the link, the routing of what arrives, the one outer loop.

:class:`Service` routes each received message: the ground's commands and parameter requests
(:mod:`.ground`), the mission download's answers, PARAM_VALUE to the pre-flight reads, and the
rest through the dispatcher (its two clocks, the newest of each stream) to the
:class:`~.flight.Flight`, whose tick is the pipeline of typed stages (docs/service.md).

The outer loop (:meth:`Service.run`) is the only place that paces on ``time.monotonic``: it
drains the link, runs a timer tick at the guidance rate when no position arrived (so
failsafes and the zero-velocity stream still act when the autopilot's stream stops), resends
commands, sends the 1 Hz HEARTBEAT, pings the systemd watchdog and handles SIGTERM (hold, then
exit within 2 s).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, cast

from geoavoid_mav.errors import LinkError
from geoavoid_mav.mavlink.commands import CommandSender
from geoavoid_mav.mavlink.dispatcher import Dispatcher
from geoavoid_mav.mavlink.link import MavlinkLink, SigningConfig
from geoavoid_mav.mavlink.messages import mavlink
from geoavoid_mav.mavlink.modes import FlightMode
from geoavoid_mav.mavlink.profiles import profile_for_autopilot
from geoavoid_mav.mavlink.signing import load_signing_key
from geoavoid_mav.mavlink.typed import (
    CommandLong,
    EstimatorStatus,
    Heartbeat,
    LocalPositionNed,
    Message,
)
from geoavoid_mav.service.config import ServiceConfig
from geoavoid_mav.service.flight import Flight
from geoavoid_mav.service.ground import for_me, on_param
from geoavoid_mav.service.health import Counters, RateWatch, RxReport
from geoavoid_mav.service.machine import RESTING_PHASES, CommandStatus, MachineState, SetpointKind
from geoavoid_mav.service.params import ParamStore
from geoavoid_mav.service.ports import MissionSource, Notifier, ObstacleFeed
from geoavoid_mav.service.scans import PendingScan
from geoavoid_mav.service.snapshot import PositionSample
from geoavoid_mav.service.telemetry import Announcer

if TYPE_CHECKING:
    from geoavoid_mav.service.visual import RerunSink

SHUTDOWN_GRACE_S = 1.5  # SIGTERM: hold, then exit within 2 s
#: Datagrams parsed per receive call: between two calls the loop checks its tick deadline, so
#: a flood of other messages (2 000/s in the latency bench) never holds a setpoint back for
#: more than this many parses (about 15 us each).
RECV_CHUNK_DATAGRAMS = 16
#: wall: the timer tick waits for the socket to be drained (a LOCAL_POSITION_NED may be queued
#: behind a burst, and judging freshness before reading it would stop a flight on data that
#: has arrived), but never longer than this past its deadline.
TICK_DEFER_MAX_S = 0.1
_SCAN_KINDS = ("OBSTACLE_DISTANCE", "DISTANCE_SENSOR")


class Service:
    """The offboard service around one link. Build with :func:`build_service`, then :meth:`run`."""

    def __init__(
        self,
        config: ServiceConfig,
        link: MavlinkLink,
        *,
        params: ParamStore,
        obstacles: ObstacleFeed,
        mission_source: MissionSource,
        notifier: Notifier | None = None,
        sink: RerunSink | None = None,
        wall_clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config, self.link, self.params, self.feed = config, link, params, obstacles
        self.mission_source, self.notifier, self.sink = mission_source, notifier, sink
        self._wall = wall_clock
        self.dispatcher = Dispatcher(
            vehicle_system=config.target_system, autopilot_component=config.target_component
        )
        self.commands = CommandSender(
            link, resend_s=config.command_timeout_s, retries=config.command_retries
        )
        self.announcer = Announcer(link, notifier)
        self.events = self.announcer.events  # (autopilot t_s, text) of each state change
        self.counters = Counters()
        self.rates = RateWatch(config, self.dispatcher, self.commands, self.announcer, wall_clock)
        self.rx = RxReport(link, self.dispatcher)
        self.flight = Flight(config, link, params, self.dispatcher, self.commands, obstacles,
                             mission_source, self.announcer, self.counters, self.rates, notifier,
                             sink, wall_clock)
        self.setpoints = self.flight.setpoints
        self.exit_requested = False
        self._in_auto = False  # the autopilot's heartbeat shows AUTO (mission) mode
        self._shutdown_wall_s = math.inf

    @property
    def state(self) -> MachineState:
        """The mission state machine's state."""
        return self.flight.state

    # ------------------------------------------------------------------ messages

    def handle(self, msg: Message, now_wall_s: float) -> None:
        """One received message (the outer loop calls this for each)."""
        kind = msg.get_type()
        if kind == "BAD_DATA" or self.commands.on_message(msg) is not None:
            return
        if self._to_me(msg, kind):
            return
        if kind == "PARAM_VALUE" and self.flight.preflight.on_param_value(msg):
            self.flight.response_known()
        if self.dispatcher.handle(msg, now_wall_s):
            self._from_autopilot(msg, kind, now_wall_s)

    def _to_me(self, msg: Message, kind: str) -> bool:
        """The ground's commands and parameter requests, the mission download's answers."""
        flight = self.flight
        if kind == "COMMAND_LONG" and for_me(msg):
            inputs = flight.inputs(flight.observer.t_now(), self._wall())
            unsettled = flight.observer.estimate_unsettled(self._wall())
            command = cast(CommandLong, msg)  # its type name was checked just above
            flight.ground.on_command(command, flight.state, inputs, self.rates.problems,
                                     unsettled)
            return True
        if kind.startswith("PARAM_") and kind != "PARAM_VALUE" and for_me(msg):
            on_param(self.params, msg, self.link, self.announcer)
            if self.params.changed:
                flight.retune()
            return True
        return kind.startswith("MISSION_") and self.mission_source.on_message(msg)

    def _from_autopilot(self, msg: Message, kind: str, now_wall_s: float) -> None:
        """A valid message of the autopilot's (the dispatcher kept it as the newest)."""
        flight = self.flight
        # Each cast below: the type name of the branch was checked (the dispatcher keys by it).
        if kind == "HEARTBEAT":
            self._on_heartbeat(cast(Heartbeat, msg))
        elif kind in _SCAN_KINDS and (snap := flight.observer.latest()) is not None:
            # Perceived after the next answer went out (geoavoid_mav/service/scans.py).
            flight.scans.push(PendingScan(msg, (msg.get_srcSystem(), msg.get_srcComponent()),
                                          self.dispatcher.autopilot_time_s, snap.x_m, snap.y_m,
                                          snap.psi_meas_rad, now_wall_s))
        elif kind == "LOCAL_POSITION_NED":
            self.on_position(cast(LocalPositionNed, msg), now_wall_s)
        elif kind == "ESTIMATOR_STATUS":
            flight.on_accuracy(float(cast(EstimatorStatus, msg).pos_horiz_accuracy))
        elif kind == "ATTITUDE" and flight.position_overdue():
            # Positions stopped but the autopilot's clock runs on: tick on its time, so the
            # failsafe and the zero-velocity stream keep pace with it in lockstep too.
            self.timer_tick(now_wall_s)

    def _on_heartbeat(self, msg: Heartbeat) -> None:
        """The profile from the first; AUTO said at once, CRITICAL: the uploaded mission is
        plain NAV_WAYPOINT items, which AUTO flies with no avoidance."""
        flight = self.flight
        if flight.profile is None:
            flight.profile = profile_for_autopilot(int(msg.autopilot))
            self.announcer.say(f"autopilot {flight.profile.name} found")
        in_auto = flight.profile.flight_mode(msg) is FlightMode.MISSION
        if in_auto and not self._in_auto:
            self.announcer.say("AUTO flies the mission WITHOUT avoidance",
                               mavlink.MAV_SEVERITY_CRITICAL)
            self.announcer.event(flight.observer.t_now(), "autopilot AUTO")
        self._in_auto = in_auto

    def on_position(self, msg: LocalPositionNed, now_wall_s: float) -> None:
        """Guidance, machine and exactly one setpoint for one LOCAL_POSITION_NED."""
        self.flight.tick(PositionSample.of(msg), now_wall_s)

    def timer_tick(self, now_wall_s: float) -> None:
        """The guidance-rate tick when no position was answered for a period."""
        self.flight.timer_tick(now_wall_s)

    # ------------------------------------------------------------------ the outer loop

    def summary(self) -> dict[str, object]:
        """Counters and the LOCAL_POSITION_NED -> setpoint latency (for the exit log line).

        The latency percentiles are over the newest LATENCY_WINDOW samples; ``latency_samples``
        counts every sample since start."""
        lat = self.counters.latency_ms()
        cpu = self.counters.latency_ms(cpu=True)
        return {
            "phase": self.state.phase.value,
            "reason": self.state.reason.value,
            "stop_reason": self.state.reason.name,
            "setpoints": self.setpoints.stats.sent,
            "guidance_steps": self.counters.guidance_steps,
            "timer_setpoints": self.counters.timer_setpoints,
            "latency_median_ms": round(lat.median_ms, 3),
            "latency_p99_ms": round(lat.p99_ms, 3),
            "latency_cpu_median_ms": round(cpu.median_ms, 3),
            "latency_cpu_p99_ms": round(cpu.p99_ms, 3),
            "latency_samples": self.counters.latency_measured,
            "scans_dropped": self.flight.scans.dropped,
            "setpoints_link_down": self.counters.setpoints_link_down,
            "frames_logged": self.counters.frames_logged,
            "invalid_messages": self.dispatcher.invalid_total,
            "invalid_counts": {
                f"{k[0]}: {k[1]}": v for k, v in self.dispatcher.invalid_counts.items()
            },
            "scans_rejected": self.flight.scans.rejected,
            "resumes": self.counters.resumes,
            # Older than the newest of their stream (reordered, duplicated): dropped, counted.
            "out_of_order": self.dispatcher.out_of_order_counts,
            # Packets claiming the autopilot's ids from another address (link layer, if any).
            "link_spoofed": int(getattr(self.link.stats, "spoofed", 0)),
            "rx_dropped": self.rx.dropped(),
            "tracking_start_t_s": self.flight.tracking_start_t_s,
            "last_guidance_t_s": self.flight.guide.last_t_s,
            "events": self.events,
        }

    def request_shutdown(self) -> None:
        """SIGTERM: hold if flying, then leave :meth:`run` within SHUTDOWN_GRACE_S."""
        if not self.flight.shutdown_requested:
            self.flight.shutdown_requested = True
            self._shutdown_wall_s = self._wall()

    def run(self, until_wall_s: float = math.inf) -> int:
        """The one outer loop, paced on the wall clock; returns the exit code (0)."""
        period = 1.0 / self.config.guidance_rate_hz
        next_tick = self._wall() + period
        try:
            while True:
                now = self._wall()
                if now >= until_wall_s:
                    break
                if self.flight.shutdown_requested and self._shutdown_done(now):
                    break
                msgs = self.link.recv(
                    max(0.0, min(next_tick, until_wall_s) - now),
                    max_datagrams=RECV_CHUNK_DATAGRAMS,
                )
                recv_wall_s = self._wall()
                self.flight.recv_cpu_s = time.thread_time()
                for msg in msgs:
                    self.handle(msg, recv_wall_s)
                now = self._wall()
                drained = getattr(self.link, "last_recv_datagrams", 0) < RECV_CHUNK_DATAGRAMS
                if now >= next_tick and (drained or now - next_tick >= TICK_DEFER_MAX_S):
                    self.timer_tick(now)
                    next_tick = now + period
                self.commands.tick(now)
                if self.link.heartbeat_due(now):
                    self.link.send_heartbeat(now)
                self.rx.report(now, self.flight.observer.t_now())
                self.rates.check()
                if self.notifier is not None:
                    # WATCHDOG=1 from the guidance loop itself: a stalled loop stops the pings.
                    self.notifier.watchdog_if_due()
        finally:
            if self.notifier is not None:
                self.notifier.stopping()
            if self.sink is not None:
                self.sink.close()
        return 0

    def _shutdown_done(self, now_wall_s: float) -> bool:
        """SIGTERM handled: the machine is at rest, the hold sent, no setpoint owed."""
        if now_wall_s - self._shutdown_wall_s >= SHUTDOWN_GRACE_S:
            return True
        if self.state.phase not in RESTING_PHASES:
            return False  # the next tick turns the request into STOPPED + hold
        sequence = self.flight.sequence
        if sequence is not None and sequence.status is CommandStatus.PENDING:
            return False
        return self.flight.setpoint_kind is SetpointKind.NONE


def open_link(config: ServiceConfig, url: str | None = None) -> MavlinkLink:
    """The service's link: component 191, the configured autopilot as the pinned target,
    signed when the config has a ``signing:`` block (its key file is read and checked here:
    ConfigError naming the file)."""
    signing = None
    if config.signing is not None:
        key = load_signing_key(config.signing.key_file, what="service config: signing.key_file")
        signing = SigningConfig(
            key.secret, config.signing.link_id, config.signing.accept_unsigned
        )
    try:
        return MavlinkLink.open(
            url or config.connect,
            target_system=config.target_system,
            target_component=config.target_component,
            signing=signing,
        )
    except OSError as error:  # pragma: no cover - MavlinkLink maps these already
        raise LinkError(f"{url or config.connect}: {error}") from error
