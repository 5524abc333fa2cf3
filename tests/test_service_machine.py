"""The service's pure state machine: every transition and failsafe, without sockets."""

from __future__ import annotations

from dataclasses import replace

import pytest

from geoavoid_mav.service.machine import (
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

# GA_RESUME_T 0 (never resume): every stale-data stop is final, as these tests check; the
# resume after a blip (GA_RESUME_T > 0) is tests/test_links_resume.py's.
PX4 = MachineConfig(
    mode_before_arm=False, stream_before_offboard_s=1.0, takeoff_alt_m=5.0, resume_s=0.0
)
ARDU = MachineConfig(
    mode_before_arm=True, stream_before_offboard_s=0.0, takeoff_alt_m=5.0, resume_s=0.0
)


def run_to(phase: Phase, config: MachineConfig) -> tuple[MachineState, Inputs]:
    """Drive the machine from IDLE to ``phase`` along the normal path, return state and inputs."""
    state = MachineState()
    inp = Inputs(t_s=10.0, altitude_m=0.0)
    out = step(state, replace(inp, start_requested=True), config)
    assert out.actions == (Action.LOAD_MISSION,)
    state = out.state
    if phase is Phase.LOADING:
        return state, inp
    inp = replace(inp, t_s=10.5, mission=MissionStatus.READY)
    out = step(state, inp, config)
    state = out.state
    if config.mode_before_arm:
        assert out.actions == (Action.ENTER_OFFBOARD,)
        if phase is Phase.ENTERING_MODE:
            return state, inp
        inp = replace(inp, t_s=11.0, in_offboard=True)
        out = step(state, inp, config)
        state = out.state
    assert out.actions == (Action.ARM,)
    if phase is Phase.ARMING:
        return state, inp
    inp = replace(inp, t_s=11.5, armed=True)
    out = step(state, inp, config)
    assert out.actions == (Action.TAKEOFF,)
    state = out.state
    if phase is Phase.TAKING_OFF:
        return state, inp
    inp = replace(inp, t_s=15.0, altitude_m=4.8)
    out = step(state, inp, config)
    state = out.state
    if not config.mode_before_arm:
        assert state.phase is Phase.ENTERING_OFFBOARD
        if phase is Phase.ENTERING_OFFBOARD:
            return state, inp
        inp = replace(inp, t_s=16.1, streaming_s=1.1)
        out = step(state, inp, config)
        assert out.actions == (Action.ENTER_OFFBOARD,)
        state = out.state
        inp = replace(inp, t_s=16.2, in_offboard=True)
        out = step(state, inp, config)
        state = out.state
    assert out.actions == (Action.START_GUIDANCE,)
    assert state.phase is Phase.FLYING
    return state, inp


@pytest.mark.parametrize("config", [PX4, ARDU], ids=["px4", "ardupilot"])
def test_normal_mission_hold_at_target(config: MachineConfig) -> None:
    state, inp = run_to(Phase.FLYING, config)
    out = step(state, replace(inp, t_s=20.0), config)
    assert out.setpoint is SetpointKind.GUIDANCE
    assert out.state.phase is Phase.FLYING
    out = step(out.state, replace(inp, t_s=30.0, arrived=True), config)
    assert out.state.phase is Phase.HOLDING
    assert out.actions == (Action.HOLD,)
    assert out.setpoint is SetpointKind.HOVER
    out = step(out.state, replace(inp, t_s=30.5, in_hold=True, in_offboard=False), config)
    assert out.state.phase is Phase.DONE
    assert out.state.reason is StopReason.ARRIVED
    assert out.setpoint is SetpointKind.NONE


def test_land_on_arrival_done_when_disarmed() -> None:
    config = replace(PX4, on_arrival=OnArrival.LAND)
    state, inp = run_to(Phase.FLYING, config)
    out = step(state, replace(inp, t_s=30.0, arrived=True), config)
    assert (out.state.phase, out.actions) == (Phase.LANDING, (Action.LAND,))
    out = step(out.state, replace(inp, t_s=31.0, in_offboard=False), config)
    assert out.state.phase is Phase.LANDING
    assert out.setpoint is SetpointKind.NONE
    out = step(out.state, replace(inp, t_s=40.0, in_offboard=False, armed=False), config)
    assert out.state.phase is Phase.DONE


def test_px4_waits_for_streaming_before_offboard_request() -> None:
    state, inp = run_to(Phase.ENTERING_OFFBOARD, PX4)
    out = step(state, replace(inp, t_s=15.5, streaming_s=0.5), PX4)
    assert out.actions == ()
    assert out.setpoint is SetpointKind.HOVER
    out = step(out.state, replace(inp, t_s=16.0, streaming_s=1.0), PX4)
    assert out.actions == (Action.ENTER_OFFBOARD,)
    # The request is sent once, not on every tick while the mode change is pending.
    out = step(out.state, replace(inp, t_s=16.02, streaming_s=1.02), PX4)
    assert out.actions == ()


def test_takeoff_not_done_below_tolerance() -> None:
    state, inp = run_to(Phase.TAKING_OFF, PX4)
    out = step(state, replace(inp, t_s=14.0, altitude_m=4.6), PX4)
    assert out.state.phase is Phase.TAKING_OFF
    out = step(out.state, replace(inp, t_s=14.1, altitude_m=4.71), PX4)
    assert out.state.phase is Phase.ENTERING_OFFBOARD


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"position_fresh": False}, StopReason.POSITION_STALE),
        ({"attitude_fresh": False}, StopReason.ATTITUDE_STALE),
        ({"obstacles_fresh": False}, StopReason.OBSTACLES_STALE),
        ({"blind_ahead": True}, StopReason.BLIND_AHEAD),
        ({"blocked": True}, StopReason.BLOCKED),
        ({"abort_requested": True}, StopReason.ABORTED),
        ({"shutdown_requested": True}, StopReason.SHUTDOWN),
    ],
)
def test_flying_failsafes_hover_then_hold(change: dict[str, bool], reason: StopReason) -> None:
    state, inp = run_to(Phase.FLYING, PX4)
    out = step(state, replace(inp, t_s=20.0, **change), PX4)
    assert out.state.phase is Phase.STOPPED
    assert out.state.reason is reason
    assert out.actions == (Action.HOLD,)
    assert out.setpoint is SetpointKind.HOVER
    # Still in offboard: keep the zero-velocity stream until the hold shows in the heartbeat.
    out = step(out.state, replace(inp, t_s=20.1), PX4)
    assert (out.setpoint, out.actions) == (SetpointKind.HOVER, ())
    out = step(out.state, replace(inp, t_s=20.2, in_offboard=False, in_hold=True), PX4)
    assert out.setpoint is SetpointKind.NONE
    assert out.state.phase is Phase.STOPPED


