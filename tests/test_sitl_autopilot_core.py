"""The autopilot core in-process: the real vehicle, parameter server and sensors, every message
through real MAVLink 2 bytes both ways, only the sockets left out (the UDP tests add them).
Fast enough to fly many seconds of simulated time per test."""

from __future__ import annotations

import logging
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.mavlink.messages import SERVICE_COMPONENT_ID, new_encoder
from geoavoid_mav.mavlink.modes import FlightMode
from sitl.autopilot.clock import MessageSchedule, SimClock, steps_for_rate
from sitl.autopilot.personality import Phase
from sitl.world import Cylinder, SimWorld
from tests.tools.sitl_core import Rig


def test_rates_must_divide_the_control_rate() -> None:
    assert steps_for_rate(50.0, 200.0, what="x") == 4
    with pytest.raises(ConfigError, match=r"sensor\.rate_hz: 7 Hz is not an integer divisor"):
        steps_for_rate(7.0, 200.0, what="sensor.rate_hz")
    with pytest.raises(ConfigError, match="control_rate_hz"):
        SimClock.at_rate(300.0)  # 3333.3 us per step
    schedule = MessageSchedule(SimClock.at_rate(200), {32: (50.0, "LOCAL_POSITION_NED rate")})
    assert schedule.set_interval_us(32, 33_333) == 7  # nearest whole step
    assert schedule.interval_us(32) == 35_000
    assert schedule.set_interval_us(32, -1) == 0
    assert schedule.due(0) == []
    assert schedule.set_interval_us(32, 0) == 4
    with pytest.raises(ConfigError, match=r"sensor\.rate_hz"):
        Rig(world=SimWorld(sensor=SimWorld().sensor.__class__(rate_hz=7.0)))


def test_setpoints_are_saturated_and_non_finite_ones_refused() -> None:
    rig = Rig()
    rig.take_off()
    rig.run(2.0, (20.0, 0.0, -9.0, 8.0))  # far beyond every limit
    sp = rig.ap.setpoint
    assert sp is not None
    assert (sp.vx_mps, sp.vy_mps) == pytest.approx((0.0, 10.0))  # north, 10 m/s cap
    assert sp.vz_mps == pytest.approx(3.0)  # climb cap
    assert sp.omega_rad_s == pytest.approx(-3.0)  # clockwise yaw rate, 3 rad/s cap
    assert rig.ap.saturated_setpoints > 0
    rig.setpoint(math.nan, 0.0)
    rig.setpoint(1.0, math.inf)
    # ArduPilot answers a bad target with mode_guided.init(true): it stops and holds here
    assert rig.ap.setpoint is None
    hold = rig.ap.hold_target
    s = rig.vehicle.state
    assert hold is not None
    assert math.hypot(hold.x_m - s.x_m, hold.y_m - s.y_m) < 1e-9
    assert rig.ap.refused_setpoints == 2
    texts = [m.text for m in rig.wire.take("STATUSTEXT")]
    assert texts.count("Setpoint refused: non-finite value") == 1


def test_brake_holds_and_loiter_without_rc_descends_and_auto_disarms() -> None:
    rig = Rig()
    rig.take_off()
    rig.run(3.0, (2.0, 0.0, 0.0, 0.0))
    s = rig.vehicle.state
    assert s.vy_mps == pytest.approx(2.0, abs=0.1)
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 17) == 0  # BRAKE
    entry = (s.x_m, s.y_m)
    rig.run(4.0, (2.0, 0.0, 0.0, 0.0))  # setpoints are ignored outside GUIDED
    s = rig.vehicle.state
    assert math.hypot(s.vx_mps, s.vy_mps) < 0.1
    assert math.hypot(s.x_m - entry[0], s.y_m - entry[1]) < 0.5
    assert s.z_m == pytest.approx(4.0, abs=0.1)  # BRAKE holds the altitude too
    # LOITER follows the RC throttle; with no transmitter it sits at its minimum: the
    # vehicle descends over where it was (as the real ArduCopter does), lands, stays armed
    # and DISARM_DELAY (10 s) later disarms itself.
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 5) == 0  # LOITER
    entry = (s.x_m, s.y_m, s.z_m)
    rig.run(1.5)
    s = rig.vehicle.state
    assert s.vz_mps < -1.5  # PILOT_SPEED_UP's 2.5 m/s, capped by the vehicle's descent limit
    assert math.hypot(s.x_m - entry[0], s.y_m - entry[1]) < 0.3
    rig.run(2.5)
    assert rig.vehicle.on_ground
    assert rig.ap.armed
    assert rig.ap.mode is FlightMode.HOLD
    rig.run(6.0)
    assert rig.ap.armed  # not yet: about 7.5 s on the ground
    rig.run(4.0)
    assert not rig.ap.armed
    assert "Auto-disarm: on the ground, not taking off" in [
        m.text for m in rig.wire.take("STATUSTEXT")]


