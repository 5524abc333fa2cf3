"""Resume after a blip (GA_RESUME_T), as the pure state machine sees it: HELD, RESUMING, FLYING
again, or STOPPED / STOOD_DOWN; and the dispatcher's liveness and order rules it relies on."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.dispatcher import Dispatcher
from geoavoid_mav.service.machine import (
    Action,
    CommandStatus,
    Inputs,
    MachineConfig,
    MachineState,
    Phase,
    SetpointKind,
    StopReason,
    step,
)

pytestmark = [pytest.mark.unit]

PX4 = MachineConfig(mode_before_arm=False, stream_before_offboard_s=1.0, resume_s=3.0)
ARDU = MachineConfig(mode_before_arm=True, stream_before_offboard_s=0.0, resume_s=3.0)

#: flying in offboard at altitude, everything fresh, a scan just in; the mode as of "now" on
#: every tick (mode_t_s inf: a heartbeat just arrived), except where a test says otherwise
FLYING_INPUTS = Inputs(
    t_s=20.0, armed=True, in_offboard=True, altitude_m=5.0, scan_t_s=19.95, mode_t_s=math.inf
)


def flying() -> MachineState:
    return MachineState(phase=Phase.FLYING, entered_t_s=15.0)


def test_a_cut_holds_then_resumes_in_guided_ardupilot() -> None:
    """Both ways cut: HELD streams nothing (GUIDED zeroes the velocity after GUID_TIMEOUT and
    stays GUIDED); data back 2 s later: RESUMING, a scan newer than the hold, FLYING."""
    out = step(flying(), replace(FLYING_INPUTS, link_up=False, position_fresh=False), ARDU)
    assert out.state.phase is Phase.HELD
    assert out.state.reason is StopReason.HEARTBEAT_LOST
    assert (out.setpoint, out.actions) == (SetpointKind.NONE, ())
    assert out.state.held_t_s == 20.0
    # Nothing new while the link is down: the autopilot's clock the shell sees stands still.
    out = step(out.state, replace(FLYING_INPUTS, link_up=False, position_fresh=False), ARDU)
    assert out.state.phase is Phase.HELD
    back = replace(FLYING_INPUTS, t_s=22.0, scan_t_s=19.95)
    out = step(out.state, back, ARDU)
    assert out.state.phase is Phase.RESUMING
    assert out.setpoint is SetpointKind.HOVER
    # Still in GUIDED, but no scan since the hold yet: hover, wait.
    out = step(out.state, replace(back, t_s=22.02), ARDU)
    assert (out.state.phase, out.setpoint, out.actions) == (
        Phase.RESUMING, SetpointKind.HOVER, ()
    )
    out = step(out.state, replace(back, t_s=22.1, scan_t_s=22.08), ARDU)
    assert out.state.phase is Phase.FLYING
    assert out.actions == (Action.RESUME_GUIDANCE,)
    assert out.state.reason is StopReason.NONE


def test_px4_back_from_its_hold_fallback_reenters_offboard_after_streaming() -> None:
    """Position stale with the link up: held as a stop is (HOLD request, hover while in
    offboard); PX4 shows AUTO.LOITER; data back: stream 1 s, then OFFBOARD, then FLYING."""
    out = step(flying(), replace(FLYING_INPUTS, position_fresh=False), PX4)
    assert out.state.phase is Phase.HELD
    assert out.state.reason is StopReason.POSITION_STALE
    assert (out.setpoint, out.actions) == (SetpointKind.HOVER, (Action.HOLD,))
    in_hold = replace(FLYING_INPUTS, in_offboard=False, in_hold=True)
    out = step(out.state, replace(in_hold, t_s=20.5, position_fresh=False), PX4)
    assert (out.state.phase, out.setpoint) == (Phase.HELD, SetpointKind.NONE)
    out = step(out.state, replace(in_hold, t_s=21.0, streaming_s=0.0), PX4)
    assert (out.state.phase, out.setpoint, out.actions) == (
        Phase.RESUMING, SetpointKind.HOVER, ()
    )
    out = step(out.state, replace(in_hold, t_s=21.5, streaming_s=0.5), PX4)
    assert out.actions == ()  # PX4 refuses OFFBOARD before the stream has run 1 s
    out = step(out.state, replace(in_hold, t_s=22.0, streaming_s=1.0), PX4)
    assert out.actions == (Action.ENTER_OFFBOARD,)
    out = step(out.state, replace(in_hold, t_s=22.1, streaming_s=1.1), PX4)
    assert out.actions == ()  # asked once
    out = step(out.state, replace(FLYING_INPUTS, t_s=22.3, scan_t_s=22.25), PX4)
    assert (out.state.phase, out.actions) == (Phase.FLYING, (Action.RESUME_GUIDANCE,))


def test_resuming_waits_for_a_heartbeat_of_after_the_blip() -> None:
    """The mode shown before the blip is stale (PX4 may have left OFFBOARD during it): no
    FLYING on it, however fresh the rest; the cut counts from the pose last known."""
    out = step(flying(), replace(FLYING_INPUTS, t_s=22.0, pose_t_s=20.0, mode_t_s=19.9,
                                 position_fresh=False), PX4)
    assert (out.state.phase, out.state.held_t_s) == (Phase.HELD, 20.0)
    stale_mode = replace(FLYING_INPUTS, t_s=22.02, scan_t_s=22.0, mode_t_s=19.9)
    out = step(out.state, stale_mode, PX4)
    assert out.state.phase is Phase.RESUMING
    for t in (22.04, 22.5, 22.9):
        out = step(out.state, replace(stale_mode, t_s=t, scan_t_s=t), PX4)
        assert (out.state.phase, out.setpoint, out.actions) == (
            Phase.RESUMING, SetpointKind.HOVER, ()
        )
    # The first heartbeat after the blip shows AUTO.LOITER: re-enter from there.
    hold = replace(stale_mode, t_s=23.0, mode_t_s=22.95, in_offboard=False, in_hold=True,
                   streaming_s=1.0)
    assert step(out.state, hold, PX4).actions == (Action.ENTER_OFFBOARD,)
    # A 6 s cut seen only when the data came back: STOPPED at once.
    out = step(flying(), replace(FLYING_INPUTS, t_s=26.0, pose_t_s=20.0, position_fresh=False),
               PX4)
    out = step(out.state, replace(FLYING_INPUTS, t_s=26.02), PX4)
    assert (out.state.phase, out.state.reason) == (Phase.STOPPED, StopReason.POSITION_STALE)


def test_data_back_after_resume_t_stays_stopped_with_its_reason() -> None:
    out = step(flying(), replace(FLYING_INPUTS, link_up=False, position_fresh=False), PX4)
    out = step(out.state, replace(FLYING_INPUTS, t_s=23.01), PX4)  # 3.01 s > GA_RESUME_T
    assert out.state.phase is Phase.STOPPED
    assert out.state.reason is StopReason.HEARTBEAT_LOST
    # Still in offboard: the hold a stop owes the autopilot, asked once.
    holds = []
    # And STOPPED is final: fresh data, a scan, nothing brings the flight back.
    for t in (23.02, 23.1, 24.0, 30.0):
        out = step(out.state, replace(FLYING_INPUTS, t_s=t, scan_t_s=t), PX4)
        assert out.state.phase is Phase.STOPPED
        holds += out.actions
    assert holds == [Action.HOLD]


@pytest.mark.parametrize(
    ("change", "phase", "reason"),
    [
        # The pilot (or anything but the service's own hold) changed mode: stand down.
        ({"in_offboard": False, "in_hold": False}, Phase.STOOD_DOWN, StopReason.PILOT_TAKEOVER),
        ({"armed": False}, Phase.STOPPED, StopReason.POSITION_STALE),
        ({"t_s": 10.0}, Phase.STOPPED, StopReason.POSITION_STALE),  # clock reset: a reboot
        ({"abort_requested": True}, Phase.STOPPED, StopReason.ABORTED),
    ],
)
def test_held_never_resumes_against_the_pilot_a_reboot_or_an_abort(
    change: dict[str, object], phase: Phase, reason: StopReason
) -> None:
    out = step(flying(), replace(FLYING_INPUTS, position_fresh=False), PX4)
    assert out.state.phase is Phase.HELD
    out = step(out.state, replace(FLYING_INPUTS, **{"t_s": 21.0, **change}), PX4)
    assert (out.state.phase, out.state.reason) == (phase, reason)


def test_resuming_second_blip_pilot_or_refusal_end_it() -> None:
    held = step(flying(), replace(FLYING_INPUTS, position_fresh=False), PX4).state
    resuming = step(held, replace(FLYING_INPUTS, t_s=21.0, in_offboard=False, in_hold=True),
                    PX4).state
    assert resuming.phase is Phase.RESUMING
    base = replace(FLYING_INPUTS, in_offboard=False, in_hold=True)
    out = step(resuming, replace(base, t_s=21.2, attitude_fresh=False), PX4)
    assert (out.state.phase, out.state.reason) == (Phase.STOPPED, StopReason.ATTITUDE_STALE)
    out = step(resuming, replace(base, t_s=21.2, in_hold=False), PX4)
    assert out.state.phase is Phase.STOOD_DOWN
    asked = step(resuming, replace(base, t_s=22.0, streaming_s=1.0), PX4).state
    out = step(asked, replace(base, t_s=22.2, command=CommandStatus.FAILED), PX4)
    assert (out.state.phase, out.state.reason) == (Phase.STOPPED, StopReason.COMMAND_REFUSED)
    # Never back in offboard: bounded by GA_RESUME_T + the stream PX4 wants first (4 s).
    out = step(asked, replace(base, t_s=25.01, streaming_s=4.0), PX4)
    assert (out.state.phase, out.state.reason) == (Phase.STOPPED, StopReason.POSITION_STALE)


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"obstacles_fresh": False}, StopReason.OBSTACLES_STALE),
        ({"blind_ahead": True}, StopReason.BLIND_AHEAD),
    ],
)
def test_only_link_and_pose_blips_are_resumable(
    change: dict[str, bool], reason: StopReason
) -> None:
    out = step(flying(), replace(FLYING_INPUTS, **change), PX4)
    assert (out.state.phase, out.state.reason) == (Phase.STOPPED, reason)


def test_resume_t_zero_never_resumes() -> None:
    config = replace(PX4, resume_s=0.0)
    out = step(flying(), replace(FLYING_INPUTS, position_fresh=False), config)
    assert (out.state.phase, out.state.reason) == (Phase.STOPPED, StopReason.POSITION_STALE)


# --------------------------------------------------------------------------- the dispatcher


class Autopilot:
    """Real MAVLink 2 bytes from system 1 component 1, parsed back as a link would."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self._parser = mavlink.MAVLink(None)

    def wire(self, msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
        parsed = self._parser.parse_buffer(msg.pack(self.mav))
        assert parsed is not None
        assert len(parsed) == 1
        return parsed[0]

    def position(self, t_ms: int, x: float = 0.0) -> mavlink.MAVLink_message:
        return self.wire(self.mav.local_position_ned_encode(t_ms, x, 0.0, -5.0, 1.0, 0, 0))

    def scan(self, t_us: int) -> mavlink.MAVLink_message:
        return self.wire(self.mav.obstacle_distance_encode(
            t_us, 0, [500] * 72, 5, 20, 500, 0.0, 0.0, 12))


def test_liveness_is_any_autopilot_message_not_the_heartbeat_alone() -> None:
    ap = Autopilot()
    d = Dispatcher()
    d.handle(ap.wire(ap.mav.heartbeat_encode(2, 12, 1, 0, 3)), now_wall_s=100.0)
    for i in range(250):  # 5 s of positions at 50 Hz, no heartbeat
        d.handle(ap.position(1000 + 20 * i), now_wall_s=100.0 + 0.02 * i)
    assert d.age_s("HEARTBEAT", 105.0) == pytest.approx(5.0)
    assert d.link_age_s(105.0) == pytest.approx(0.02)
    # A message of another system (a ground station's) keeps nothing alive.
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    d.handle(mavlink.MAVLink(None).parse_buffer(
        gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs))[0], now_wall_s=108.0)
    assert d.link_age_s(108.0) == pytest.approx(3.02)