def test_heartbeat_lost_stops_streaming_and_holds_when_back() -> None:
    state, inp = run_to(Phase.FLYING, PX4)
    out = step(state, replace(inp, t_s=20.0, link_up=False), PX4)
    assert out.state.phase is Phase.STOPPED
    assert out.state.reason is StopReason.HEARTBEAT_LOST
    assert out.setpoint is SetpointKind.NONE
    assert out.actions == ()
    out = step(out.state, replace(inp, t_s=20.0, link_up=False), PX4)
    assert (out.setpoint, out.actions) == (SetpointKind.NONE, ())
    # Back, and the autopilot still shows offboard: ask for hold, exactly once.
    out = step(out.state, replace(inp, t_s=21.0), PX4)
    assert out.actions == (Action.HOLD,)
    out = step(out.state, replace(inp, t_s=21.1), PX4)
    assert out.actions == ()


def test_heartbeat_back_after_autopilot_failsafe_sends_nothing() -> None:
    state, inp = run_to(Phase.FLYING, PX4)
    out = step(state, replace(inp, t_s=20.0, link_up=False), PX4)
    out = step(out.state, replace(inp, t_s=22.0, in_offboard=False, in_hold=True), PX4)
    assert (out.setpoint, out.actions) == (SetpointKind.NONE, ())


def test_pilot_takeover_stands_down_and_never_fights() -> None:
    state, inp = run_to(Phase.FLYING, ARDU)
    out = step(state, replace(inp, t_s=20.0, in_offboard=False), ARDU)
    assert out.state.phase is Phase.STOOD_DOWN
    assert out.state.reason is StopReason.PILOT_TAKEOVER
    assert (out.setpoint, out.actions) == (SetpointKind.NONE, ())
    # Even if the pilot switches back to guided, the service does not resume by itself.
    for t in (21.0, 22.0, 100.0):
        out = step(out.state, replace(inp, t_s=t, in_offboard=True), ARDU)
        assert (out.state.phase, out.setpoint, out.actions) == (
            Phase.STOOD_DOWN,
            SetpointKind.NONE,
            (),
        )