def test_px4_hold_as_the_service_asks_for_it_and_refusals() -> None:
    rig = Rig("px4")
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 17) == mavlink.MAV_RESULT_DENIED
    assert rig.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == (
        mavlink.MAV_RESULT_TEMPORARILY_REJECTED)  # not armed
    assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert rig.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == 0
    rig.run(5.0)
    assert rig.vehicle.state.z_m == pytest.approx(2.5, abs=0.2)  # MIS_TAKEOFF_ALT
    assert rig.ap.mode is FlightMode.HOLD  # AUTO.LOITER after the take-off
    rig.run(1.2, (0.0, 0.0, 0.0, 0.0))
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == 0
    rig.wire.take("HEARTBEAT")
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3) == 0  # AUTO.LOITER
    [hb] = rig.wire.take("HEARTBEAT")
    assert hb.custom_mode == (4 << 16) | (3 << 24)
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 1) == mavlink.MAV_RESULT_DENIED  # MANUAL
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 0, 4, 3) == mavlink.MAV_RESULT_DENIED
    assert rig.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), 5000.0) == (
        mavlink.MAV_RESULT_DENIED)  # 4512 m above home
    # LAND lands and disarms; the heartbeat shows it
    assert rig.command(mavlink.MAV_CMD_NAV_LAND) == 0
    rig.run(6.0)
    assert not rig.ap.armed
    assert rig.vehicle.on_ground
    assert rig.ap.phase is Phase.ON_GROUND


def test_a_moving_obstacle_waits_for_tracking_then_is_sensed_where_it_is_now() -> None:
    world = SimWorld(obstacles=(Cylinder("M", 6.0, 0.0, 0.5, vx_mps=-1.0),))
    rig = Rig(world=world)
    rig.wire.take("OBSTACLE_DISTANCE")
    rig.run(1.0)  # no tracking yet: the cylinder waits at its t = 0 place, 5.5 m from its surface
    scans = rig.wire.take("OBSTACLE_DISTANCE")
    assert len(scans) == 10  # 10 Hz
    assert {s.distances[0] for s in scans} == {501}  # free: beyond the 5 m range
    assert rig.ap.track_start_s is None
    # The companion starts tracking on the LOCAL_POSITION_NED of t = 1 s: its FLYING text,
    # then that tick's answer stamped 1000 ms. World time 0 is that moment.
    companion = new_encoder(1, SERVICE_COMPONENT_ID)
    for msg in (mavlink.MAVLink_statustext_message(6, b"geoavoid: FLYING"),
                mavlink.MAVLink_named_value_float_message(1000, b"GA_PHASE", 6.0)):
        [parsed] = new_encoder(1, 1).parse_buffer(msg.pack(companion))
        rig.ap.handle(parsed, 0)
    assert rig.ap.track_start_s == 1.0
    rig.run(1.0)  # world time 1 s: the cylinder has come from 6 m east to 5 m east
    scans = rig.wire.take("OBSTACLE_DISTANCE")
    last = scans[-1]
    assert last.time_usec == 2_000_000
    assert last.distances[0] == 450
    assert scans[0].distances[0] == 501  # at world time 0.1 s it was 5.4 m away


