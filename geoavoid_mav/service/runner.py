"""The service's I/O shell: one outer loop around the pure state machine and the guidance core.

Per received LOCAL_POSITION_NED (the autopilot clock, ``time_boot_ms``),
:meth:`Service.on_position`:

1. builds the vehicle state in the paper's frame (ENU, psi CCW from east) through
   :mod:`geoavoid_mav.frames`, and the sensed obstacles from the perception tracker;
2. runs the guidance core (Eq. 8 / 30 / 31 with the selection rule of Eq. 32) when flying;
3. steps the state machine (:func:`geoavoid_mav.service.machine.step`) with the freshness
   flags (wall clock, dispatcher), the autopilot's mode and the guidance mode;
4. sends the tick's commands, then exactly one answer stamped with that time_boot_ms (the
   lockstep contract, docs/sitl.md): a SET_POSITION_TARGET_LOCAL_NED (horizontal velocity
   and yaw rate from guidance, vz from a saturated P term holding the flight altitude h, or a
   hover), or, when the machine says NONE (no setpoint: one would abort ArduPilot's GUIDED
   take-off), NAMED_VALUE_FLOAT ``GA_PHASE``. The answer goes last so that a lockstep SITL has
   handled the commands before the answer lets it step (loopback UDP keeps the order).

A mission start (MAV_CMD_MISSION_START) begins at the first LOCAL_POSITION_NED at or after the
next whole multiple of ``start_align_ms`` of autopilot time: the operator's command lands at a
wall-clock-dependent time, the SITL's schedules repeat every second, so an aligned start makes
the flight's whole timeline a function of the simulated clock only.

The outer loop (:meth:`Service.run`) is the only place that paces on ``time.monotonic``: it
drains the link, runs a timer tick at the guidance rate when no position arrived (so
failsafes and the zero-velocity stream still act when the autopilot's stream stops), resends
commands, sends the 1 Hz HEARTBEAT, pings the systemd watchdog and handles SIGTERM (hold, then
exit within 2 s).
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np

from geoavoid_mav.errors import LinkError
from geoavoid_mav.frames import enu_from_ned, psi_enu_from_yaw_ned, wrap_pi
from geoavoid_mav.guidance import (
    GuidanceParams,
    GuidanceState,
    Mode,
    Obstacles,
    VehicleState,
    guidance_step,
)
from geoavoid_mav.guidance import StopReason as GuidanceStop
from geoavoid_mav.logsetup import PACED, get_logger
from geoavoid_mav.mavlink.commands import (
    CommandResult,
    CommandSender,
    CommandSpec,
    message_interval_command,
)
from geoavoid_mav.mavlink.dispatcher import Dispatcher
from geoavoid_mav.mavlink.link import MavlinkLink, SigningConfig
from geoavoid_mav.mavlink.messages import (
    SERVICE_COMPONENT_ID,
    SYSTEM_ID,
    mavlink,
    param_id_text,
)
from geoavoid_mav.mavlink.modes import FlightMode
from geoavoid_mav.mavlink.param_check import CheckState, ParamCeilingCheck
from geoavoid_mav.mavlink.profiles import AutopilotProfile, profile_for_autopilot
from geoavoid_mav.mavlink.setpoints import SetpointLimits, SetpointWriter
from geoavoid_mav.mavlink.signing import load_signing_key
from geoavoid_mav.service.config import ServiceConfig
from geoavoid_mav.service.machine import (
    RESTING_PHASES,
    Action,
    CommandStatus,
    Inputs,
    MachineConfig,
    MachineState,
    MissionStatus,
    OnArrival,
    Phase,
    SetpointKind,
    StopReason,
    can_start,
    step,
)
from geoavoid_mav.service.params import (
    NO_ALLOWANCE,
    PARAM_SPECS,
    ParamSpec,
    ParamStore,
    ResponseAllowance,
)
from geoavoid_mav.service.telemetry import (
    altitude_hold_vz_up,
    named_values,
    phase_answer,
    statustext,
    stop_answer,
)

if TYPE_CHECKING:
    from geoavoid_mav.service.visual import RerunSink

Message = mavlink.MAVLink_message

_log = get_logger("serve")
_PARAM_BY_NAME: dict[str, ParamSpec] = {spec.name: spec for spec in PARAM_SPECS}
#: STATUSTEXT severity -> logging level of the same line in the journal
_LOG_LEVEL_OF_SEVERITY: dict[int, int] = {
    mavlink.MAV_SEVERITY_EMERGENCY: 50,
    mavlink.MAV_SEVERITY_ALERT: 50,
    mavlink.MAV_SEVERITY_CRITICAL: 50,
    mavlink.MAV_SEVERITY_ERROR: 40,
    mavlink.MAV_SEVERITY_WARNING: 30,
    mavlink.MAV_SEVERITY_NOTICE: 20,
}
SHUTDOWN_GRACE_S = 1.5  # SIGTERM: hold, then exit within 2 s
DT_MIN_S = 1e-3  # guidance period bounds: a duplicate or late sample never gives dt 0 or huge
DT_MAX_S = 0.1
RERUN_PERIOD_S = 0.04  # rerun frames at 25 Hz of autopilot time: drawing costs milliseconds
RX_STATUS_PERIOD_S = 1.0  # wall: NAMED_VALUE_INT "RX_BAD", the dropped-input total
RX_LOG_PERIOD_S = 5.0  # wall: the "rx dropped" log line, when the counts changed
#: wall: a timer tick waits this long for the next LOCAL_POSITION_NED while the autopilot's
#: clock has not passed the one answered last (a lockstep SITL waits for the answer before it
#: steps), so a loaded machine's stall adds no wall-timed tick; the stop stream resumes after it.
QUIET_CLOCK_S = 0.1
HEADING_SPEED_MPS = 0.5  # below this the ground track's direction is not a heading
#: The arrival tolerance follows the autopilot's own horizontal accuracy of its estimate
#: (ESTIMATOR_STATUS.pos_horiz_accuracy, PX4) up to this: judging arrival to GA_ARR_TOL
#: (0.1 m) on an estimate PX4 rates at 0.29 m judged its noise (the estimate jumped 0.3-0.5 m
#: near T and the final approach ended "no progress" short of it). Beyond this the estimate is
#: too poor to call an arrival at all: the tolerance stays here and the vehicle keeps trying.
ARRIVE_TOL_MAX_M = 0.5
#: A change of the accuracy smaller than this does not rebuild the guidance parameters.
ARRIVE_TOL_STEP_M = 0.05
#: A start waits for the autopilot's estimate to be settled, when it says (PX4's
#: ESTIMATOR_STATUS): these flags set (attitude, horizontal velocity, absolute horizontal and
#: vertical position) ...
ESTIMATE_FLAGS_NEEDED = (
    mavlink.ESTIMATOR_ATTITUDE
    | mavlink.ESTIMATOR_VELOCITY_HORIZ
    | mavlink.ESTIMATOR_POS_HORIZ_ABS
    | mavlink.ESTIMATOR_POS_VERT_ABS
)
#: ... none of these (a position held constant for want of aiding, a GPS glitch, an
#: accelerometer fault) ...
ESTIMATE_FLAGS_BAD = (
    mavlink.ESTIMATOR_CONST_POS_MODE | mavlink.ESTIMATOR_GPS_GLITCH | mavlink.ESTIMATOR_ACCEL_ERROR
)
#: ... and the horizontal accuracy within this (PX4 SIH: 0.29 m once settled).
ESTIMATE_ACCURACY_MAX_M = 1.0
#: An ESTIMATOR_STATUS older than this (wall seconds) says nothing: PX4 streams it at 1 Hz or
#: more, an autopilot that never sends it (ArduPilot, our personalities) is not judged.
ESTIMATE_STATUS_MAX_AGE_S = 5.0
#: Datagrams parsed per receive call: between two calls the loop checks its tick deadline, so
#: a flood of other messages (2 000/s in the latency bench) never holds a setpoint back for
#: more than this many parses (about 15 us each).
RECV_CHUNK_DATAGRAMS = 16
#: wall: the timer tick waits for the socket to be drained (a LOCAL_POSITION_NED may be queued
#: behind a burst, and judging freshness before reading it would stop a flight on data that
#: has arrived), but never longer than this past its deadline.
TICK_DEFER_MAX_S = 0.1
#: Scans of one sender (system, component) received but not yet through perception (each
#: waits at most for the next answer); beyond this that sender's oldest is dropped and counted
#: (``scans_dropped``): a backlog of older scans is worth less than the newest, and a sender
#: flooding scans (hostile input) only ever evicts its own, never the autopilot's.
MAX_PENDING_SCANS = 8
#: All senders together, the same way (the sender with the most waiting loses its oldest).
MAX_PENDING_SCANS_TOTAL = 64


class Notifier(Protocol):
    """The sd_notify client (geoavoid_mav/service/sdnotify.py) as the loop uses it."""

    def ready(self, status: str = "") -> None: ...
    def status(self, text: str) -> None: ...
    def watchdog_if_due(self) -> bool: ...
    def stopping(self) -> None: ...


class ObstacleFeed(Protocol):
    """Perception as the service uses it (ENU frame, seconds of autopilot time).

    ``on_scan`` takes OBSTACLE_DISTANCE / DISTANCE_SENSOR with the pose at the scan's time and
    returns False (counted by the feed) for a scan it rejected; ``obstacles`` gives the tracked
    obstacles nearest to the vehicle at (``x_m``, ``y_m``) as the guidance core's arrays
    (N = 1); ``last_scan_wall_s`` / ``last_scan_t_s``
    the wall / autopilot time of the newest accepted scan (-inf before any);
    ``blind_in_direction`` whether unknown sectors cover the cone of half-width
    ``half_width_rad`` around ENU direction ``direction_rad``.
    """

    def on_scan(
        self, msg: Message, t_s: float, x_m: float, y_m: float, psi_rad: float, wall_s: float
    ) -> bool: ...
    def obstacles(self, t_s: float, x_m: float, y_m: float) -> Obstacles: ...
    def last_scan_wall_s(self) -> float: ...
    def last_scan_t_s(self) -> float: ...
    def blind_in_direction(self, direction_rad: float, half_width_rad: float) -> bool: ...
    def reset(self) -> None: ...


@dataclass(frozen=True)
class LoadedMission:
    """What the flight needs of a downloaded mission (ENU metres, m/s, metres up).

    ``reference``: the path (``length_m``, ``sample(s_m)``), ``target_xy_m``: T,
    ``altitude_m``: h, ``speed_mps``: v_r, ``final_approach_m`` (Eq. 31), ``on_arrival``.
    """

    reference: object
    target_xy_m: tuple[float, float]
    altitude_m: float
    speed_mps: float
    final_approach_m: float
    on_arrival: OnArrival
    path_xy_m: tuple[tuple[float, float], ...]


class MissionSource(Protocol):
    """Downloads the autopilot's mission without blocking (see :mod:`.mission_source`)."""

    def start(self, now_wall_s: float) -> None: ...
    def on_message(self, msg: Message) -> bool: ...
    def tick(self, now_wall_s: float) -> None: ...
    @property
    def status(self) -> MissionStatus: ...
    @property
    def error(self) -> str: ...
    def mission(self) -> LoadedMission: ...