def test_order_drops_and_counts_older_and_duplicate_stamps_per_stream() -> None:
    ap = Autopilot()
    d = Dispatcher()
    accepted = [d.handle(ap.position(t, x=t / 1000.0), 1.0) for t in (100, 140, 120, 140, 160)]
    assert accepted == [True, True, False, False, True]
    assert d.latest("LOCAL_POSITION_NED").time_boot_ms == 160
    assert d.count("LOCAL_POSITION_NED") == 3
    assert d.out_of_order_counts == {"LOCAL_POSITION_NED": 2}
    # Scans (time_usec): an older one is dropped; one with the same stamp is not a clock
    # duplicate and passes (a sensor that does not stamp sends 0 every time).
    assert [d.handle(ap.scan(t), 1.0) for t in (200_000, 100_000, 300_000)] == [
        True, False, True
    ]
    assert d.out_of_order_total == 3
    # Dropped messages are still traffic: the link stays alive on them.
    assert d.link_age_s(1.0) == 0.0


def test_a_stale_datagram_seconds_late_is_not_a_reboot() -> None:
    ap = Autopilot()
    d = Dispatcher()
    for t in range(10_000, 10_200, 20):
        assert d.handle(ap.position(t), 1.0)
    assert not d.handle(ap.position(5_000), 1.1)  # 5 s late, alone
    for t in range(10_200, 10_300, 20):  # the old clock goes on
        assert d.handle(ap.position(t), 1.2)
    assert not d.handle(ap.position(5_020), 1.3)  # another stale one: no three in a row
    assert d.clock_resets == 0
    assert d.autopilot_time_s == pytest.approx(10.28)


