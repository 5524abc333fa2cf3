"""The flight: one tick of the pipeline per LOCAL_POSITION_NED, the machine and its actions.

:meth:`Flight.tick` runs the stages in order (docs/service.md, "The tick as a pipeline"):

1. decode: the position with the newest attitude and home into a
   :class:`~.snapshot.Snapshot` (:class:`~.observe.Observer`);
2. guidance, when flying: :class:`~.guide.GuidanceStage` (the core's step, Eq. 7-33, then
   :mod:`geoavoid_mav.shaping`) into a :class:`~.guide.GuideOutput`;
3. the pure state machine (:func:`~.machine.step`) on the gathered
   :class:`~.machine.Inputs`;
4. the machine's actions (:mod:`.sequence`), then exactly one answer stamped with the
   position's time_boot_ms (the lockstep contract, docs/sitl.md): the setpoint
   (:class:`~.sender.SetpointSender`) or, when the machine says NONE (a setpoint would abort
   ArduPilot's GUIDED take-off), GA_PHASE. The answer goes last so that a lockstep SITL has
   handled the commands before it steps;
5. the deferred work: telemetry, the rerun frame, the queued scans' perception.

:meth:`Flight.timer_tick` stands in at the guidance rate when positions stop (failsafes and
the zero-velocity stream still act). A mission start begins at the first position at or after
the next whole multiple of ``start_align_ms`` of autopilot time
(:class:`~.ground.StartRequests`), so the whole timeline is a function of the simulated clock.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, cast

from geoavoid_mav.guidance import Mode
from geoavoid_mav.guidance import StopReason as GuidanceStop
from geoavoid_mav.logsetup import get_logger
from geoavoid_mav.mavlink.commands import CommandSender
from geoavoid_mav.mavlink.dispatcher import Dispatcher
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.mavlink.messages import mavlink
from geoavoid_mav.mavlink.profiles import AutopilotProfile
from geoavoid_mav.mavlink.setpoints import SetpointWriter
from geoavoid_mav.service.config import ServiceConfig
from geoavoid_mav.service.ground import StartRequests
from geoavoid_mav.service.guide import GuidanceStage, GuideOutput
from geoavoid_mav.service.health import Counters, RateWatch
from geoavoid_mav.service.machine import (
    Action,
    CommandStatus,
    Inputs,
    MachineConfig,
    MachineState,
    OnArrival,
    Phase,
    SetpointKind,
    StopReason,
    step,
)
from geoavoid_mav.service.observe import Observer
from geoavoid_mav.service.params import ParamStore
from geoavoid_mav.service.ports import LoadedMission, MissionSource, Notifier, ObstacleFeed
from geoavoid_mav.service.scans import ScanQueue
from geoavoid_mav.service.sender import SetpointSender
from geoavoid_mav.service.sequence import (
    CommandSequence,
    Preflight,
    action_commands,
    origin_requests,
)
from geoavoid_mav.service.snapshot import PositionSample
from geoavoid_mav.service.telemetry import Announcer, Telemetry
from geoavoid_mav.service.tuning import Tuning, build_tuning
from geoavoid_mav.shaping import ShapedSetpoint, altitude_hold_vz, hover

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from geoavoid_mav.service.visual import RerunSink

_log = get_logger("serve")
WARNING = mavlink.MAV_SEVERITY_WARNING
RERUN_PERIOD_S = 0.04  # rerun frames at 25 Hz of autopilot time: drawing costs milliseconds
#: wall: a timer tick waits this long for the next LOCAL_POSITION_NED while the autopilot's
#: clock has not passed the one answered last (a lockstep SITL waits for the answer before it
#: steps), so a loaded machine's stall adds no wall-timed tick; the stop stream resumes after it.
QUIET_CLOCK_S = 0.1


class Flight:
    """The mission flown over one link: the tick's stages, the machine, its actions.

    Given by the :class:`~.runner.Service` around it: the link and the dispatcher's newest
    messages, the command sender, perception, the mission download, the announcer, the
    counters, the rate watch (asked for the streams at link-up), systemd and rerun."""

    def __init__(
        self,
        config: ServiceConfig,
        link: MavlinkLink,
        params: ParamStore,
        dispatcher: Dispatcher,
        commands: CommandSender,
        feed: ObstacleFeed,
        mission_source: MissionSource,
        announcer: Announcer,
        counters: Counters,
        rates: RateWatch,
        notifier: Notifier | None,
        sink: RerunSink | None,
        wall_clock: Callable[[], float],
    ) -> None:
        self.config, self.params = config, params
        self.dispatcher, self.commands = dispatcher, commands
        self.feed, self.mission_source, self.announcer = feed, mission_source, announcer
        self.counters, self.rates, self.notifier, self.sink = counters, rates, notifier, sink
        self._wall = wall_clock
        self.observer = Observer(dispatcher, config)
        self.setpoints = SetpointWriter(link, (config.target_system, config.target_component))
        self.sender = SetpointSender(self.setpoints, dispatcher, counters,
                                     config.heartbeat_timeout_s, wall_clock)
        self.telemetry = Telemetry(link)
        self.scans = ScanQueue()
        self.preflight = Preflight(link, config, announcer, self.observer.t_now, wall_clock)
        self.ground = StartRequests(link, announcer, config.start_align_ms)
        self.guide = GuidanceStage()
        self.profile: AutopilotProfile | None = None
        self.state = MachineState()
        self.mission: LoadedMission | None = None
        self.sequence: CommandSequence | None = None
        self.setpoint_kind = SetpointKind.NONE
        self.shutdown_requested = False
        self.tracking_start_t_s = math.nan
        self.recv_cpu_s = 0.0  # CPU time of the receive call's return (latency)
        self._answered_ms = -1  # time_boot_ms of the last LOCAL_POSITION_NED answered
        self._link_was_up = self._ready_sent = False
        self._accuracy_m = math.nan  # the estimate's horizontal accuracy (ESTIMATOR_STATUS)
        self._blind = True  # unknown sectors ahead, as of the newest scan
        self._frame_t_s = -math.inf
        self._actions: tuple[Action, ...] = ()
        self._actions_t_s = 0.0
        self.tuning: Tuning = build_tuning(params, None, math.nan, math.nan, None)
        self.retune()

    def retune(self) -> None:
        """The typed tuning again (a GA_* change, the mission, the autopilot's response)."""
        self.tuning = build_tuning(self.params, self.mission, self.preflight.shaping_tau_s,
                                   self._accuracy_m, self.tuning.guidance)
        if self.tuning.refused:
            self.announcer.say(f"guidance params refused: {self.tuning.refused}", WARNING)
        self.telemetry.period_s = self.tuning.telemetry_period_s
        self.setpoints.limits = self.tuning.limits
        self.params.changed = False

    def on_accuracy(self, accuracy_m: float) -> None:
        """PX4's ESTIMATOR_STATUS: the arrival tolerance follows pos_horiz_accuracy."""
        if not math.isfinite(accuracy_m) or accuracy_m < 0.0:
            return
        self._accuracy_m = accuracy_m
        tuned = self.tuning.with_accuracy(accuracy_m)
        if tuned is not None:
            self.tuning = tuned
            _log.info("arrival tolerance %.2f m (the estimate's horizontal accuracy %.2f m)",
                      tuned.guidance.arrive_tol_m, accuracy_m)

    def response_known(self) -> None:
        """The autopilot's velocity shaping read: the lead (the margin follows at the
        mission's start, from its v_r) and the tuning rebuilt, said once."""
        self.retune()
        tau = self.preflight.shaping_tau_s
        self.announcer.say(f"autopilot shaping {tau:.2f} s: "
                           f"lead +{self.tuning.response.extra_lead_s:.2f} s")
        self.announcer.event(self.observer.t_now(), f"response tau {tau:.3f}")

    def perceive_pending(self) -> None:
        """The queued scans through perception; the blind-sector check with what they saw."""
        if self.scans.perceive(self.feed) and self.state.phase is Phase.FLYING:
            self._update_blind()

    def _update_blind(self) -> None:
        """Unknown sectors in the direction of travel, as of the newest scan."""
        snap = self.observer.latest()
        self._blind = snap is None or self.feed.blind_in_direction(
            self.guide.direction_rad(snap, self.tuning),
            math.radians(self.config.blind_half_width_deg),
        )

    def inputs(self, t_s: float, now_wall_s: float, arrived: bool = False,
                blocked: bool = False, no_progress: bool = False) -> Inputs:
        """The machine's inputs now (autopilot ``t_s``, wall ``now_wall_s``)."""
        return self.observer.inputs(
            t_s, now_wall_s, self.profile, self.feed,
            blind_ahead=self.state.phase is Phase.FLYING and self._blind,
            start_requested=self.ground.start_due(t_s),
            abort_requested=self.ground.abort_requested,
            shutdown_requested=self.shutdown_requested,
            mission=self.mission_source.status,
            command=self.sequence.status if self.sequence else CommandStatus.IDLE,
            preflight=self.preflight.status,
            streaming_s=self.sender.streaming_s(t_s),
            arrived=arrived, blocked=blocked, no_progress=no_progress,
        )  # fmt: skip

    def tick(self, sample: PositionSample, now_wall_s: float, *, received: bool = True) -> None:
        """The stages for one position (module docstring); ``received`` False: a timer tick's
        dead-reckoned sample, which owes no answer and no latency sample."""
        snap = self.observer.snapshot(sample)
        t_ms, t_s = snap.t_ms, snap.t_s
        out: GuideOutput | None = None
        if self.state.phase is Phase.FLYING and self.mission is not None:
            out = self._guide(snap.t_s, self.guide.step(
                snap, self.feed.obstacles(t_s, snap.x_m, snap.y_m), self.mission, self.tuning))
        blocked = out is not None and out.mode is Mode.BLOCKED
        self._advance(t_s, now_wall_s, out is not None and out.mode is Mode.ARRIVED, blocked,
                      blocked and self.guide.stop is GuidanceStop.NO_PROGRESS)
        kind = self.setpoint_kind
        if kind is SetpointKind.GUIDANCE and out is None:
            kind = SetpointKind.HOVER  # entered FLYING on this tick: guidance starts next tick
        # Commands first, the answer last: a lockstep SITL steps on the answer.
        self._run_actions(now_wall_s)
        if kind is SetpointKind.NONE:
            self.sender.pause()
        else:
            self.sender.send(
                t_ms,
                out.setpoint
                if kind is SetpointKind.GUIDANCE and out is not None
                else self._hover(snap.altitude_m),
            )
        if received:
            if kind is SetpointKind.NONE:
                # Lockstep: the answer to every position. Else status at GA_TLM_HZ.
                self.telemetry.phase(t_ms, t_s, self.state.phase,
                                     every_time=self.config.lockstep_answer)
            else:
                self.counters.add_latency(self._wall() - now_wall_s,
                                          time.thread_time() - self.recv_cpu_s)
            self._answered_ms = max(self._answered_ms, t_ms)
        # Deferred work, after the answer went out: telemetry, rerun, then perception.
        if out is not None:
            self.telemetry.guidance(t_ms, t_s, out.diag)
            if self.sink is not None and t_s - self._frame_t_s >= RERUN_PERIOD_S - 1e-6:
                self._frame_t_s = t_s
                self._draw(t_s, snap.x_m, snap.y_m, out)
        self.guide.last_t_s = t_s
        if received:
            self.perceive_pending()

    def _guide(self, t_s: float, out: GuideOutput) -> GuideOutput:
        """Count the step, say a change of the guidance's mode."""
        self.counters.guidance_steps += 1
        if out.mode_changed:
            text = f"guidance {out.mode.name}"
            if out.mode is Mode.BLOCKED:
                # Which stop: a blocked target, or no progress (deadlock, a gap too narrow).
                text += f" ({self.guide.stop.name.lower().replace('_', ' ')})"
            self.announcer.say(text)
            self.announcer.event(t_s, f"guidance {out.mode.name}")
        return out

    def _hover(self, altitude_m: float) -> ShapedSetpoint:
        """Still horizontally, h held (no vertical motion without an altitude or a mission)."""
        h = self.mission.altitude_m if self.mission is not None else math.nan
        vz = altitude_hold_vz(altitude_m, h, self.tuning.shaping)
        return hover(vz, self.guide.psi_cmd_rad, self.tuning.shaping)

    def _draw(self, t_s: float, x_m: float, y_m: float, out: GuideOutput) -> None:
        """The rerun frame, drawn after the setpoint went out (never delays the autopilot)."""
        assert self.sink is not None
        assert self.mission is not None
        ref = self.mission.reference.sample(self.guide.state.s_m)
        # cast: sampled at the guidance state's s_m, an array of shape (1,), so arrays come back
        x_ref = cast("NDArray[np.float64]", ref.x_m)
        y_ref = cast("NDArray[np.float64]", ref.y_m)
        self.sink.log_guidance(
            t_s, x_m, y_m, out.psi_rad, (float(x_ref[0]), float(y_ref[0])), out.obstacles,
            out.diag, self.tuning.guidance.r_safe_m,
        )  # fmt: skip
        self.counters.frames_logged += 1

    def timer_tick(self, now_wall_s: float) -> None:
        """The guidance-rate tick when no position was answered for a period.

        Flying with a fresh position, guidance runs on the newest LOCAL_POSITION_NED
        dead-reckoned to the autopilot's newest time (ATTITUDE keeps that clock going), so the
        laws run at least at the guidance rate; otherwise the machine still runs (failsafes)
        and the stop stream continues."""
        period_s = 1.0 / self.config.guidance_rate_hz
        t_now = self.observer.t_now()
        recently = (
            now_wall_s - self.sender.last_wall_s < period_s * 0.99
            and t_now - self.sender.last_t_s < period_s * 0.99
        )
        newest = self.dispatcher.latest("LOCAL_POSITION_NED")
        fresh = newest is not None and self.observer.fresh(
            "LOCAL_POSITION_NED", now_wall_s, self.config.position_timeout_s
        )
        t_ms = round(t_now * 1000.0)
        if (
            newest is not None
            and t_ms <= self._answered_ms
            and self.observer.fresh("LOCAL_POSITION_NED", now_wall_s, QUIET_CLOCK_S)
            and not self.shutdown_requested
        ):
            return  # the autopilot's clock waits on the answer already sent: nothing is owed
        # No position to answer for a period: the scans queued since must not wait longer.
        self.perceive_pending()
        last_t_s = self.guide.last_t_s
        if (
            not recently
            and fresh
            and self.state.phase is Phase.FLYING
            and newest is not None
            and t_ms > int(newest.time_boot_ms)
            and (math.isnan(last_t_s) or t_ms > round(last_t_s * 1000.0))
        ):
            self.tick(PositionSample.of(newest).extrapolated(t_ms), now_wall_s, received=False)
            self.counters.timer_setpoints += 1
            return
        self._advance(t_now, now_wall_s, False, False)
        kind = self.setpoint_kind
        if kind is SetpointKind.GUIDANCE:
            kind = SetpointKind.HOVER  # no position to fly on: hold still rather than fly blind
        if kind is not SetpointKind.NONE and newest is not None and (
            self._actions or not recently
        ):
            altitude_m = math.nan
            if fresh:
                altitude_m = self.observer.snapshot(PositionSample.of(newest)).altitude_m
            # Stamped with the autopilot's newest time (ATTITUDE runs on when positions stop).
            self.sender.send(max(int(newest.time_boot_ms), t_ms), self._hover(altitude_m))
            self.counters.timer_setpoints += 1
        self._run_actions(now_wall_s)

    def _advance(self, t_s: float, now_wall_s: float, arrived: bool, blocked: bool,
                 no_progress: bool = False) -> None:
        """Follow the commands and reads in flight, then step the machine; its actions are
        carried out by :meth:`_run_actions` before this tick's answer goes out."""
        if self.sequence is not None:
            self.sequence.update(now_wall_s)
        self.mission_source.tick(now_wall_s)
        if self.preflight.tick(now_wall_s):
            self.response_known()
        if self.params.changed:
            self.retune()
        inputs = self.inputs(t_s, now_wall_s, arrived, blocked, no_progress)
        self.ground.taken(inputs.start_requested)
        self._link_events(inputs)
        before = self.state
        out = step(self.state, inputs, self._machine_config())
        self.state = out.state
        if out.state.phase is Phase.RESUMING and before.phase is Phase.HELD:
            # The hold request of HELD may still be resent (its first copies lost in the
            # cut); arriving after the resume it would take the vehicle out of offboard.
            if self.sequence is not None:
                self.sequence.cancel()
            self.sequence = None
        self.setpoint_kind = out.setpoint
        self._actions, self._actions_t_s = out.actions, t_s
        if out.state.phase is not before.phase or out.state.reason is not before.reason:
            self._say_change(t_s, out.state)

    def _say_change(self, t_s: float, state: MachineState) -> None:
        text = state.phase.value
        if state.reason is not StopReason.NONE:
            text += f" ({state.reason.value})"
        why = self.mission_source.error if state.reason is StopReason.MISSION_FAILED else ""
        if why:
            text += f": {why}"  # why, in full in the log
        stopped = state.phase in (Phase.STOPPED, Phase.STOOD_DOWN)
        self.announcer.say(text, WARNING if stopped else mavlink.MAV_SEVERITY_INFO)
        if why:
            # Why (a STATUSTEXT is 50 characters: the whole text goes to the log line).
            self.announcer.say(why, WARNING)
        self.telemetry.phase_changed(round(t_s * 1000.0), state.reason)
        self.announcer.event(t_s, state.phase.value)

    def _machine_config(self) -> MachineConfig:
        profile, mission = self.profile, self.mission
        return MachineConfig(
            mode_before_arm=bool(profile and profile.mode_before_arm),
            stream_before_offboard_s=profile.stream_before_offboard_s if profile else 1.0,
            takeoff_alt_m=mission.altitude_m if mission else 5.0,
            takeoff_tolerance_m=self.config.takeoff_tolerance_m,
            phase_timeout_s=self.config.phase_timeout_s,
            on_arrival=mission.on_arrival if mission else OnArrival.HOLD,
            resume_s=self.tuning.resume_s,
            require_fresh_scan=self.config.require_obstacle_data,
        )

    def _link_events(self, inputs: Inputs) -> None:
        if inputs.link_up and not self._link_was_up:
            self.announcer.say("autopilot link up")
            self.announcer.event(inputs.t_s, "link up")
            if not self._ready_sent and self.notifier is not None:
                self.notifier.ready("link up")
            self._ready_sent = True
            self.rates.request()
            self._request_origin()
        elif self._link_was_up and not inputs.link_up:
            self.announcer.say(
                f"autopilot link lost (silent {self.config.heartbeat_timeout_s:g} s)",
                mavlink.MAV_SEVERITY_CRITICAL,
            )
            self.announcer.event(inputs.t_s, "link lost")
            self.commands.cancel_all()
        self._link_was_up = inputs.link_up

    def _request_origin(self) -> None:
        for spec in origin_requests((self.config.target_system, self.config.target_component)):
            self.commands.start(spec)

    def _run_actions(self, now_wall_s: float) -> None:
        actions, self._actions = self._actions, ()
        for action in actions:
            self._act(action, self._actions_t_s, now_wall_s)

    def _act(self, action: Action, t_s: float, now_wall_s: float) -> None:
        profile = self.profile
        if action is Action.LOAD_MISSION:
            self.mission = None
            self._request_origin()  # asked again: the origin may have been set since link up
            self.mission_source.start(now_wall_s)
            if profile is not None:  # a start needs the link, so a profile
                self.preflight.start(profile, self.tuning.offboard_loss_max_s,
                                     self.tuning.offboard_loss_set, now_wall_s)
        elif action is Action.START_GUIDANCE:
            self._start_guidance(t_s)
        elif action is Action.RESUME_GUIDANCE:
            self._resume_guidance(t_s)
        elif profile is not None:
            altitude_m = self.mission.altitude_m if self.mission else 5.0
            target = (self.config.target_system, self.config.target_component)
            specs = action_commands(profile, action, target, altitude_m,
                                    self.observer.home_alt_amsl_m())
            self.sequence = CommandSequence(self.commands, specs, action.value, now_wall_s)

    def _start_guidance(self, t_s: float) -> None:
        mission = self.mission_source.mission() if self.mission is None else self.mission
        self.mission = mission
        self.retune()
        # A multicopter hovering at S has no ground track: psi of the laws is free, and the
        # paper starts along the path (example 1: atan2(15, 21)). The nose may point anywhere
        # (PX4 SIH boots facing north, 35.5 degrees off example 1's path): psi from the yaw
        # would first fly a detour the paper's start does not. The yaw follows psi (GA_YAW_KP).
        self.guide.start(float(mission.reference.sample(0.0).psi_rad))
        self.tracking_start_t_s = t_s
        self.feed.reset()
        self._update_blind()
        if self.sink is not None:
            self.sink.log_mission(mission.path_xy_m, mission.target_xy_m,
                                  self.tuning.guidance.r_mc_m)

    def _resume_guidance(self, t_s: float) -> None:
        """RESUMING -> FLYING: from where the vehicle is, the reference re-joined at the
        nearest point ahead of where it was, the avoidance state (mode, side, episode, the
        progress watch) rebuilt from the scans since the hold, not carried over."""
        lpn = self.dispatcher.latest("LOCAL_POSITION_NED")
        if self.mission is None or lpn is None:  # pragma: no cover - RESUMING implies both
            return
        snap = self.observer.snapshot(PositionSample.of(lpn))
        s_was = self.guide.s_m
        s_m = float(self.mission.reference.closest_s(snap.x_m, snap.y_m, s_min_m=s_was))
        self.guide.start(math.nan, s_m)
        self._update_blind()
        self.counters.resumes += 1
        self.announcer.say(f"resumed at s {s_m:.1f} m (was {s_was:.1f})")
        self.announcer.event(t_s, f"resumed s {s_m:.2f}")

    def position_overdue(self) -> bool:
        period_s = 1.0 / self.config.guidance_rate_hz
        return (
            self.dispatcher.autopilot_age_s("LOCAL_POSITION_NED") >= 0.5 * period_s
            and self.observer.t_now() - self.sender.last_t_s >= 0.99 * period_s
        )