@dataclass(frozen=True)
class PositionSample:
    """A LOCAL_POSITION_NED's fields (same names, NED metres and m/s, ms of autopilot time);
    :meth:`extrapolated` dead-reckons it between samples for the guidance-rate timer tick."""

    time_boot_ms: int
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float

    @classmethod
    def of(cls, msg: Message) -> PositionSample:
        return cls(
            int(msg.time_boot_ms),
            float(msg.x),
            float(msg.y),
            float(msg.z),
            float(msg.vx),
            float(msg.vy),
            float(msg.vz),
        )

    def extrapolated(self, time_boot_ms: int) -> PositionSample:
        dt = (time_boot_ms - self.time_boot_ms) / 1000.0
        return replace(
            self,
            time_boot_ms=time_boot_ms,
            x=self.x + self.vx * dt,
            y=self.y + self.vy * dt,
            z=self.z + self.vz * dt,
        )


class _Sequence:
    """Runs a profile's command sequence one command after another (each must be ACCEPTED).

    A refusal of a *resent* command is not taken as a failure: over a lossy link the first
    copy may have been carried out and its ACK lost, and the copy is then refused (a second
    NAV_TAKEOFF in the climb: ArduCopter's ``do_user_takeoff`` refuses once airborne). The
    machine judges by the vehicle's state instead (the HEARTBEAT's arming and mode, the
    altitude), bounded by the phase timeout."""

    def __init__(self, sender: CommandSender, specs: tuple, label: str, now_wall_s: float) -> None:
        self._sender = sender
        self._specs = list(specs)
        self.label = label
        self.status = CommandStatus.PENDING
        self.error = ""
        self._pending = sender.start(self._specs.pop(0), now_s=now_wall_s) if self._specs else None
        if self._pending is None:
            self.status = CommandStatus.ACCEPTED

    def cancel(self) -> None:
        """Stop it: the command in flight is no longer resent, the rest never sent."""
        if self._pending is not None:
            self._sender.cancel(self._pending)
            self._pending = None
        self._specs.clear()

    def update(self, now_wall_s: float) -> None:
        pending = self._pending
        if pending is None or not pending.done:
            return
        refused_resend = pending.attempts > 1 and pending.result not in (
            CommandResult.ACCEPTED, CommandResult.TIMEOUT, CommandResult.CANCELLED
        )
        if pending.result is not CommandResult.ACCEPTED and not refused_resend:
            self.status = CommandStatus.FAILED
            result = pending.result.name if pending.result is not None else "?"
            self.error = f"{pending.spec.name}: {result}"
            self._pending = None
            return
        if self._specs:
            self._pending = self._sender.start(self._specs.pop(0), now_s=now_wall_s)
        else:
            self._pending = None
            self.status = CommandStatus.ACCEPTED


#: Latency samples the summary's percentiles are taken over: the newest 65 536 (about 22 min
#: at 50 Hz; each ring about 1 MB full). A flight shorter than that sees every sample, as before.
LATENCY_WINDOW = 1 << 16


@dataclass(frozen=True)
class LatencyPercentiles:
    """Percentiles of one latency ring, milliseconds (NaN when it is empty)."""

    median_ms: float
    p99_ms: float


