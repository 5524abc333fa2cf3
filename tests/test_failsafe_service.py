"""The service's failsafes, each over real UDP against ``geoavoid sitl --lockstep``.

How each fault is made with the real SITL:

- stale position / attitude / obstacle data: a ground tool stops the SITL's stream with
  MAV_CMD_SET_MESSAGE_INTERVAL (interval -1) while the service flies;
- blind sectors: a world whose sensor drops every sector (dropout 1.0: all unknown);
- NaN / out-of-range inputs: a stranger socket injects LOCAL_POSITION_NED with NaN and absurd
  values, claiming the autopilot's ids, straight into the service's port;
- heartbeat loss: SIGSTOP the SITL for longer than the heartbeat timeout, then SIGCONT;
- pilot takeover: a ground tool changes the autopilot's mode;
- SIGTERM to the service while flying; ``geoavoid mission abort`` from a second ground port.

The SITL's truth file records the newest setpoint the autopilot received (``sp_time_ms``,
``sp_vx_mps`` ...), which shows what the service sent after each fault.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.tools.configs import MISSION1, WORLD1
from tests.tools.processes import geoavoid
from tests.tools.rig import (
    HOLD_TIMEOUT_S,
    STALL_TOLERANT,
    FlightTruth,
    Rig,
    fly_until_tracking,
    is_hold,
    wait_hold,
)


def stop_time(rig: Rig) -> float:
    for t_s, event in rig.stats["events"]:
        if event == "STOPPED":
            return float(t_s)
    raise AssertionError(f"never STOPPED: {rig.stats['events']}")


def assert_zero_then_hold(flight: FlightTruth, t_s: float) -> None:
    """After the stop at autopilot time ``t_s``: the newest setpoint the autopilot holds turns
    to zero horizontal velocity no later than it leaves offboard, and stays zero."""
    after = flight.after(t_s)
    sp = np.hypot(flight.column("sp_vx_mps")[after], flight.column("sp_vy_mps")[after])
    modes = np.array(flight.truth.text["mode"])[after]
    zero = np.flatnonzero(sp == 0.0)
    assert zero.size > 0, "no zero-velocity setpoint after the stop"
    first_zero = int(zero[0])
    assert (sp[first_zero:] == 0.0).all()
    left_offboard = np.flatnonzero(modes != "OFFBOARD")
    assert left_offboard.size > 0
    assert first_zero <= int(left_offboard[0])


@pytest.mark.parametrize(
    ("message_id", "reason"),
    [
        (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, "position stale"),
        (mavlink.MAVLINK_MSG_ID_ATTITUDE, "attitude stale"),
        (mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE, "obstacle data stale"),
    ],
    ids=["position", "attitude", "obstacles"],
)
def test_stale_stream_gives_zero_velocity_then_hold(
    rig_factory,
    message_id: int,
    reason: str,
) -> None:
    rig = rig_factory("px4", WORLD1)
    fly_until_tracking(rig)
    stopped_wall = time.monotonic()
    ack = rig.autopilot_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (message_id, -1.0))
    assert ack.accepted
    text = rig.wait_text(r"geoavoid: STOPPED", 10.0)
    assert reason in text
    wait_hold(rig)
    elapsed = time.monotonic() - stopped_wall
    settle = time.monotonic() + 1.0  # the autopilot's hold brakes the vehicle to rest
    while time.monotonic() < settle:
        rig.pump(0.05)
    rig.stop_service()
    flight = rig.close()
    t_stop = stop_time(rig)
    assert t_stop > flight.t_track_s
    # Zero velocity first, then the hold.
    assert_zero_then_hold(flight, t_stop)
    # And the vehicle came to rest.
    speed = math.hypot(flight.column("vx_mps")[-1], flight.column("vy_mps")[-1])
    assert speed < 0.2
    assert elapsed < HOLD_TIMEOUT_S
    assert rig.stats["phase"] == "STOPPED"


def test_blind_sectors_ahead_stop_the_vehicle(rig_factory, tmp_path: Path) -> None:
    world = yaml.safe_load(WORLD1.read_text())
    world["sensor"]["dropout"] = 1.0  # every sector unknown: unknown is not free
    blind_world = tmp_path / "blind.yaml"
    blind_world.write_text(yaml.safe_dump(world))
    rig = rig_factory("ardupilot", blind_world)
    rig.start_up()
    rig.upload(MISSION1)
    rig.start()
    text = rig.wait_text(r"geoavoid: STOPPED", 60.0)
    assert "blind sector ahead" in text
    wait_hold(rig)
    rig.stop_service()
    flight = rig.close()
    # Stopped at S: it never flew into the unknown.
    after = flight.after(flight.t_track_s)
    travelled = np.hypot(flight.column("x_m")[after], flight.column("y_m")[after])
    assert float(travelled.max()) < 0.3


def test_nan_and_out_of_range_inputs_are_ignored_and_counted(rig_factory) -> None:
    rig = rig_factory("px4", WORLD1)
    fly_until_tracking(rig)
    # A stranger sends poisoned messages straight to the service's port: obstacle scans as a
    # companion sensor of the vehicle (system 1, component 158: the dispatcher takes sensor
    # messages from any component) and positions claiming the autopilot's own ids (dropped as
    # a forgery by the link, or as invalid by the dispatcher: either way counted, never used).
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sensor = mavlink.MAVLink(None, srcSystem=1, srcComponent=158)
    forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    nan = math.nan
    distances = [300] * 72

    def scan(**fields: float) -> mavlink.MAVLink_message:
        base = {"min_distance": 20, "max_distance": 500, "increment_f": 5.0, "angle_offset": 0.0}
        base.update(fields)
        return mavlink.MAVLink_obstacle_distance_message(
            4_000_000,
            0,
            distances,
            5,
            int(base["min_distance"]),
            int(base["max_distance"]),
            base["increment_f"],
            base["angle_offset"],
            mavlink.MAV_FRAME_BODY_FRD,
        )

    bad = [
        (sensor, scan(angle_offset=nan)),
        (sensor, scan(min_distance=500, max_distance=20)),
        (forger, mavlink.MAVLink_local_position_ned_message(4_000_000, nan, 0, -5, 0, 0, 0)),
        (forger, mavlink.MAVLink_local_position_ned_message(4_000_000, 1e9, 0, -5, 0, 0, 0)),
    ]
    try:
        for _ in range(10):
            for encoder, msg in bad:
                stranger.sendto(msg.pack(encoder), ("127.0.0.1", rig.service_port))
            rig.pump(0.02)
    finally:
        stranger.close()
    # It flies on regardless: the avoidance of O1 (about 2.4 s into tracking) comes and goes.
    rig.wait_text(r"guidance AVOID", 60.0)
    rig.wait_text(r"guidance TRACK", 60.0)
    stats = rig.stop_service()
    flight = rig.close()
    assert stats["reason"] == "shutdown"  # only the test's SIGTERM stopped it
    counts = stats["invalid_counts"]
    assert counts["OBSTACLE_DISTANCE: angle_offset not finite"] == 10
    assert counts["OBSTACLE_DISTANCE: max_distance <= min_distance"] == 10
    forged = (
        counts.get("LOCAL_POSITION_NED: x not finite", 0)
        + counts.get("LOCAL_POSITION_NED: x out of range", 0)
        + stats["link_spoofed"]
    )
    assert forged == 20
    # No NaN setpoint ever reached the autopilot, and the real track never jumped.
    after = flight.after(flight.t_track_s + 0.05)
    for name in ("sp_vx_mps", "sp_vy_mps", "sp_vz_mps", "sp_omega_rad_s"):
        assert np.isfinite(flight.column(name)[after]).all(), name
    d1 = np.hypot(flight.column("x_m")[after] - 6.5, flight.column("y_m")[after] - 4.0)
    assert float(d1.min()) >= 1.55


def test_heartbeat_loss_stops_setpoints_and_reconnects(rig_factory) -> None:
    # GA_RESUME_T 0: never resume (the resume after a blip is tests/test_link_faults.py's).
    rig = rig_factory("px4", WORLD1, config={"guidance": {"resume_s": 0.0}})
    fly_until_tracking(rig)
    sitl_pid = rig.sitl.proc.pid
    os.kill(sitl_pid, signal.SIGSTOP)
    try:
        time.sleep(4.0)  # > heartbeat_timeout_s 2.5: the service must see the link as lost
    finally:
        os.kill(sitl_pid, signal.SIGCONT)
    rig.wait_text(r"autopilot link lost", 15.0)
    rig.wait_text(r"autopilot link up", 15.0)  # the second "link up": reconnected
    # The autopilot's own offboard-loss failsafe puts it in hold; the service never resumes.
    wait_hold(rig)
    time.sleep(0.5)
    stats = rig.stop_service()
    flight = rig.close()
    events = [e for _, e in stats["events"]]
    assert "link lost" in events
    assert events.count("link up") == 2
    assert stats["setpoints_link_down"] == 0
    assert stats["phase"] == "STOPPED"
    # No guidance after the freeze: the link is live again on the first message back (any
    # type), and while the autopilot still shows offboard the stopped service streams zero
    # velocity until its hold shows; every setpoint stamped after the freeze is that.
    lost = next(t for t, e in stats["events"] if e == "link lost")
    sp_ms = flight.column("sp_time_ms")
    after = sp_ms > lost * 1000.0
    for name in ("sp_vx_mps", "sp_vy_mps", "sp_omega_rad_s"):
        assert np.abs(flight.column(name)[after]).max(initial=0.0) < 1e-6, name


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_pilot_takeover_stands_the_service_down(rig_factory, autopilot: str) -> None:
    rig = rig_factory(autopilot, WORLD1)
    fly_until_tracking(rig)
    # The pilot flips the mode switch to position hold (PX4 AUTO.LOITER, ArduPilot LOITER).
    params = (1.0, 4.0, 3.0) if autopilot == "px4" else (1.0, 5.0)
    assert rig.autopilot_command(mavlink.MAV_CMD_DO_SET_MODE, params).accepted
    text = rig.wait_text(r"geoavoid: STOOD_DOWN", 10.0)
    assert "pilot took over" in text
    time.sleep(1.0)  # the service must stay silent while the pilot flies
    heartbeat = rig.mode_heartbeat()
    stats = rig.stop_service()
    flight = rig.close()
    mode = int(heartbeat.custom_mode)
    assert is_hold(autopilot, heartbeat), mode
    stood = next(t for t, e in stats["events"] if e == "STOOD_DOWN")
    # The last setpoint the autopilot received is stamped at or before the stand-down.
    assert float(np.nanmax(flight.column("sp_time_ms"))) <= stood * 1000.0
    assert stats["phase"] == "STOOD_DOWN"


def test_sigterm_holds_then_exits_within_two_seconds(rig_factory) -> None:
    rig = rig_factory("ardupilot", WORLD1)
    fly_until_tracking(rig)
    began = time.monotonic()
    rig.service.proc.send_signal(signal.SIGTERM)
    rc = rig.service.proc.wait(timeout=10.0)
    took = time.monotonic() - began
    assert rc == 0
    assert took < 2.0 + 0.5  # the 2 s of the contract, plus interpreter exit on a busy box
    wait_hold(rig)
    rig.stop_service()
    rig.close()
    assert rig.stats["reason"] == "shutdown"
    assert rig.stats["phase"] == "STOPPED"


def test_mission_abort_from_the_cli_holds(rig_factory) -> None:
    rig = rig_factory("px4", WORLD1, extra_ground=True)
    fly_until_tracking(rig)
    cli = geoavoid("mission", "abort", "--connect", f"udpin:127.0.0.1:{rig.cli_port}")
    cli.wait_for(r"abort accepted", 30.0)
    rc = cli.proc.wait(timeout=10.0)
    cli.stop()
    assert rc == 0, "\n".join(cli.lines)
    text = rig.wait_text(r"geoavoid: STOPPED", 10.0)
    assert "aborted" in text
    wait_hold(rig)
    rig.stop_service()
    flight = rig.close()
    assert_zero_then_hold(flight, stop_time(rig))


def test_slow_positions_guidance_still_runs_at_its_rate(rig_factory) -> None:
    """LOCAL_POSITION_NED at 10 Hz: between positions, guidance runs on the newest one
    dead-reckoned to the autopilot's clock (ATTITUDE still at 50 Hz), at 50 Hz."""
    # Between two positions the SITL free-runs (it waits only at a position): a machine that
    # held the service past the shipped 0.5 s wall-clock limit between positions made it stop
    # (position stale), which is the failsafe tests' subject, not this one's.
    rig = rig_factory("px4", WORLD1, **STALL_TOLERANT)
    fly_until_tracking(rig)
    slow = rig.autopilot_command(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e5)
    )
    assert slow.accepted
    rig.wait_text(r"guidance AVOID", 60.0)
    rig.wait_text(r"guidance TRACK", 60.0)  # O1 passed
    stats = rig.stop_service()
    flight = rig.close()
    span_s = stats["last_guidance_t_s"] - flight.t_track_s
    assert span_s > 2.0
    assert stats["guidance_steps"] / span_s > 40.0
    assert stats["timer_setpoints"] > 20  # the dead-reckoned ticks
    assert stats["phase"] == "STOPPED"  # by the test's SIGTERM, not by a failsafe
    assert stats["reason"] == "shutdown"
    after = flight.after(flight.t_track_s)
    d1 = np.hypot(flight.column("x_m")[after] - 6.5, flight.column("y_m")[after] - 4.0)
    assert float(d1.min()) >= 1.55
