"""The service's mission state machine as a pure function: ``step(state, inputs, config)``.

No sockets, no clock of its own: the I/O shell (:mod:`geoavoid_mav.service.flight`) gathers
:class:`Inputs` from the link (the autopilot's time ``t_s``, freshness flags measured by the
dispatcher, the autopilot's mode from its HEARTBEAT, the outcome of the last command) and carries
out the returned :class:`Action` s and :class:`SetpointKind`. So every transition, failsafe
included, is unit-tested without a vehicle.

The flight follows the paper's movement strategy (Section 4.2.2): after take-off the guidance core
switches between the tracking law (Eq. 8) and the avoidance law (Eq. 30) by the selection rule of
Eq. (32), and flies the P controller of Eq. (31) near T; the machine only sees whether the core
reports ARRIVED or BLOCKED.

Phases::

    IDLE --start--> LOADING --mission--> [ENTERING_MODE (ArduPilot: GUIDED first)] -> ARMING
      -> TAKING_OFF --altitude--> [ENTERING_OFFBOARD (PX4: setpoints >= 1 s, then OFFBOARD)]
      -> FLYING --arrived--> HOLDING | LANDING --> DONE
    any phase --abort / failsafe--> STOPPED (zero velocity, then hold)
    FLYING --pilot changed mode--> STOOD_DOWN (no setpoints, no commands)
    FLYING --link / position / attitude stale--> HELD (held as a stop is; GA_RESUME_T > 0)
      HELD --all fresh again within resume_s--> RESUMING --offboard, a fresh scan--> FLYING
      HELD --resume_s passed (autopilot clock), disarmed, clock reset--> STOPPED
      HELD / RESUMING --a mode that is neither offboard nor hold--> STOOD_DOWN

Resume after a blip (docs/reliability.md): HELD holds the vehicle exactly as STOPPED does
(zero velocity and the hold request with the link up; nothing, so the autopilot's own
offboard-loss failsafe acts, with it down). Its clock is the autopilot's: during a cut the
shell sees no new time, and the first data that returns says how long the vehicle was held, so
a lockstepped SITL and a real vehicle judge the same blip alike. RESUMING streams zero velocity,
re-enters offboard only from the profile's hold mode (the service's own hold, or the one the
autopilot fell back to when the stream stopped: PX4's offboard-loss fallback, never a mode a
pilot chose) and waits for a scan newer than the hold (avoidance rebuilt from fresh data), then
FLYING again with ``Action.RESUME_GUIDANCE`` (the reference re-joined at the nearest point
ahead of where it was).

The service never leaves IDLE, DONE, STOPPED or STOOD_DOWN by itself: only a new mission start
does (:func:`can_start`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import Enum

from geoavoid_mav.files.mission import OnArrival  # the mission file's, one definition


class Phase(Enum):
    """Where the service is in a mission."""

    IDLE = "IDLE"
    LOADING = "LOADING"
    ENTERING_MODE = "ENTERING_MODE"
    ARMING = "ARMING"
    TAKING_OFF = "TAKING_OFF"
    ENTERING_OFFBOARD = "ENTERING_OFFBOARD"
    FLYING = "FLYING"
    HOLDING = "HOLDING"
    LANDING = "LANDING"
    DONE = "DONE"
    STOPPED = "STOPPED"
    STOOD_DOWN = "STOOD_DOWN"
    # Resume after a blip (appended: GA_PHASE numbers are the declaration order).
    HELD = "HELD"
    RESUMING = "RESUMING"


#: Phases from which a mission start is accepted (the service never resumes by itself).
RESTING_PHASES = frozenset({Phase.IDLE, Phase.DONE, Phase.STOPPED, Phase.STOOD_DOWN})

#: Phases in which the service streams setpoints to a vehicle in offboard/guided.
AIRBORNE_CONTROL_PHASES = frozenset(
    {Phase.ENTERING_OFFBOARD, Phase.FLYING, Phase.RESUMING, Phase.HOLDING, Phase.LANDING}
)


class StopReason(Enum):
    """Why a mission ended (``NONE`` while it runs)."""

    NONE = "none"
    ARRIVED = "arrived"
    ABORTED = "aborted"
    SHUTDOWN = "shutdown"
    POSITION_STALE = "position stale"
    ATTITUDE_STALE = "attitude stale"
    OBSTACLES_STALE = "obstacle data stale"
    BLIND_AHEAD = "blind sector ahead"
    BLOCKED = "blocked"
    HEARTBEAT_LOST = "autopilot link lost"  # no valid autopilot message (any type)
    PILOT_TAKEOVER = "pilot took over"
    MISSION_FAILED = "mission download failed"
    COMMAND_REFUSED = "command refused"
    TIMEOUT = "timeout"
    #: the guidance stopped for want of progress (GuidanceParams.no_progress_s: a deadlock,
    #: circling in a gap too narrow), told apart from BLOCKED (T inside a risk circle)
    NO_PROGRESS = "no progress"
    #: the pre-flight check refused the flight (the autopilot's offboard-loss timeout is above
    #: GA_LOSS_T_MAX and may not be set, or it could not be read or set)
    PREFLIGHT_REFUSED = "preflight refused"


class Action(Enum):
    """One-shot requests to the I/O shell (each maps to a profile's command sequence)."""

    LOAD_MISSION = "load_mission"
    #: RESUMING -> FLYING: guidance state rebuilt, the reference re-joined ahead (the shell)
    RESUME_GUIDANCE = "resume_guidance"
    ENTER_OFFBOARD = "enter_offboard"
    ARM = "arm"
    TAKEOFF = "takeoff"
    START_GUIDANCE = "start_guidance"
    HOLD = "hold"
    LAND = "land"


class SetpointKind(Enum):
    """What the shell streams on each guidance tick."""

    NONE = "none"  # nothing: the autopilot's own modes and failsafes act
    HOVER = "hover"  # zero horizontal velocity and yaw rate; vz holds h if position is fresh
    GUIDANCE = "guidance"  # the guidance core's command (Eq. 8 / 30 / 31), altitude held at h


class MissionStatus(Enum):
    """State of the mission download started by ``Action.LOAD_MISSION``."""

    NONE = "none"
    LOADING = "loading"
    READY = "ready"
    FAILED = "failed"


class CommandStatus(Enum):
    """Outcome of the newest command sequence the shell runs for an action."""

    IDLE = "idle"
    PENDING = "pending"
    ACCEPTED = "accepted"
    FAILED = "failed"


@dataclass(frozen=True)
class MachineConfig:
    """Fixed parameters of the machine.

    Fields:
        mode_before_arm: True for ArduPilot (GUIDED is entered on the ground, then arm and
            NAV_TAKEOFF); False for PX4 (arm, AUTO TAKEOFF, then OFFBOARD once setpoints stream).
        stream_before_offboard_s: seconds of autopilot time setpoints must stream before the
            OFFBOARD request (PX4 refuses OFFBOARD otherwise); 0 for ArduPilot.
        takeoff_alt_m: flight altitude h, metres above home (up positive).
        takeoff_tolerance_m: take-off counts as done within this many metres below h.
        phase_timeout_s: autopilot-time seconds a transitional phase may last before the
            mission is stopped with ``StopReason.TIMEOUT``.
        on_arrival: hold or land at T.
        resume_s: GA_RESUME_T, autopilot-time seconds a flight HELD for stale data may wait
            for it to come back and resume; 0: never resume (straight to STOPPED, as before).
        require_fresh_scan: RESUMING waits for an obstacle scan newer than the hold (the
            service's ``require_obstacle_data``; without a sensor there is none to wait for).
    """

    mode_before_arm: bool = False
    stream_before_offboard_s: float = 1.0
    takeoff_alt_m: float = 5.0
    takeoff_tolerance_m: float = 0.3
    phase_timeout_s: float = 60.0
    on_arrival: OnArrival = OnArrival.HOLD
    resume_s: float = 3.0
    require_fresh_scan: bool = True


#: Stops a short blip may undo (HELD, then resumed): the link and the pose. Obstacle data, a
#: blind sector, blocked, an abort stay final.
RESUMABLE_REASONS = frozenset(
    {StopReason.HEARTBEAT_LOST, StopReason.POSITION_STALE, StopReason.ATTITUDE_STALE}
)


@dataclass(frozen=True)
class MachineState:
    """The machine's whole state.

    Fields:
        phase: current phase.
        entered_t_s: autopilot time (s since autopilot boot) at which the phase was entered;
            NaN before the first input.
        reason: why the last mission ended (``StopReason.NONE`` while one runs).
        offboard_requested: ENTERING_OFFBOARD has sent its mode request.
        hold_pending: STOPPED / HELD still owes the autopilot a hold request (the link was
            down when the stop happened, or the vehicle was still in offboard).
        held_t_s: autopilot time the flight was HELD (RESUMING keeps it: a scan must be
            newer than it); NaN otherwise.
    """

    phase: Phase = Phase.IDLE
    entered_t_s: float = math.nan
    reason: StopReason = StopReason.NONE
    offboard_requested: bool = False
    hold_pending: bool = False
    held_t_s: float = math.nan


@dataclass(frozen=True)
class Inputs:
    """What the shell knows at one instant.

    Fields:
        t_s: autopilot time, seconds since autopilot boot (time_boot_ms of the newest
            LOCAL_POSITION_NED/ATTITUDE).
        link_up: the autopilot's HEARTBEAT is fresh (wall-clock timeout, dispatcher).
        armed: the HEARTBEAT's base_mode shows SAFETY_ARMED.
        in_offboard: the HEARTBEAT's custom_mode is PX4 OFFBOARD / ArduPilot GUIDED.
        in_hold: the HEARTBEAT's custom_mode is the profile's hold mode.
        altitude_m: altitude above home, metres up (NaN if unknown).
        position_fresh / attitude_fresh: LOCAL_POSITION_NED / ATTITUDE younger than the
            configured limit (wall clock).
        obstacles_fresh: obstacle scans younger than the configured limit.
        blind_ahead: an unknown sector covers the direction of travel.
        start_requested / abort_requested / shutdown_requested: one-shot operator requests.
        mission: the download's status.
        command: the status of the newest command sequence.
        streaming_s: autopilot-time seconds setpoints have streamed without a break.
        arrived / blocked: the guidance core's mode is ARRIVED / BLOCKED.
        no_progress: with ``blocked``, the guidance's stop reason is NO_PROGRESS (not a
            blocked target).
        preflight: the pre-flight parameter check started with the mission download
            (ACCEPTED once done and passed; LOADING waits for it as for the mission).
        scan_t_s: autopilot time of the newest accepted obstacle scan (-inf before any):
            RESUMING waits for one newer than the hold.
        pose_t_s: autopilot time of the pose as last known (the older of the newest
            LOCAL_POSITION_NED and ATTITUDE stamps; NaN: ``t_s``): HELD counts from it, so a
            stop seen only when data returns after a cut still counts the whole cut.
        mode_t_s: autopilot time the newest HEARTBEAT arrived (-inf before any): the mode
            is known as of then; RESUMING waits for one that came after it began.
    """

    t_s: float
    link_up: bool = True
    armed: bool = False
    in_offboard: bool = False
    in_hold: bool = False
    altitude_m: float = math.nan
    position_fresh: bool = True
    attitude_fresh: bool = True
    obstacles_fresh: bool = True
    blind_ahead: bool = False
    start_requested: bool = False
    abort_requested: bool = False
    shutdown_requested: bool = False
    mission: MissionStatus = MissionStatus.NONE
    command: CommandStatus = CommandStatus.IDLE
    streaming_s: float = 0.0
    arrived: bool = False
    blocked: bool = False
    no_progress: bool = False
    preflight: CommandStatus = CommandStatus.ACCEPTED
    scan_t_s: float = -math.inf
    pose_t_s: float = math.nan
    mode_t_s: float = -math.inf


@dataclass(frozen=True)
class Step:
    """The result of one transition: the new state, what to stream, what to do once."""

    state: MachineState
    setpoint: SetpointKind
    actions: tuple[Action, ...] = ()


def can_start(state: MachineState, inputs: Inputs) -> bool:
    """Whether MAV_CMD_MISSION_START is accepted now (the service never resumes by itself)."""
    return state.phase in RESTING_PHASES and inputs.link_up and inputs.position_fresh


def _enter(phase: Phase, t_s: float, reason: StopReason = StopReason.NONE) -> MachineState:
    return MachineState(phase=phase, entered_t_s=t_s, reason=reason)


def _stop(inputs: Inputs, reason: StopReason, phase: Phase = Phase.STOPPED) -> Step:
    """Zero velocity, then hold: the common end of aborts and failsafes (and of HELD's start:
    a held flight is held exactly as a stopped one)."""
    new = _enter(phase, inputs.t_s, reason)
    if phase is Phase.HELD:
        since = inputs.t_s if math.isnan(inputs.pose_t_s) else min(inputs.t_s, inputs.pose_t_s)
        new = replace(new, held_t_s=since)
    if reason is StopReason.HEARTBEAT_LOST or not inputs.link_up:
        # Stop streaming so the autopilot's own offboard-loss failsafe acts; ask for hold
        # once the link is back if the vehicle is still in offboard.
        return Step(replace(new, hold_pending=True), SetpointKind.NONE)
    if not inputs.armed:
        return Step(new, SetpointKind.NONE)
    actions = (Action.HOLD,)
    setpoint = SetpointKind.HOVER if inputs.in_offboard else SetpointKind.NONE
    return Step(new, setpoint, actions)


def _failsafe(inputs: Inputs) -> StopReason:
    """The first airborne failsafe that applies, in order of severity."""
    if not inputs.link_up:
        return StopReason.HEARTBEAT_LOST
    if not inputs.position_fresh:
        return StopReason.POSITION_STALE
    if not inputs.attitude_fresh:
        return StopReason.ATTITUDE_STALE
    return StopReason.NONE


def _timed_out(state: MachineState, inputs: Inputs, config: MachineConfig) -> bool:
    return inputs.t_s - state.entered_t_s > config.phase_timeout_s


def step(state: MachineState, inputs: Inputs, config: MachineConfig) -> Step:
    """One transition of the mission state machine (pure; see the module docstring)."""
    phase = state.phase
    if math.isnan(state.entered_t_s):
        state = replace(state, entered_t_s=inputs.t_s)

    if phase in RESTING_PHASES:
        return _resting(state, inputs)

    if inputs.shutdown_requested:
        return _stop(inputs, StopReason.SHUTDOWN)
    if inputs.abort_requested:
        return _stop(inputs, StopReason.ABORTED)

    early = _BEFORE_FAILSAFE.get(phase)
    if early is not None:
        return early(state, inputs, config)
    reason = _failsafe(inputs)
    if reason is not StopReason.NONE:
        if phase is Phase.FLYING and config.resume_s > 0.0 and reason in RESUMABLE_REASONS:
            return _stop(inputs, reason, Phase.HELD)
        return _stop(inputs, reason)
    return _AIRBORNE[phase](state, inputs, config)


def _hold_or_timeout(
    state: MachineState, inputs: Inputs, config: MachineConfig, setpoint: SetpointKind
) -> Step:
    if _timed_out(state, inputs, config):
        return _stop(inputs, StopReason.TIMEOUT)
    return Step(state, setpoint)


def _keep_holding(state: MachineState, inputs: Inputs) -> Step:
    """STOPPED / HELD: the hold request owed once the link is back and the vehicle still in
    offboard; zero velocity while it shows offboard, nothing once it holds by itself."""
    if state.hold_pending and inputs.link_up:
        state = replace(state, hold_pending=False)
        if inputs.armed and inputs.in_offboard:
            return Step(state, SetpointKind.HOVER, (Action.HOLD,))
    keep_streaming = inputs.link_up and inputs.armed and inputs.in_offboard
    return Step(state, SetpointKind.HOVER if keep_streaming else SetpointKind.NONE)


def _stand_down(inputs: Inputs) -> Step:
    """The pilot (or anything but the service's own modes) changed mode: never fight it."""
    return Step(_enter(Phase.STOOD_DOWN, inputs.t_s, StopReason.PILOT_TAKEOVER), SetpointKind.NONE)


def _mode_ours(inputs: Inputs) -> bool:
    """The vehicle is in offboard or in the profile's hold: the service's own modes (its hold
    request, or the autopilot's fallback when the stream stopped), not a pilot's choice."""
    return inputs.in_offboard or inputs.in_hold


def _held(state: MachineState, inputs: Inputs, config: MachineConfig) -> Step:
    """HELD (module docstring): resume when all is fresh again within resume_s, else STOPPED."""
    reason = state.reason
    held_s = inputs.t_s - state.held_t_s
    if held_s < 0.0 or held_s > config.resume_s:
        # Too long (the first data back says so), or the autopilot's clock restarted (reboot).
        return _stop(inputs, reason)
    # The mode and arming are known only while the link is up.
    if inputs.link_up and not inputs.armed:
        return _stop(inputs, reason)
    if inputs.link_up and not _mode_ours(inputs):
        return _stand_down(inputs)
    if _failsafe(inputs) is StopReason.NONE:
        resuming = replace(state, phase=Phase.RESUMING, entered_t_s=inputs.t_s,
                           offboard_requested=False, hold_pending=False)
        return Step(resuming, SetpointKind.HOVER)
    return _keep_holding(state, inputs)


def _resuming(state: MachineState, inputs: Inputs, config: MachineConfig) -> Step:
    """RESUMING (module docstring): back to offboard from the hold, a fresh scan, FLYING."""
    reason = _failsafe(inputs)
    if reason is not StopReason.NONE:
        return _stop(inputs, reason)  # a second blip while resuming: no second chance
    if inputs.t_s - state.entered_t_s > config.resume_s + config.stream_before_offboard_s:
        return _stop(inputs, state.reason)
    if not inputs.mode_t_s > state.entered_t_s:
        # The mode shown is from before the blip (HEARTBEAT is 1 Hz): the autopilot may have
        # left offboard since. Stream zero velocity and wait for a heartbeat of now.
        return Step(state, SetpointKind.HOVER)
    if not inputs.armed:
        return _stop(inputs, state.reason)
    if not _mode_ours(inputs):
        return _stand_down(inputs)
    if inputs.in_offboard:
        if config.require_fresh_scan and not inputs.scan_t_s > state.held_t_s:
            return Step(state, SetpointKind.HOVER)
        if not inputs.obstacles_fresh:
            return Step(state, SetpointKind.HOVER)
        return Step(
            _enter(Phase.FLYING, inputs.t_s), SetpointKind.GUIDANCE, (Action.RESUME_GUIDANCE,)
        )
    if state.offboard_requested and inputs.command is CommandStatus.FAILED:
        return _stop(inputs, StopReason.COMMAND_REFUSED)
    if not state.offboard_requested and inputs.streaming_s >= config.stream_before_offboard_s:
        return Step(
            replace(state, offboard_requested=True), SetpointKind.HOVER, (Action.ENTER_OFFBOARD,)
        )
    return Step(state, SetpointKind.HOVER)


def _resting(state: MachineState, inputs: Inputs) -> Step:
    """IDLE, DONE, STOPPED, STOOD_DOWN: wait for a start; finish a stop's hold request."""
    if inputs.start_requested and can_start(state, inputs):
        return Step(_enter(Phase.LOADING, inputs.t_s), SetpointKind.NONE, (Action.LOAD_MISSION,))
    if state.phase is not Phase.STOPPED:
        return Step(state, SetpointKind.NONE)
    return _keep_holding(state, inputs)


def _loading(state: MachineState, inputs: Inputs, config: MachineConfig) -> Step:
    """LOADING: the mission download and the pre-flight check, then ARM (or the mode first)."""
    if inputs.preflight is CommandStatus.FAILED:
        return _stop(inputs, StopReason.PREFLIGHT_REFUSED)
    ready = inputs.preflight is CommandStatus.ACCEPTED
    if inputs.mission is MissionStatus.READY and ready:
        if config.mode_before_arm:
            return Step(
                _enter(Phase.ENTERING_MODE, inputs.t_s),
                SetpointKind.NONE,
                (Action.ENTER_OFFBOARD,),
            )
        return Step(_enter(Phase.ARMING, inputs.t_s), SetpointKind.NONE, (Action.ARM,))
    if inputs.mission is MissionStatus.FAILED:
        return _stop(inputs, StopReason.MISSION_FAILED)
    return _hold_or_timeout(state, inputs, config, SetpointKind.NONE)


def _entering_mode(state: MachineState, inputs: Inputs, config: MachineConfig) -> Step:
    """ENTERING_MODE (ArduPilot: GUIDED on the ground), then ARM."""
    if inputs.in_offboard:
        return Step(_enter(Phase.ARMING, inputs.t_s), SetpointKind.NONE, (Action.ARM,))
    if inputs.command is CommandStatus.FAILED:
        return _stop(inputs, StopReason.COMMAND_REFUSED)
    return _hold_or_timeout(state, inputs, config, SetpointKind.NONE)


def _arming(state: MachineState, inputs: Inputs, config: MachineConfig) -> Step:
    """ARMING, then TAKEOFF."""
    if inputs.armed:
        return Step(_enter(Phase.TAKING_OFF, inputs.t_s), SetpointKind.NONE, (Action.TAKEOFF,))
    if inputs.command is CommandStatus.FAILED:
        return _stop(inputs, StopReason.COMMAND_REFUSED)
    return _hold_or_timeout(state, inputs, config, SetpointKind.NONE)


def _taking_off(state: MachineState, inputs: Inputs, config: MachineConfig) -> Step:
    """TAKING_OFF to h, then FLYING (or ENTERING_OFFBOARD first)."""
    if inputs.command is CommandStatus.FAILED:
        return _stop(inputs, StopReason.COMMAND_REFUSED)
    if inputs.altitude_m >= config.takeoff_alt_m - config.takeoff_tolerance_m:
        if inputs.in_offboard:
            return Step(
                _enter(Phase.FLYING, inputs.t_s),
                SetpointKind.GUIDANCE,
                (Action.START_GUIDANCE,),
            )
        return Step(_enter(Phase.ENTERING_OFFBOARD, inputs.t_s), SetpointKind.HOVER)
    return _hold_or_timeout(state, inputs, config, SetpointKind.NONE)


def _entering_offboard(state: MachineState, inputs: Inputs, config: MachineConfig) -> Step:
    """ENTERING_OFFBOARD (PX4: setpoints first, then the mode), then FLYING."""
    if inputs.in_offboard:
        return Step(
            _enter(Phase.FLYING, inputs.t_s),
            SetpointKind.GUIDANCE,
            (Action.START_GUIDANCE,),
        )
    if state.offboard_requested and inputs.command is CommandStatus.FAILED:
        return _stop(inputs, StopReason.COMMAND_REFUSED)
    if not state.offboard_requested and inputs.streaming_s >= config.stream_before_offboard_s:
        return Step(
            replace(state, offboard_requested=True),
            SetpointKind.HOVER,
            (Action.ENTER_OFFBOARD,),
        )
    return _hold_or_timeout(state, inputs, config, SetpointKind.HOVER)


def _flying(state: MachineState, inputs: Inputs, config: MachineConfig) -> Step:
    """FLYING: guidance until arrival, a stop, or the pilot takes over."""
    if not inputs.in_offboard:
        # The pilot (or the autopilot's own failsafe) changed mode: never fight it.
        return Step(
            _enter(Phase.STOOD_DOWN, inputs.t_s, StopReason.PILOT_TAKEOVER),
            SetpointKind.NONE,
        )
    if not inputs.obstacles_fresh:
        return _stop(inputs, StopReason.OBSTACLES_STALE)
    if inputs.blind_ahead:
        return _stop(inputs, StopReason.BLIND_AHEAD)
    if inputs.blocked:
        reason = StopReason.NO_PROGRESS if inputs.no_progress else StopReason.BLOCKED
        return _stop(inputs, reason)
    if inputs.arrived:
        if config.on_arrival is OnArrival.LAND:
            return Step(_enter(Phase.LANDING, inputs.t_s), SetpointKind.HOVER, (Action.LAND,))
        return Step(_enter(Phase.HOLDING, inputs.t_s), SetpointKind.HOVER, (Action.HOLD,))
    return Step(state, SetpointKind.GUIDANCE)


def _holding(state: MachineState, inputs: Inputs, config: MachineConfig) -> Step:
    """HOLDING at T (on_arrival hold) until the autopilot shows its hold: DONE."""
    if inputs.in_hold or not inputs.in_offboard:
        return Step(_enter(Phase.DONE, inputs.t_s, StopReason.ARRIVED), SetpointKind.NONE)
    if inputs.command is CommandStatus.FAILED:
        return _stop(inputs, StopReason.COMMAND_REFUSED)
    return _hold_or_timeout(state, inputs, config, SetpointKind.HOVER)


def _landing(state: MachineState, inputs: Inputs, config: MachineConfig) -> Step:
    """LANDING at T (on_arrival land) until disarmed: DONE."""
    if not inputs.armed:
        return Step(_enter(Phase.DONE, inputs.t_s, StopReason.ARRIVED), SetpointKind.NONE)
    if inputs.command is CommandStatus.FAILED:
        return _stop(inputs, StopReason.COMMAND_REFUSED)
    setpoint = SetpointKind.HOVER if inputs.in_offboard else SetpointKind.NONE
    return _hold_or_timeout(state, inputs, config, setpoint)


#: Phases whose own rules come before the airborne failsafes.
_BEFORE_FAILSAFE: dict[Phase, Callable[[MachineState, Inputs, MachineConfig], Step]] = {
    Phase.LOADING: _loading,
    Phase.HELD: _held,
    Phase.RESUMING: _resuming,
}
#: The other non-resting phases, after the failsafes.
_AIRBORNE: dict[Phase, Callable[[MachineState, Inputs, MachineConfig], Step]] = {
    Phase.ENTERING_MODE: _entering_mode,
    Phase.ARMING: _arming,
    Phase.TAKING_OFF: _taking_off,
    Phase.ENTERING_OFFBOARD: _entering_offboard,
    Phase.FLYING: _flying,
    Phase.HOLDING: _holding,
    Phase.LANDING: _landing,
}