def test_refused_commands_and_timeouts_stop() -> None:
    state, inp = run_to(Phase.ARMING, PX4)
    out = step(state, replace(inp, t_s=11.0, command=CommandStatus.FAILED), PX4)
    assert (out.state.phase, out.state.reason) == (Phase.STOPPED, StopReason.COMMAND_REFUSED)
    assert out.actions == ()  # not armed: nothing to hold
    state, inp = run_to(Phase.TAKING_OFF, PX4)
    out = step(state, replace(inp, t_s=11.5 + 59.0, altitude_m=1.0), PX4)
    assert out.state.phase is Phase.TAKING_OFF
    out = step(out.state, replace(inp, t_s=11.5 + 60.5, altitude_m=1.0), PX4)
    assert (out.state.phase, out.state.reason) == (Phase.STOPPED, StopReason.TIMEOUT)
    assert out.actions == (Action.HOLD,)


def test_mission_failure_and_abort_while_loading() -> None:
    state, inp = run_to(Phase.LOADING, PX4)
    out = step(state, replace(inp, t_s=11.0, mission=MissionStatus.FAILED), PX4)
    assert out.state.reason is StopReason.MISSION_FAILED
    state, inp = run_to(Phase.LOADING, PX4)
    out = step(state, replace(inp, t_s=11.0, abort_requested=True), PX4)
    assert out.state.reason is StopReason.ABORTED


def test_start_only_when_resting_with_link_and_position() -> None:
    idle = MachineState()
    assert can_start(idle, Inputs(t_s=0.0))
    assert not can_start(idle, Inputs(t_s=0.0, link_up=False))
    assert not can_start(idle, Inputs(t_s=0.0, position_fresh=False))
    flying, inp = run_to(Phase.FLYING, PX4)
    assert not can_start(flying, inp)
    # A start request while flying changes nothing.
    out = step(flying, replace(inp, t_s=20.0, start_requested=True), PX4)
    assert (out.state, out.actions) == (flying, ())
    # IDLE without a request stays IDLE forever.
    out = step(idle, Inputs(t_s=5.0, armed=True, in_offboard=True), PX4)
    assert (out.state.phase, out.setpoint, out.actions) == (Phase.IDLE, SetpointKind.NONE, ())


def test_restart_after_done_is_a_new_mission() -> None:
    state, inp = run_to(Phase.FLYING, PX4)
    out = step(state, replace(inp, t_s=30.0, arrived=True), PX4)
    out = step(out.state, replace(inp, t_s=31.0, in_hold=True, in_offboard=False), PX4)
    assert out.state.phase is Phase.DONE
    out = step(out.state, replace(inp, t_s=40.0, start_requested=True), PX4)
    assert out.state == MachineState(phase=Phase.LOADING, entered_t_s=40.0)
    assert out.actions == (Action.LOAD_MISSION,)


@pytest.mark.parametrize("config", [PX4, ARDU], ids=["px4", "ardupilot"])
def test_loading_waits_for_the_preflight_check_and_stops_when_it_fails(
    config: MachineConfig,
) -> None:
    state, inp = run_to(Phase.LOADING, config)
    ready = replace(inp, t_s=10.5, mission=MissionStatus.READY)
    pending = step(state, replace(ready, preflight=CommandStatus.PENDING), config)
    assert pending.state.phase is Phase.LOADING  # the mission alone is not enough
    assert pending.actions == ()
    failed = step(state, replace(ready, preflight=CommandStatus.FAILED), config)
    assert failed.state.phase is Phase.STOPPED
    assert failed.state.reason is StopReason.PREFLIGHT_REFUSED
    assert failed.setpoint is SetpointKind.NONE  # on the ground, disarmed: nothing to stream
    assert Action.ARM not in failed.actions
    assert Action.ENTER_OFFBOARD not in failed.actions
    # A failed check wins even while the mission is still loading.
    early = step(state, replace(inp, t_s=10.2, preflight=CommandStatus.FAILED), config)
    assert early.state.reason is StopReason.PREFLIGHT_REFUSED
    passed = step(state, replace(ready, preflight=CommandStatus.ACCEPTED), config)
    assert passed.state.phase is (Phase.ENTERING_MODE if config.mode_before_arm else Phase.ARMING)


def test_blocked_by_no_progress_is_its_own_stop_reason() -> None:
    state, inp = run_to(Phase.FLYING, PX4)
    flying = replace(inp, t_s=20.0, armed=True, in_offboard=True)
    stalled = step(state, replace(flying, blocked=True, no_progress=True), PX4)
    assert stalled.state.phase is Phase.STOPPED
    assert stalled.state.reason is StopReason.NO_PROGRESS
    assert stalled.setpoint is SetpointKind.HOVER
    assert stalled.actions == (Action.HOLD,)
    target = step(state, replace(flying, blocked=True), PX4)
    assert target.state.reason is StopReason.BLOCKED
    # no_progress alone (not BLOCKED) stops nothing.
    assert step(state, replace(flying, no_progress=True), PX4).state.phase is Phase.FLYING