def test_the_rate_check_judges_the_sending_rate_not_the_loss() -> None:
    """30 % of a 50 Hz stream lost in bursts, the rest reordered: still 50 Hz sent (the median
    stamp spacing); a stream slowed to 5 Hz is 5 Hz however little is lost."""
    ap = Autopilot()
    d = Dispatcher(rate_window_s=2.0)
    stamps = [t for i, t in enumerate(range(0, 4000, 20)) if i % 10 not in (3, 4, 7)]
    for i in range(0, len(stamps) - 1, 2):
        stamps[i], stamps[i + 1] = stamps[i + 1], stamps[i]
    for t in stamps:
        d.handle(ap.position(1000 + t), 1.0)
    assert d.sent_rate_hz("LOCAL_POSITION_NED") == pytest.approx(50.0)
    assert d.rate_problems({"LOCAL_POSITION_NED": 50.0}, tolerance=0.3) == ()
    slow = Dispatcher()
    for t in range(0, 4000, 200):
        slow.handle(ap.position(1000 + t), 1.0)
    assert slow.sent_rate_hz("LOCAL_POSITION_NED") == pytest.approx(5.0)
    assert slow.rate_problems({"LOCAL_POSITION_NED": 50.0}, tolerance=0.3) == (
        "LOCAL_POSITION_NED: 5.0 Hz, expected 50 Hz",
    )


def test_one_message_stamped_far_ahead_does_not_block_the_stream() -> None:
    """A corrupt or forged position stamped hours ahead (a fuzzer's, through the autopilot's
    routing) is held as a jump and dropped; the true stream goes on. A real jump (the stream
    back after a 6 s cut) is taken on its third message."""
    ap = Autopilot()
    d = Dispatcher()
    for t in range(10_000, 10_200, 20):
        assert d.handle(ap.position(t), 1.0)
    assert not d.handle(ap.position(4_000_000_000), 1.0)
    assert d.handle(ap.position(10_200), 1.0)  # the true stream, not "older"
    assert d.autopilot_time_s == pytest.approx(10.2)
    back = [d.handle(ap.position(t), 2.0) for t in (16_200, 16_220, 16_240, 16_260)]
    assert back == [False, False, True, True]
    assert d.autopilot_time_s == pytest.approx(16.26)
    assert d.clock_resets == 0
    assert d.out_of_order_counts["LOCAL_POSITION_NED jump"] == 3