@dataclass
class Counters:
    """What the service counted since start (read by tests and the final log line)."""

    setpoints: int = 0
    guidance_steps: int = 0
    timer_setpoints: int = 0
    scans_rejected: int = 0
    commands_refused: int = 0
    frames_logged: int = 0
    setpoints_link_down: int = 0  # must stay 0: no setpoint while the heartbeat is lost
    scans_dropped: int = 0  # pending scans dropped unprocessed (MAX_PENDING_SCANS)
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
        self.config = config
        self.link = link
        self.params = params
        self.feed = obstacles
        self.mission_source = mission_source
        self.notifier = notifier
        self.sink = sink
        self._wall = wall_clock
        self.dispatcher = Dispatcher(
            vehicle_system=config.target_system, autopilot_component=config.target_component
        )
        self.commands = CommandSender(
            link, resend_s=config.command_timeout_s, retries=config.command_retries
        )
        self.setpoints = SetpointWriter(link, (config.target_system, config.target_component))
        self.profile: AutopilotProfile | None = None
        self.state = MachineState()
        self.counters = Counters()
        self.exit_requested = False
        self._sequence: _Sequence | None = None
        #: the pre-flight check of the autopilot's offboard-loss timeout (started with LOADING)
        self.preflight: ParamCeilingCheck | None = None
        self._preflight_reported = False
        #: reads of the autopilot's velocity-shaping parameters (profile.response), if any
        self._response_reads: tuple[ParamCeilingCheck, ...] = ()
        self._shaping_tau_s = math.nan  # the autopilot's velocity-shaping time constant
        self.response = NO_ALLOWANCE
        self._start_requested = False
        self._start_at_ms = -math.inf  # autopilot ms at or after which a requested start begins
        self._answered_ms = -1  # time_boot_ms of the last LOCAL_POSITION_NED answered
        self._abort_requested = False
        self._shutdown_requested = False
        self._shutdown_wall_s = math.inf
        self._link_was_up = False
        self._ready_sent = False
        self._rates_requested_wall_s = math.nan
        self._rates_checked_wall_s = -math.inf
        self._rates_reported = False
        self._mission: LoadedMission | None = None
        self._guidance = GuidanceState.initial(1)
        self._gparams: GuidanceParams | None = None
        self._last_t_s = math.nan
        self._last_sent_wall_s = -math.inf
        self._last_sent_t_s = -math.inf
        self._stream_since_t_s = math.nan
        self._telemetry_t_s = -math.inf
        self._tlm_period_s = 0.5  # 1 / GA_TLM_HZ (set by _rebuild_params)
        self._phase_sent_t_s = -math.inf  # autopilot s of the last GA_PHASE sent
        self._tlm_governed = False  # an obstacle governed at the last telemetry sample
        self._in_auto = False  # the autopilot's heartbeat shows AUTO (mission) mode
        self._recv_wall_s = 0.0
        self._recv_cpu_s = 0.0
        #: (msg, t_s, x_m, y_m, psi_rad, wall_s) of each scan received and not yet perceived
        self._pending_scans: collections.deque[tuple] = collections.deque()
        self._last_mode = Mode.TRACK
        self._psi_cmd = math.nan
        #: the autopilot's horizontal accuracy of its estimate (ESTIMATOR_STATUS; NaN: none)
        self._pos_accuracy_m = math.nan
        self._yaw_rate_enu = 0.0
        self._cmd_v = (0.0, 0.0)
        self._blind = True
        self._pending_frame: tuple | None = None
        self._frame_t_s = -math.inf
        self._yaw_kp = 2.0
        self._lead_s = 0.3
        self._lag_margin_m = 0.0
        self.tracking_start_t_s = math.nan
        self.events: list[tuple[float, str]] = []  # (autopilot t_s, text) of each state change
        self._rebuild_params()

    # ------------------------------------------------------------------ configuration

    def _rebuild_params(self) -> None:
        fields = self.params.guidance_fields()
        mission = self._mission
        if mission is not None:
            fields["v_ref_mps"] = mission.speed_mps
            if mission.final_approach_m > 0.0:
                # 0 on the vehicle is "GA_FIN_APP": ArduCopter stores no NAV_WAYPOINT param2,
                # so the upload sets the mission's value there instead.
                fields["final_approach_m"] = mission.final_approach_m
        # One tau: the safety layer allows for the same velocity-loop lag the service leads,
        # the autopilot's velocity shaping included (read before the flight).
        self.response = ResponseAllowance.of(
            self._shaping_tau_s, mission.speed_mps if mission is not None else 0.0
        )
        if mission is None and math.isfinite(self._shaping_tau_s):
            # v_r not known yet: the margin waits for the mission (rebuilt at its start).
            self.response = replace(self.response, extra_margin_m=0.0)
        lead_s = self.params.by_field()["lead_s"] + self.response.extra_lead_s
        fields["barrier_lag_s"] = lead_s
        fields["arrive_tol_m"] = self._arrive_tol_m(
            fields["arrive_tol_m"], fields["final_approach_m"]
        )
        try:
            self._gparams = GuidanceParams.defaults(**fields)
        except Exception as error:  # a GA_* combination the core refuses (d_active > d_detect)
            self._say(f"guidance params refused: {error}", mavlink.MAV_SEVERITY_WARNING)
            if self._gparams is None:
                raise
        by_field = self.params.by_field()
        self._yaw_kp = by_field["yaw_kp_per_s"]
        self._lead_s = lead_s
        self._lag_margin_m = by_field["lag_margin_m"] + self.response.extra_margin_m
        self._tlm_period_s = 1.0 / by_field["tlm_hz"]
        self.setpoints.limits = SetpointLimits(
            v_max_mps=by_field["v_max_mps"],
            vz_max_mps=by_field["vz_max_mps"],
            yaw_rate_max_rad_s=by_field["omega_max_rad_s"],
        )
        self.params.changed = False

    def _machine_config(self) -> MachineConfig:
        profile = self.profile
        mission = self._mission
        return MachineConfig(
            mode_before_arm=bool(profile and profile.mode_before_arm),
            stream_before_offboard_s=profile.stream_before_offboard_s if profile else 1.0,
            takeoff_alt_m=mission.altitude_m if mission else 5.0,
            takeoff_tolerance_m=self.config.takeoff_tolerance_m,
            phase_timeout_s=self.config.phase_timeout_s,
            on_arrival=mission.on_arrival if mission else OnArrival.HOLD,
            resume_s=self.params.by_field()["resume_s"],
            require_fresh_scan=self.config.require_obstacle_data,
        )

    # ------------------------------------------------------------------ messages

    def handle(self, msg: Message, now_wall_s: float) -> None:
        """One received message (the outer loop calls this for each)."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        if self.commands.on_message(msg) is not None:
            return
        if kind == "COMMAND_LONG" and self._for_me(msg):
            self._on_command(msg)
            return
        if kind.startswith("PARAM_") and kind != "PARAM_VALUE" and self._for_me(msg):
            self._on_param(msg)
            return
        if kind.startswith("MISSION_") and self.mission_source.on_message(msg):
            return
        preflight = self.preflight
        if kind == "PARAM_VALUE" and preflight is not None and preflight.on_message(msg):
            self._report_preflight()
        if kind == "PARAM_VALUE" and any(r.on_message(msg) for r in self._response_reads):
            self._apply_response()
        if not self.dispatcher.handle(msg, now_wall_s):
            return
        if kind == "HEARTBEAT" and self.profile is None:
            self.profile = profile_for_autopilot(int(msg.autopilot))
            self._say(f"autopilot {self.profile.name} found")
        if kind == "HEARTBEAT" and self.profile is not None:
            self._watch_auto(msg)
        elif kind in ("OBSTACLE_DISTANCE", "DISTANCE_SENSOR"):
            self._on_scan(msg, now_wall_s)
        elif kind == "LOCAL_POSITION_NED":
            self.on_position(msg, now_wall_s)
        elif kind == "ESTIMATOR_STATUS":
            self._on_estimator_status(msg)
        elif kind == "ATTITUDE" and self._position_overdue():
            # Positions stopped but the autopilot's clock runs on: tick on its time, so the
            # failsafe and the zero-velocity stream keep pace with it in lockstep too.
            self.timer_tick(now_wall_s)

    def _arrive_tol_m(self, base_m: float, final_approach_m: float) -> float:
        """GA_ARR_TOL, or the estimate's horizontal accuracy when the autopilot reports a
        larger one (at most ARRIVE_TOL_MAX_M, and below the final approach radius, as the
        guidance core requires)."""
        accuracy_m = self._pos_accuracy_m
        if not math.isfinite(accuracy_m) or accuracy_m <= base_m:
            return base_m
        widened_m = min(ARRIVE_TOL_MAX_M, accuracy_m)
        return widened_m if widened_m < final_approach_m else base_m

    def _on_estimator_status(self, msg: Message) -> None:
        """PX4's ESTIMATOR_STATUS: the arrival tolerance follows pos_horiz_accuracy (changes
        under ARRIVE_TOL_STEP_M leave the guidance parameters as they are)."""
        accuracy_m = float(msg.pos_horiz_accuracy)
        if not math.isfinite(accuracy_m) or accuracy_m < 0.0:
            return
        self._pos_accuracy_m = accuracy_m
        gparams = self._gparams
        if gparams is None:
            return  # applied when the parameters are built
        new_m = self._arrive_tol_m(self.params.by_field()["arrive_tol_m"], gparams.final_approach_m)
        if abs(new_m - gparams.arrive_tol_m) < ARRIVE_TOL_STEP_M:
            return
        self._gparams = replace(gparams, arrive_tol_m=new_m)
        _log.info("arrival tolerance %.2f m (the estimate's horizontal accuracy %.2f m)",
                  new_m, accuracy_m)

    def _estimate_unsettled(self, now_wall_s: float) -> str:
        """Why the autopilot's own estimate is not yet one to start a flight on ("" if it is, or
        if the autopilot does not say). PX4's local position is not at home after boot and
        settles only later (20 s after boot, at rest: (-3.8, -13.1) m with home at (0, 0)); a
        mission placed and judged on it would start from a wrong place."""
        if self.dispatcher.age_s("ESTIMATOR_STATUS", now_wall_s) > ESTIMATE_STATUS_MAX_AGE_S:
            return ""
        status = self.dispatcher.latest("ESTIMATOR_STATUS")
        if status is None:
            return ""
        flags = int(status.flags)
        if flags & ESTIMATE_FLAGS_NEEDED != ESTIMATE_FLAGS_NEEDED:
            return f"flags 0x{flags:x} lack 0x{ESTIMATE_FLAGS_NEEDED & ~flags:x}"
        if flags & ESTIMATE_FLAGS_BAD:
            return f"flags 0x{flags:x} have 0x{flags & ESTIMATE_FLAGS_BAD:x}"
        accuracy_m = float(status.pos_horiz_accuracy)
        if not accuracy_m <= ESTIMATE_ACCURACY_MAX_M:
            return f"horizontal accuracy {accuracy_m:.2f} m > {ESTIMATE_ACCURACY_MAX_M:g} m"
        return ""

    def _watch_auto(self, heartbeat: Message) -> None:
        """The mission the service's operators upload is plain NAV_WAYPOINT items: a ground
        station's "start mission" (AUTO) flies it with no avoidance. Said at once, CRITICAL."""
        assert self.profile is not None
        in_auto = self.profile.flight_mode(heartbeat) is FlightMode.MISSION
        if in_auto and not self._in_auto:
            self._say("AUTO flies the mission WITHOUT avoidance", mavlink.MAV_SEVERITY_CRITICAL)
            self.events.append((self._t_now(), "autopilot AUTO"))
        self._in_auto = in_auto

    def _for_me(self, msg: Message) -> bool:
        system = int(getattr(msg, "target_system", 0))
        component = int(getattr(msg, "target_component", 0))
        return system in (0, SYSTEM_ID) and component in (0, SERVICE_COMPONENT_ID)

    def _on_command(self, msg: Message) -> None:
        command = int(msg.command)
        if int(msg.target_component) != SERVICE_COMPONENT_ID:
            return  # broadcast commands are the autopilot's to answer
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if command == mavlink.MAV_CMD_MISSION_START:
            inputs = self._inputs(self._t_now(), self._wall())
            if self._start_requested or self.state.phase not in RESTING_PHASES:
                # A retried START (its ACK lost on the way back) or a duplicate: the flight it
                # asked for is under way, so the same answer again and no second flight.
                result = mavlink.MAV_RESULT_ACCEPTED
            elif self.rate_problems:
                result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
                # The 50-character STATUSTEXT says which; the log has every rate in full.
                self._say(
                    "start refused: low rate: " + "; ".join(self.rate_problems),
                    mavlink.MAV_SEVERITY_WARNING,
                )
            elif unsettled := self._estimate_unsettled(self._wall()):
                result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
                self._say(f"start refused: estimate not settled: {unsettled}",
                          mavlink.MAV_SEVERITY_WARNING)
            elif can_start(self.state, inputs):
                self._start_requested = True
                align = self.config.start_align_ms
                if align > 0:
                    t_ms = round(self._t_now() * 1000.0)
                    self._start_at_ms = (t_ms // align + 1) * align
                else:
                    self._start_at_ms = -math.inf
                result = mavlink.MAV_RESULT_ACCEPTED
                _log.info("mission start accepted from %d/%d",
                          msg.get_srcSystem(), msg.get_srcComponent())
            else:
                result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
                # "start refused in LOADING" (busy) is what a retried start reads as begun.
                text = f"start refused in {self.state.phase.value}"
                if not inputs.link_up:
                    text = "start refused: no autopilot heartbeat"
                elif not inputs.position_fresh:
                    text = "start refused: no fresh LOCAL_POSITION_NED"
                self._say(text, mavlink.MAV_SEVERITY_WARNING)
        elif command == mavlink.MAV_CMD_DO_PAUSE_CONTINUE:
            if float(msg.param1) == 0.0:
                self._abort_requested = True
                result = mavlink.MAV_RESULT_ACCEPTED
                _log.warning("abort requested by %d/%d in %s", msg.get_srcSystem(),
                             msg.get_srcComponent(), self.state.phase.value)
            else:
                # Continue is refused: the service never resumes a flight by itself.
                result = mavlink.MAV_RESULT_DENIED
        self.link.send(
            mavlink.MAVLink_command_ack_message(
                command=command,
                result=result,
                progress=0,
                result_param2=0,
                target_system=msg.get_srcSystem(),
                target_component=msg.get_srcComponent(),
            )
        )

    def _on_param(self, msg: Message) -> None:
        spec = None
        if msg.get_type() == "PARAM_SET":
            spec = _PARAM_BY_NAME.get(param_id_text(msg.param_id))
        before = self.params.value(spec.name) if spec is not None else math.nan
        replies, reason = self.params.handle(msg)
        if spec is not None:
            after = self.params.value(spec.name)
            if after != before:  # float32 on the wire: "changed" below 1e-6 is the rounding
                level = 20 if not math.isclose(before, after, rel_tol=1e-6) else 10
                _log.log(level, "parameter %s = %g %s (was %g), set by %d/%d", spec.name, after,
                         spec.unit, before, msg.get_srcSystem(), msg.get_srcComponent())
        for reply in replies:
            self.link.send(reply)
        if reason:
            # One rate-limit key for every refusal: hostile input varies the text endlessly.
            self._say(reason[:50], mavlink.MAV_SEVERITY_WARNING, log_key="parameter refused")
        if self.params.changed:
            self._rebuild_params()

    def _on_scan(self, msg: Message, now_wall_s: float) -> None:
        """Queue a scan with the pose and times of its arrival; perception runs after the next
        answer went out (:meth:`_perceive_pending`), so a scan's ~1 ms of perception never
        delays the setpoint of a LOCAL_POSITION_NED queued behind it. The obstacles it yields
        are used from the tick after (the scans are 10 Hz, so their age grows by one period
        at most). Deterministic in lockstep: a scan is perceived after the answer to the
        first LOCAL_POSITION_NED that follows it in the stream, whatever the datagram split."""
        lpn = self.dispatcher.latest("LOCAL_POSITION_NED")
        att = self.dispatcher.latest("ATTITUDE")
        if lpn is None or att is None:
            return
        x_m, y_m, _ = enu_from_ned(float(lpn.x), float(lpn.y), float(lpn.z))
        psi = float(psi_enu_from_yaw_ned(float(att.yaw)))
        t_s = self.dispatcher.autopilot_time_s
        pending = self._pending_scans
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        counts = collections.Counter((m.get_srcSystem(), m.get_srcComponent()) for m, *_ in pending)
        evict = None
        if counts[source] >= MAX_PENDING_SCANS:
            evict = source
        elif len(pending) >= MAX_PENDING_SCANS_TOTAL:
            evict = counts.most_common(1)[0][0]
        if evict is not None:
            for i, entry in enumerate(pending):
                if (entry[0].get_srcSystem(), entry[0].get_srcComponent()) == evict:
                    del pending[i]
                    break
            self.counters.scans_dropped += 1
        pending.append((msg, t_s, x_m, y_m, psi, now_wall_s))

    def _perceive_pending(self) -> None:
        """The deferred perception of the queued scans, oldest first (see :meth:`_on_scan`)."""
        perceived = False
        while self._pending_scans:
            msg, t_s, x_m, y_m, psi, wall_s = self._pending_scans.popleft()
            if not self.feed.on_scan(msg, t_s, x_m, y_m, psi, wall_s):
                self.counters.scans_rejected += 1
            else:
                perceived = True
        if perceived and self.state.phase is Phase.FLYING:
            self._update_blind()

    # ------------------------------------------------------------------ inputs

    def _t_now(self) -> float:
        t = self.dispatcher.autopilot_time_s
        return 0.0 if math.isnan(t) else t

    def _inputs(
        self,
        t_s: float,
        now_wall_s: float,
        arrived: bool = False,
        blocked: bool = False,
        no_progress: bool = False,
    ) -> Inputs:
        d = self.dispatcher
        cfg = self.config
        heartbeat = d.latest("HEARTBEAT")
        profile = self.profile
        # Liveness from traffic: any valid autopilot message, not the HEARTBEAT alone (on a
        # lossy radio two lost beats are common while positions arrive at 50 Hz).
        link_up = heartbeat is not None and d.link_age_s(now_wall_s) < cfg.heartbeat_timeout_s
        armed = in_offboard = in_hold = False
        if heartbeat is not None and profile is not None:
            armed = profile.is_armed(heartbeat)
            in_offboard = profile.is_offboard(heartbeat)
            in_hold = profile.is_hold(heartbeat)
        lpn = d.latest("LOCAL_POSITION_NED")
        altitude = self._home_z_ned() - float(lpn.z) if lpn is not None else math.nan
        obstacles_fresh = True
        if cfg.require_obstacle_data:
            obstacles_fresh = (
                now_wall_s - self.feed.last_scan_wall_s() < cfg.obstacle_timeout_s
                and t_s - self.feed.last_scan_t_s() < cfg.obstacle_timeout_s
            )
        streaming = 0.0
        if not math.isnan(self._stream_since_t_s):
            streaming = t_s - self._stream_since_t_s
        return Inputs(
            t_s=t_s,
            link_up=link_up,
            armed=armed,
            in_offboard=in_offboard,
            in_hold=in_hold,
            altitude_m=altitude,
            position_fresh=self._fresh("LOCAL_POSITION_NED", now_wall_s, cfg.position_timeout_s),
            attitude_fresh=self._fresh("ATTITUDE", now_wall_s, cfg.attitude_timeout_s),
            obstacles_fresh=obstacles_fresh,
            blind_ahead=self._blind_ahead(),
            start_requested=self._start_requested and self._start_due(t_s),
            abort_requested=self._abort_requested,
            shutdown_requested=self._shutdown_requested,
            mission=self.mission_source.status,
            command=self._sequence.status if self._sequence else CommandStatus.IDLE,
            streaming_s=streaming,
            arrived=arrived,
            blocked=blocked,
            no_progress=no_progress,
            preflight=self._preflight_status(),
            scan_t_s=self.feed.last_scan_t_s(),
            pose_t_s=self._pose_t_s(),
            mode_t_s=d.received("HEARTBEAT").autopilot_s if heartbeat is not None else -math.inf,
        )

    def _pose_t_s(self) -> float:
        """Autopilot time of the pose as last known: the older of the newest position and
        attitude stamps (NaN before both)."""
        d = self.dispatcher
        stamps = [d.received(kind) for kind in ("LOCAL_POSITION_NED", "ATTITUDE")]
        if any(r is None for r in stamps):
            return math.nan
        return min(r.autopilot_s for r in stamps if r is not None)

    def _start_due(self, t_s: float) -> bool:
        """The aligned start time has come (``start_align_ms``; autopilot time)."""
        return round(t_s * 1000.0) >= self._start_at_ms

    def _position_overdue(self) -> bool:
        period_s = 1.0 / self.config.guidance_rate_hz
        return (
            self.dispatcher.autopilot_age_s("LOCAL_POSITION_NED") >= 0.5 * period_s
            and self._t_now() - self._last_sent_t_s >= 0.99 * period_s
        )

    def _fresh(self, msg_type: str, now_wall_s: float, limit_s: float) -> bool:
        """Younger than ``limit_s`` on both clocks: the wall clock catches a frozen autopilot
        or link, the autopilot clock (advanced by the other stream) a stream that stopped
        while simulated time runs faster than real time."""
        d = self.dispatcher
        return d.age_s(msg_type, now_wall_s) < limit_s and d.autopilot_age_s(msg_type) < limit_s

    def _blind_ahead(self) -> bool:
        """Unknown sectors ahead, as of the newest scan (the coverage changes only with one)."""
        return self.state.phase is Phase.FLYING and self._blind

    def _update_blind(self) -> None:
        lpn = self.dispatcher.latest("LOCAL_POSITION_NED")
        att = self.dispatcher.latest("ATTITUDE")
        if lpn is None or att is None:
            self._blind = True
            return
        vx, vy, _ = enu_from_ned(float(lpn.vx), float(lpn.vy), 0.0)
        # Direction of travel: the velocity once moving, else the heading the laws fly along.
        if math.hypot(vx, vy) >= HEADING_SPEED_MPS:
            direction = math.atan2(vy, vx)
        elif math.isfinite(self._psi_cmd):
            direction = self._psi_cmd
        else:
            direction = float(psi_enu_from_yaw_ned(float(att.yaw)))
        half_width = math.radians(self.config.blind_half_width_deg)
        self._blind = self.feed.blind_in_direction(direction, half_width)

    # ------------------------------------------------------------------ the tick

    def on_position(self, msg: Message, now_wall_s: float) -> None:
        """Guidance, machine and exactly one setpoint for one LOCAL_POSITION_NED."""
        self._tick(PositionSample.of(msg), now_wall_s)

    def _tick(self, lpn: PositionSample, now_wall_s: float, *, received: bool = True) -> None:
        t_ms = lpn.time_boot_ms
        t_s = t_ms / 1000.0
        command = None
        arrived = blocked = False
        diag = None
        if self.state.phase is Phase.FLYING and self._mission is not None:
            command, diag, mode = self._guide(lpn, t_s)
            arrived = mode is Mode.ARRIVED
            blocked = mode is Mode.BLOCKED
        no_progress = blocked and self._guidance_stop() is GuidanceStop.NO_PROGRESS
        self._advance(t_s, now_wall_s, arrived, blocked, no_progress)
        kind = self._setpoint_kind
        if kind is SetpointKind.GUIDANCE and command is None:
            kind = SetpointKind.HOVER  # entered FLYING on this tick: guidance starts next tick
        # Commands first, the answer last: a lockstep SITL steps on the answer.
        self._run_actions(now_wall_s)
        self._send_setpoint(kind, t_ms, lpn, command)
        if received:
            if kind is SetpointKind.NONE and (
                self.config.lockstep_answer
                or not 0.0 <= t_s - self._phase_sent_t_s < self._tlm_period_s - 1e-6
            ):
                # Lockstep: the answer to every position. Else status at GA_TLM_HZ, and at
                # once on a change (_advance forgets the last send).
                self.link.send(phase_answer(t_ms, self.state.phase))
                self._phase_sent_t_s = t_s
            self._answered_ms = max(self._answered_ms, t_ms)
        if kind is not SetpointKind.NONE and received:
            self.counters.add_latency(
                self._wall() - self._recv_wall_s, time.thread_time() - self._recv_cpu_s
            )
        # Deferred work, after the answer went out: telemetry, rerun, then perception.
        if diag is not None:
            self._telemetry(t_ms, t_s, diag)
        if self._pending_frame is not None:
            # Drawn after the setpoint went out: visualisation never delays the autopilot.
            self._visualise(*self._pending_frame)
            self._pending_frame = None
            self.counters.frames_logged += 1
        self._last_t_s = t_s
        if received:
            self._perceive_pending()

    def _guide(self, lpn: PositionSample, t_s: float) -> tuple:
        assert self._mission is not None  # FLYING implies a mission
        assert self._gparams is not None
        att = self.dispatcher.latest("ATTITUDE")
        x, y, _ = enu_from_ned(float(lpn.x), float(lpn.y), float(lpn.z))
        vx, vy, _ = enu_from_ned(float(lpn.vx), float(lpn.vy), float(lpn.vz))
        psi_meas = float(psi_enu_from_yaw_ned(float(att.yaw))) if att is not None else math.nan
        if not math.isfinite(self._psi_cmd):
            self._psi_cmd = psi_meas
        # psi of Eq. (5), (7) and (17) is the direction of the velocity v_m (alpha is the angle
        # between v_m and D_t): the measured ground track once moving; below HEADING_SPEED_MPS
        # the track is noise, so the heading the laws last commanded stands in.
        psi = math.atan2(vy, vx) if math.hypot(vx, vy) >= HEADING_SPEED_MPS else self._psi_cmd
        vehicle = VehicleState.of(x, y, psi, vx, vy)
        obstacles = self.feed.obstacles(t_s, x, y)
        if self._lag_margin_m > 0.0:
            # The laws ride the risk circle of Eq. (12) exactly (alpha -> beta); the autopilot's
            # velocity loop lags the command, so the real track sags inside it. Serving the laws
            # an obstacle grown by the lag margin keeps the real centre distance >= R.
            obstacles = replace(obstacles, radius_m=obstacles.radius_m + self._lag_margin_m)
        dt = DT_MIN_S if math.isnan(self._last_t_s) else t_s - self._last_t_s
        dt = min(DT_MAX_S, max(DT_MIN_S, dt))
        self._guidance, command, diag = guidance_step(
            self._guidance,
            vehicle,
            obstacles,
            self._mission.reference,
            self._mission.target_xy_m,
            self._gparams,
            dt,
        )
        self.counters.guidance_steps += 1
        omega = float(command.omega_rad_s[0])
        mode = Mode(int(command.mode[0]))
        if mode in (Mode.TRACK, Mode.AVOID):
            # Lead the autopilot's velocity loop (about a first-order lag of tau): commanding
            # the direction psi + omega tau makes the real velocity turn at omega, so the real
            # track is the unicycle of Eq. (5) the laws assume.
            direction = psi + omega * self._lead_s
            speed = float(command.speed_mps[0])
            self._cmd_v = (speed * math.cos(direction), speed * math.sin(direction))
        else:
            direction = psi + omega * self._lead_s
            self._cmd_v = (float(command.vx_mps[0]), float(command.vy_mps[0]))
        self._psi_cmd = float(wrap_pi(psi + omega * dt))
        self._yaw_rate_enu = omega
        if math.isfinite(psi_meas):
            self._yaw_rate_enu += self._yaw_kp * float(wrap_pi(direction - psi_meas))
        if mode is not self._last_mode:
            text = f"guidance {mode.name}"
            if mode is Mode.BLOCKED:
                # Which stop: a blocked target, or no progress (deadlock, a gap too narrow).
                text += f" ({self._guidance_stop().name.lower().replace('_', ' ')})"
            self._say(text)
            self.events.append((t_s, f"guidance {mode.name}"))
            self._last_mode = mode
        if self.sink is not None and t_s - self._frame_t_s >= RERUN_PERIOD_S - 1e-6:
            self._frame_t_s = t_s
            self._pending_frame = (t_s, x, y, psi, obstacles, diag)
        return command, diag, mode

    def timer_tick(self, now_wall_s: float) -> None:
        """The guidance-rate tick when no position was answered for a period.

        Flying with a fresh position, guidance runs on the newest LOCAL_POSITION_NED
        dead-reckoned to the autopilot's newest time (ATTITUDE keeps that clock going), so the
        laws run at least at the guidance rate; otherwise the machine still runs (failsafes)
        and the stop stream continues."""
        period_s = 1.0 / self.config.guidance_rate_hz
        recently = (
            now_wall_s - self._last_sent_wall_s < period_s * 0.99
            and self._t_now() - self._last_sent_t_s < period_s * 0.99
        )
        newest = self.dispatcher.latest("LOCAL_POSITION_NED")
        fresh = newest is not None and self._fresh(
            "LOCAL_POSITION_NED", now_wall_s, self.config.position_timeout_s
        )
        t_ms = round(self._t_now() * 1000.0)
        if (
            newest is not None
            and t_ms <= self._answered_ms
            and self._fresh("LOCAL_POSITION_NED", now_wall_s, QUIET_CLOCK_S)
            and not self._shutdown_requested
        ):
            return  # the autopilot's clock waits on the answer already sent: nothing is owed
        # No position to answer for a period: the scans queued since must not wait longer.
        self._perceive_pending()
        if (
            not recently
            and fresh
            and self.state.phase is Phase.FLYING
            and newest is not None
            and t_ms > int(newest.time_boot_ms)
            and (math.isnan(self._last_t_s) or t_ms > round(self._last_t_s * 1000.0))
        ):
            sample = PositionSample.of(newest).extrapolated(t_ms)
            self._tick(sample, now_wall_s, received=False)
            self.counters.timer_setpoints += 1
            return
        t_s = self._t_now()
        self._advance(t_s, now_wall_s, False, False)
        kind = self._setpoint_kind
        if kind is SetpointKind.GUIDANCE:
            kind = SetpointKind.HOVER  # no position to fly on: hold still rather than fly blind
        acting = bool(self._actions[1])
        if kind is not SetpointKind.NONE and newest is not None and (acting or not recently):
            sample = PositionSample.of(newest) if fresh else None
            # Stamped with the autopilot's newest time (ATTITUDE runs on when positions stop).
            stamp = max(int(newest.time_boot_ms), t_ms)
            self._send_setpoint(kind, stamp, sample, None)
            self.counters.timer_setpoints += 1
        self._run_actions(now_wall_s)

    _setpoint_kind = SetpointKind.NONE
    _actions: tuple[float, tuple[Action, ...]] = (0.0, ())

    def _run_actions(self, now_wall_s: float) -> None:
        t_s, actions = self._actions
        self._actions = (t_s, ())
        for action in actions:
            self._act(action, t_s, now_wall_s)

    def _guidance_stop(self) -> GuidanceStop:
        """Why the guidance core's command is zero (its GuidanceState.stop of vehicle 0)."""
        return GuidanceStop(int(self._guidance.stop[0]))

    def _advance(
        self,
        t_s: float,
        now_wall_s: float,
        arrived: bool,
        blocked: bool,
        no_progress: bool = False,
    ) -> None:
        if self._sequence is not None:
            self._sequence.update(now_wall_s)
        self.mission_source.tick(now_wall_s)
        if self.preflight is not None and not self.preflight.done:
            self.preflight.tick(now_wall_s)
            self._report_preflight()
        if any(not r.done for r in self._response_reads):
            for read in self._response_reads:
                read.tick(now_wall_s)
            self._apply_response()
        if self.params.changed:
            self._rebuild_params()
        inputs = self._inputs(t_s, now_wall_s, arrived, blocked, no_progress)
        if inputs.start_requested or self._abort_requested:
            self._start_requested = False  # begun now, or cancelled by the abort
        self._abort_requested = False
        self._link_events(inputs)
        before = self.state
        out = step(self.state, inputs, self._machine_config())
        self.state = out.state
        if out.state.phase is Phase.RESUMING and before.phase is Phase.HELD:
            self._cancel_sequence()
        self._setpoint_kind = out.setpoint
        # Carried out before this tick's answer (setpoint or GA_PHASE) goes out.
        self._actions = (t_s, out.actions)
        if out.state.phase is not before.phase or out.state.reason is not before.reason:
            text = out.state.phase.value
            if out.state.reason is not StopReason.NONE:
                text += f" ({out.state.reason.value})"
            if out.state.reason is StopReason.MISSION_FAILED and self.mission_source.error:
                text += f": {self.mission_source.error}"  # why, in full in the log
            severity = mavlink.MAV_SEVERITY_INFO
            if out.state.phase in (Phase.STOPPED, Phase.STOOD_DOWN):
                severity = mavlink.MAV_SEVERITY_WARNING
            self._say(text, severity)
            if out.state.reason is StopReason.MISSION_FAILED and self.mission_source.error:
                # Why (a STATUSTEXT is 50 characters: the whole text goes to the log line).
                self._say(self.mission_source.error, mavlink.MAV_SEVERITY_WARNING)
            self.link.send(stop_answer(round(t_s * 1000.0), out.state.reason))
            self._phase_sent_t_s = -math.inf
            self.events.append((t_s, out.state.phase.value))

    def _cancel_sequence(self) -> None:
        """Resuming: the hold request of HELD may still be resent (its first copies lost in
        the cut); arriving after the resume it would take the vehicle out of offboard."""
        if self._sequence is not None:
            self._sequence.cancel()
            self._sequence = None

    def _link_events(self, inputs: Inputs) -> None:
        if inputs.link_up and not self._link_was_up:
            self._say("autopilot link up")
            self.events.append((inputs.t_s, "link up"))
            if not self._ready_sent and self.notifier is not None:
                self.notifier.ready("link up")
            self._ready_sent = True
            self._request_rates()
        elif self._link_was_up and not inputs.link_up:
            self._say(
                f"autopilot link lost (silent {self.config.heartbeat_timeout_s:g} s)",
                mavlink.MAV_SEVERITY_CRITICAL,
            )
            self.events.append((inputs.t_s, "link lost"))
            self.commands.cancel_all()
        self._link_was_up = inputs.link_up

    def _request_rates(self) -> None:
        rate = self.config.guidance_rate_hz
        target = (self.config.target_system, self.config.target_component)
        for msg_id in (
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
            mavlink.MAVLINK_MSG_ID_ATTITUDE,
        ):
            self.commands.start(message_interval_command(msg_id, rate, target))
        self._request_origin()
        self._rates_requested_wall_s = self._wall()
        self._rates_checked_wall_s = -math.inf
        self._rates_reported = False

    def _request_origin(self) -> None:
        """MAV_CMD_REQUEST_MESSAGE for GPS_GLOBAL_ORIGIN and HOME_POSITION: the mission is
        placed from the origin, and real ArduCopter sends neither unasked on a link that was
        not up when its EKF set the origin (the start then failed "no GPS_GLOBAL_ORIGIN")."""
        target = (self.config.target_system, self.config.target_component)
        for msg_id in (
            mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION,
        ):
            self.commands.start(
                CommandSpec.of(mavlink.MAV_CMD_REQUEST_MESSAGE, (float(msg_id),), target)
            )

    def _check_rates(self) -> None:
        """Every rate_check_s after the request: do LOCAL_POSITION_NED and ATTITUDE arrive at
        the guidance rate (autopilot clock)? A change is reported; a start is refused while
        a rate falls short."""
        if math.isnan(self._rates_requested_wall_s):
            return
        now = self._wall()
        if now - self._rates_checked_wall_s < self.config.rate_check_s:
            return
        if now - self._rates_requested_wall_s < self.config.rate_check_s:
            return
        self._rates_checked_wall_s = now
        rate = self.config.guidance_rate_hz
        problems = self.dispatcher.rate_problems(
            {"LOCAL_POSITION_NED": rate, "ATTITUDE": rate},
            tolerance=1.0 - self.config.rate_min_fraction,
        )
        if problems != self.rate_problems or not self._rates_reported:
            self._rates_reported = True
            for problem in problems:
                # "LOCAL_POS: 5.0 Hz < 25 Hz": fits the 50 characters of a STATUSTEXT.
                short = problem.replace("LOCAL_POSITION_NED", "LOCAL_POS")
                self._say(short.replace(", expected", " <"), mavlink.MAV_SEVERITY_WARNING)
            if not problems:
                self._say(f"telemetry at {rate:g} Hz")
        self.rate_problems = problems

    rate_problems: tuple[str, ...] = ()

    # ------------------------------------------------------------------ actions

    def _act(self, action: Action, t_s: float, now_wall_s: float) -> None:
        profile = self.profile
        target = (self.config.target_system, self.config.target_component)
        if action is Action.LOAD_MISSION:
            self._mission = None
            self._request_origin()  # asked again: the origin may have been set since link up
            self.mission_source.start(now_wall_s)
            self._start_preflight(now_wall_s)
            return
        if action is Action.START_GUIDANCE:
            self._start_guidance(t_s)
            return
        if action is Action.RESUME_GUIDANCE:
            self._resume_guidance(t_s)
            return
        if profile is None:
            return
        if action is Action.ARM:
            specs = profile.arm(target)
        elif action is Action.TAKEOFF:
            mission = self._mission
            altitude = mission.altitude_m if mission else 5.0
            specs = profile.takeoff(altitude, self._home_alt_amsl_m(), target)
        elif action is Action.ENTER_OFFBOARD:
            specs = profile.enter_offboard(target)
        elif action is Action.HOLD:
            specs = profile.hold(target)
        elif action is Action.LAND:
            specs = profile.land(target)
        else:  # pragma: no cover - Action is exhaustive above
            raise AssertionError(action)
        self._sequence = _Sequence(self.commands, specs, action.value, now_wall_s)

    def _start_preflight(self, now_wall_s: float) -> None:
        """Read the autopilot's offboard-loss timeout; above GA_LOSS_T_MAX, set it down to that
        (GA_LOSS_T_SET = 1) or refuse the flight (0). A SIGKILLed service's last setpoint is
        flown this long (ArduPilot's default 3 s once carried the vehicle into O1)."""
        profile = self.profile
        self._preflight_reported = False
        if profile is None:  # pragma: no cover - a start needs the link, so a profile
            self.preflight = None
            return
        by_field = self.params.by_field()
        cfg = self.config
        self.preflight = ParamCeilingCheck(
            self.link,
            (cfg.target_system, cfg.target_component),
            profile.offboard_loss_param,
            by_field["offboard_loss_max_s"],
            may_set=by_field["offboard_loss_set"] >= 0.5,
            resend_s=cfg.command_timeout_s,
            retries=max(1, int(cfg.mission_timeout_s / cfg.command_timeout_s)),
            clock=self._wall,
        )
        self.preflight.start(now_wall_s)
        self._start_response_reads(now_wall_s)

    def _start_response_reads(self, now_wall_s: float) -> None:
        """Read the autopilot's velocity-shaping limits (profile.response). The flight does
        not wait for them: an autopilot without them (our personalities) flies on GA_LEAD_T /
        GA_LAG_MARG alone, one that answers (real ArduCopter, in milliseconds) gets the lead
        and margin of :class:`~geoavoid_mav.service.params.ResponseAllowance` as soon as both
        values are in."""
        profile = self.profile
        self._shaping_tau_s = math.nan
        self._response_reads = ()
        if profile is None or profile.response is None:
            return
        cfg = self.config
        target = (cfg.target_system, cfg.target_component)
        self._response_reads = tuple(
            ParamCeilingCheck.read_only(
                self.link, target, name, resend_s=cfg.command_timeout_s,
                retries=cfg.command_retries, clock=self._wall,
            )
            for name in profile.response.names
        )  # fmt: skip
        for read in self._response_reads:
            read.start(now_wall_s)

    def _apply_response(self) -> None:
        """Once every shaping read is done: the allowance, said once, and the params rebuilt."""
        reads = self._response_reads
        profile = self.profile
        if not reads or any(not r.done for r in reads) or profile is None:
            return
        self._response_reads = ()
        response = profile.response
        assert response is not None  # reads exist only for a profile with response params
        first, second = reads
        if first.state is not CheckState.OK or second.state is not CheckState.OK:
            why = "; ".join(r.reason for r in reads if r.reason)
            self._say(f"response unknown ({why}): GA_LEAD_T alone", mavlink.MAV_SEVERITY_WARNING)
            return
        self._shaping_tau_s = response.shaping_time_constant_s(first.value, second.value)
        self._rebuild_params()
        # The margin follows at the mission's start, from its v_r (ResponseAllowance).
        self._say(
            f"autopilot shaping {self._shaping_tau_s:.2f} s: "
            f"lead +{self.response.extra_lead_s:.2f} s"
        )
        self.events.append((self._t_now(), f"response tau {self._shaping_tau_s:.3f}"))

    def _preflight_status(self) -> CommandStatus:
        check = self.preflight
        if check is None:
            return CommandStatus.IDLE
        if check.state is CheckState.OK:
            return CommandStatus.ACCEPTED
        if check.done:
            return CommandStatus.FAILED
        return CommandStatus.PENDING

    def _report_preflight(self) -> None:
        """One STATUSTEXT when the check ends: the value set, or why the flight is refused."""
        check = self.preflight
        if check is None or not check.done or self._preflight_reported:
            return
        self._preflight_reported = True
        if check.state is CheckState.OK:
            if check.was_set:
                self._say(f"{check.name} set to {check.value:g} s")
            self.events.append((self._t_now(), f"preflight {check.name} {check.value:g}"))
            return
        self._say(f"start refused: {check.reason}", mavlink.MAV_SEVERITY_ERROR)
        self.events.append((self._t_now(), f"preflight refused: {check.reason}"))

    def _home_z_ned(self) -> float:
        """HOME_POSITION.z: home's height in the local frame (0 before it comes). Altitude is
        judged above home, as the mission means it: PX4's local origin is not at home (at rest
        after boot its local z read 0.6 m), so -z alone left a take-off short of h."""
        home = self.dispatcher.latest("HOME_POSITION")
        if home is None or not math.isfinite(float(home.z)):
            return 0.0
        return float(home.z)

    def _home_alt_amsl_m(self) -> float | None:
        home = self.dispatcher.latest("HOME_POSITION")
        if home is not None:
            return int(home.altitude) / 1000.0
        origin = self.dispatcher.latest("GPS_GLOBAL_ORIGIN")
        return int(origin.altitude) / 1000.0 if origin is not None else None

    def _start_guidance(self, t_s: float) -> None:
        mission = self.mission_source.mission() if self._mission is None else self._mission
        self._mission = mission
        self._rebuild_params()
        self._guidance = GuidanceState.initial(1)
        # A multicopter hovering at S has no ground track: psi of the laws is free, and the
        # paper starts along the path (example 1: atan2(15, 21)). The nose may point anywhere
        # (PX4 SIH boots facing north, 35.5 degrees off example 1's path): psi from the yaw
        # would first fly a detour the paper's start does not. The yaw follows psi (GA_YAW_KP).
        self._psi_cmd = float(mission.reference.sample(0.0).psi_rad)
        self._last_mode = Mode.TRACK
        self.tracking_start_t_s = t_s
        self._last_t_s = math.nan
        self.feed.reset()
        self._update_blind()
        if self.sink is not None and self._gparams is not None:
            self.sink.log_mission(mission.path_xy_m, mission.target_xy_m, self._gparams.r_mc_m)

    def _resume_guidance(self, t_s: float) -> None:
        """RESUMING -> FLYING: from where the vehicle is, the reference re-joined at the
        nearest point ahead of where it was, the avoidance state (mode, side, episode, the
        progress watch) rebuilt from the scans since the hold, not carried over."""
        mission = self._mission
        lpn = self.dispatcher.latest("LOCAL_POSITION_NED")
        if mission is None or lpn is None:  # pragma: no cover - RESUMING implies both
            return
        x, y, _ = enu_from_ned(float(lpn.x), float(lpn.y), float(lpn.z))
        s_was = float(self._guidance.s_m[0])
        s_m = float(mission.reference.closest_s(x, y, s_min_m=s_was))
        self._guidance = GuidanceState.initial(1, s_m=s_m)
        self._psi_cmd = math.nan
        self._last_mode = Mode.TRACK
        self._last_t_s = math.nan
        self._update_blind()
        self.counters.resumes += 1
        self._say(f"resumed at s {s_m:.1f} m (was {s_was:.1f})")
        self.events.append((t_s, f"resumed s {s_m:.2f}"))

    # ------------------------------------------------------------------ output

    def _send_setpoint(
        self, kind: SetpointKind, t_ms: int, lpn: PositionSample | None, command: object
    ) -> None:
        if kind is SetpointKind.NONE:
            self._stream_since_t_s = math.nan
            return
        t_s = t_ms / 1000.0
        if math.isnan(self._stream_since_t_s):
            self._stream_since_t_s = t_s
        h = self._mission.altitude_m if self._mission is not None else math.nan
        by_field = self.params.by_field()
        vz_up = 0.0
        if lpn is not None:
            vz_up = altitude_hold_vz_up(
                float(lpn.z) - self._home_z_ned(),
                h,
                by_field["alt_kp_per_s"],
                by_field["vz_max_mps"],
            )
        if kind is SetpointKind.GUIDANCE and command is not None:
            self.setpoints.send(
                self._cmd_v[0],
                self._cmd_v[1],
                self._yaw_rate_enu,
                time_boot_ms=t_ms,
                vz_enu_mps=vz_up,
            )
        else:
            self.setpoints.send(0.0, 0.0, 0.0, time_boot_ms=t_ms, vz_enu_mps=vz_up)
        self.counters.setpoints += 1
        now = self._wall()
        if self.dispatcher.link_age_s(now) >= self.config.heartbeat_timeout_s:
            self.counters.setpoints_link_down += 1
        self._last_sent_wall_s = now
        self._last_sent_t_s = t_s

    def _telemetry(self, t_ms: int, t_s: float, diag: object) -> None:
        if 0.0 <= t_s - self._telemetry_t_s < self._tlm_period_s - 1e-6:
            return
        self._telemetry_t_s = t_s
        for msg in named_values(t_ms, diag, governed_before=self._tlm_governed):
            self.link.send(msg)
        self._tlm_governed = bool(diag.obstacle_valid[0])

    def _visualise(
        self, t_s: float, x: float, y: float, psi: float, obstacles: Obstacles, diag: object
    ) -> None:
        from geoavoid_mav.service.visual import FrameLog  # noqa: PLC0415 - rerun is heavy

        assert self.sink is not None
        assert self._gparams is not None
        assert self._mission is not None
        ref = self._mission.reference.sample(self._guidance.s_m)
        valid = obstacles.valid[0]
        obs = tuple(
            (float(ox), float(oy), float(r))
            for ox, oy, r, ok in zip(
                obstacles.x_m[0], obstacles.y_m[0], obstacles.radius_m[0], valid, strict=True
            )
            if ok
        )
        governed = bool(diag.obstacle_valid[0])
        nan = math.nan
        alpha = float(diag.alpha_rad[0]) if governed else nan
        self.sink.log(
            FrameLog(
                t_s=t_s,
                x_m=x,
                y_m=y,
                psi_rad=psi,
                ref_x_m=float(np.asarray(ref.x_m).reshape(-1)[0]),
                ref_y_m=float(np.asarray(ref.y_m).reshape(-1)[0]),
                obstacles=obs,
                r_safe_m=self._gparams.r_safe_m,
                D_t_m=float(diag.d_m[0]) if governed else nan,
                R_m=float(diag.r_m[0]) if governed else nan,
                alpha_rad=alpha,
                beta_rad=float(diag.beta_rad[0]) if governed else nan,
                e_rad=float(diag.e_rad[0]) if governed else nan,
                psi_mo_rad=psi - alpha if governed else nan,  # Eq. (17): alpha = psi - psi_mo
                e1_m=float(diag.e1_m[0]),
                e2_m=float(diag.e2_m[0]),
                e3_rad=float(diag.e3_rad[0]),
            )
        )

    def _say(
        self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO, *, log_key: str = ""
    ) -> None:
        """A STATUSTEXT to the ground, the systemd status and one log line (same level).

        The log line's template is the text (the rate limit tells one repeating warning from
        another), or ``log_key: text`` with one template for a family of texts."""
        full = f"geoavoid: {text}"
        self.link.send(statustext(full, severity))
        level = _LOG_LEVEL_OF_SEVERITY.get(severity, 20)
        if log_key:
            _log.log(level, f"{log_key}: %s", text)
        else:
            _log.log(level, text.replace("%", "%%"))
        if self.notifier is not None:
            self.notifier.status(full)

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
            "scans_dropped": self.counters.scans_dropped,
            "setpoints_link_down": self.counters.setpoints_link_down,
            "frames_logged": self.counters.frames_logged,
            "invalid_messages": self.dispatcher.invalid_total,
            "invalid_counts": {
                f"{k[0]}: {k[1]}": v for k, v in self.dispatcher.invalid_counts.items()
            },
            "scans_rejected": self.counters.scans_rejected,
            "resumes": self.counters.resumes,
            # Older than the newest of their stream (reordered, duplicated): dropped, counted.
            "out_of_order": self.dispatcher.out_of_order_counts,
            # Packets claiming the autopilot's ids from another address (link layer, if any).
            "link_spoofed": int(getattr(self.link.stats, "spoofed", 0)),
            "rx_dropped": self.rx_dropped(),
            "tracking_start_t_s": self.tracking_start_t_s,
            "last_guidance_t_s": self._last_t_s,
            "events": self.events,
        }

    def request_shutdown(self) -> None:
        """SIGTERM: hold if flying, then leave :meth:`run` within SHUTDOWN_GRACE_S."""
        if not self._shutdown_requested:
            self._shutdown_requested = True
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
                if self._shutdown_requested and self._shutdown_done(now):
                    break
                msgs = self.link.recv(
                    max(0.0, min(next_tick, until_wall_s) - now),
                    max_datagrams=RECV_CHUNK_DATAGRAMS,
                )
                self._recv_wall_s = self._wall()
                self._recv_cpu_s = time.thread_time()
                for msg in msgs:
                    self.handle(msg, self._recv_wall_s)
                now = self._wall()
                drained = getattr(self.link, "last_recv_datagrams", 0) < RECV_CHUNK_DATAGRAMS
                if now >= next_tick and (drained or now - next_tick >= TICK_DEFER_MAX_S):
                    self.timer_tick(now)
                    next_tick = now + period
                self.commands.tick(now)
                if self.link.heartbeat_due(now):
                    self.link.send_heartbeat(now)
                self._report_rx(now)
                self._check_rates()
                if self.notifier is not None:
                    # WATCHDOG=1 from the guidance loop itself: a stalled loop stops the pings.
                    self.notifier.watchdog_if_due()
        finally:
            if self.notifier is not None:
                self.notifier.stopping()
            if self.sink is not None:
                self.sink.close()
        return 0

    # -- hostile input (issue 6): what was dropped, as a MAVLink status and a log line

    _rx_status_wall_s = -math.inf
    _rx_log_wall_s = -math.inf
    _rx_logged = ""

    def rx_dropped(self) -> dict[str, int]:
        """Received input dropped so far, by reason (link framing and signing, spoofed
        autopilot ids, and messages the dispatcher found invalid)."""
        stats = self.link.stats
        return {
            "bad_data": stats.bad_data,
            "truncated": stats.truncated,
            "unknown": stats.unknown_messages,
            "bad_signature": stats.bad_signature,
            "replayed": stats.replayed,
            "unsigned": stats.unsigned,
            "spoofed": stats.spoofed,
            "invalid": self.dispatcher.invalid_total,
        }

    def _report_rx(self, now_wall_s: float) -> None:
        """NAMED_VALUE_INT ``RX_BAD`` (the total) once a wall second; a log line on stderr
        every RX_LOG_PERIOD_S when the counts changed."""
        if now_wall_s - self._rx_status_wall_s >= RX_STATUS_PERIOD_S:
            self._rx_status_wall_s = now_wall_s
            counts = self.rx_dropped()
            total = sum(v for k, v in counts.items() if k not in ("replayed", "unsigned"))
            t_s = self._t_now()
            t_ms = int(t_s * 1000.0) & 0xFFFFFFFF if math.isfinite(t_s) and t_s > 0 else 0
            self.link.send(
                mavlink.MAVLink_named_value_int_message(t_ms, b"RX_BAD", min(total, 2**31 - 1))
            )
        if now_wall_s - self._rx_log_wall_s >= RX_LOG_PERIOD_S:
            self._rx_log_wall_s = now_wall_s
            line = " ".join(f"{k}={v}" for k, v in self.rx_dropped().items())
            if line != self._rx_logged:
                self._rx_logged = line
                counts = self.rx_dropped()
                level = 30 if any(counts.values()) else 20  # WARNING once anything was dropped
                _log.log(level, "rx dropped %s", line, extra={PACED: True})  # every 5 s at most

    def _shutdown_done(self, now_wall_s: float) -> bool:
        """SIGTERM handled: the machine is at rest, the hold sent, no setpoint owed."""
        if now_wall_s - self._shutdown_wall_s >= SHUTDOWN_GRACE_S:
            return True
        if self.state.phase not in RESTING_PHASES:
            return False  # the next tick turns the request into STOPPED + hold
        sequence = self._sequence
        if sequence is not None and sequence.status is CommandStatus.PENDING:
            return False
        return self._setpoint_kind is SetpointKind.NONE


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