def test_ardupilot_needs_a_takeoff_px4_offboard_lifts_off_on_a_climb_setpoint() -> None:
    ardupilot = Rig()
    assert ardupilot.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4) == 0
    assert ardupilot.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    ardupilot.run(2.0, (0.0, 0.0, -1.0, 0.0))  # climb 1 m/s: ignored on the ground
    assert ardupilot.vehicle.on_ground
    assert ardupilot.ap.phase is Phase.ON_GROUND

    px4 = Rig("px4")
    px4.run(1.2, (0.0, 0.0, -1.0, 0.0))  # the stream first
    assert px4.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == 0
    assert px4.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    px4.run(3.0, (0.0, 0.0, -1.0, 0.0))
    assert px4.ap.phase is Phase.IN_AIR
    assert px4.vehicle.state.vz_mps == pytest.approx(1.0, abs=0.1)
    assert px4.vehicle.state.z_m > 1.5


def test_armed_on_the_ground_without_a_takeoff_disarms_after_the_delay() -> None:
    for autopilot, param in (("ardupilot", "DISARM_DELAY"), ("px4", "COM_DISARM_PRFLT")):
        rig = Rig(autopilot)
        if autopilot == "ardupilot":
            assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4) == 0
        assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        rig.run(9.5)
        assert rig.ap.armed
        rig.run(1.0)
        assert not rig.ap.armed, autopilot  # 10 s, both defaults
        rig.params.set(param, 0.0)  # 0: never
        assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        rig.run(12.0)
        assert rig.ap.armed, autopilot


def test_disarmed_offboard_without_a_stream_falls_back_to_hold() -> None:
    rig = Rig("px4")
    rig.run(1.2, (0.0, 0.0, 0.0, 0.0))
    assert rig.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == 0
    rig.wire.take("HEARTBEAT")
    rig.run(1.5)  # the stream stops: COM_OF_LOSS_T later, AUTO.LOITER even on the ground
    assert rig.ap.mode is FlightMode.HOLD
    assert rig.wire.take("HEARTBEAT")[-1].custom_mode == (4 << 16) | (3 << 24)


@pytest.mark.parametrize(("autopilot", "disarm_after_s"), [("ardupilot", 1.0), ("px4", 2.0)])
def test_landing_disarms_after_the_autopilots_delay_and_the_log_tells(
    autopilot: str, disarm_after_s: float, caplog: pytest.LogCaptureFixture,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Touch-down to disarm as the real ones do it (ArduCopter: LAND_DETECTOR_TRIGGER_SEC, then
    ModeLand disarms; PX4: COM_DISARM_LAND 2 s), and each state change is a log line."""
    # (an in-process CLI run before this test may have installed the project's handler, which
    # stops propagation at "geoavoid": let the records reach caplog all the same)
    monkeypatch.setattr(logging.getLogger("geoavoid"), "propagate", True)
    caplog.set_level(logging.INFO, logger="geoavoid.sitl")
    rig = Rig(autopilot)
    if autopilot == "ardupilot":
        rig.take_off(3.0)
    else:
        assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert rig.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == 0
        rig.run(5.0)
    assert rig.command(mavlink.MAV_CMD_NAV_LAND) == 0
    touchdown_s = None
    for _ in range(4000):  # 20 s at 5 ms
        rig.run(0.005)
        if touchdown_s is None and rig.vehicle.on_ground:
            touchdown_s = rig.ap.t_s
        if not rig.ap.armed:
            break
    assert touchdown_s is not None
    assert not rig.ap.armed
    assert rig.ap.t_s - touchdown_s == pytest.approx(disarm_after_s, abs=0.05)
    lines = [(r.levelno, r.getMessage()) for r in caplog.records if r.name == "geoavoid.sitl"]
    assert (logging.INFO, "Armed") in lines
    assert (logging.INFO, "mode LAND") in lines
    assert lines[-1] == (logging.INFO, "Disarmed")
