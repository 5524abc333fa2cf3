"""The SITL as a real subprocess over real UDP on 127.0.0.1, driven the way a ground tool does.

Every test starts ``geoavoid sitl`` with ``--out udpout:127.0.0.1:<free port>`` and talks to it
with pymavlink on ``udpin`` at that port. Time in the assertions is the SITL's simulated clock
(``time_boot_ms`` of LOCAL_POSITION_NED), so a loaded machine slows the tests, never fails them.
"""

from __future__ import annotations

import itertools
import signal
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.modes import ARDUPILOT_MODES, PX4_MODES, FlightMode
from sitl.autopilot.truth import read_truth
from tests.tools.ground_client import Msg, running_sitl, takeoff


def steps_of(stamps: list[int]) -> int:
    """The period of a stream from its stamps, tolerant of a datagram dropped under load: every
    gap is a whole number of periods and the smallest gap is one."""
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert all(g % min(gaps) == 0 for g in gaps), gaps
    return min(gaps)


def custom_mode(autopilot: str, mode: FlightMode) -> int:
    return (PX4_MODES if autopilot == "px4" else ARDUPILOT_MODES).custom_mode(mode)


@pytest.mark.parametrize(("autopilot", "autopilot_id", "initial"), [
    ("ardupilot", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0),  # STABILIZE
    ("px4", mavlink.MAV_AUTOPILOT_PX4, (4 << 16) | (3 << 24)),  # AUTO.LOITER
])
def test_heartbeat_fields_per_personality(autopilot: str, autopilot_id: int,
                                          initial: int) -> None:
    with running_sitl("--autopilot", autopilot) as (client, _):
        hb = client.wait("HEARTBEAT")
        assert hb.get_srcSystem() == 1
        assert hb.get_srcComponent() == 1
        assert hb.type == mavlink.MAV_TYPE_QUADROTOR
        assert hb.autopilot == autopilot_id
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == initial
        assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2
        # the rest of the stream, from component 1, stamped on the simulated clock
        stamps = [client.wait("LOCAL_POSITION_NED").time_boot_ms for _ in range(6)]
        assert steps_of(stamps) == 20  # 50 Hz of simulated time
        for kind in ("ATTITUDE", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "SYS_STATUS",
                     "EXTENDED_SYS_STATE", "HOME_POSITION", "GPS_GLOBAL_ORIGIN"):
            msg = client.wait(kind)
            assert msg.get_srcComponent() == 1, kind
        origin = client.last["GPS_GLOBAL_ORIGIN"]
        assert origin.latitude == round(47.397742e7)
        assert origin.longitude == round(8.545594e7)
        assert client.last["EXTENDED_SYS_STATE"].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        status = client.last["SYS_STATUS"]
        assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS
        assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_PROXIMITY


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_take_off_fly_north_then_east_then_stop(autopilot: str, tmp_path: Path) -> None:
    """Take off to 5 m, GUIDED / OFFBOARD, 1 m/s north then east, then the stream stops."""
    with running_sitl("--autopilot", autopilot, "--truth", str(tmp_path / "t.csv")) as (
        client, _,
    ):
        at_alt = takeoff(client, autopilot)
        assert at_alt.z == pytest.approx(-5.0, abs=0.3)
        assert client.last["EXTENDED_SYS_STATE"].landed_state in (
            mavlink.MAV_LANDED_STATE_TAKEOFF, mavlink.MAV_LANDED_STATE_IN_AIR)
        north = (1.0, 0.0, 0.0, 0.0)
        t0 = at_alt.time_boot_ms
        if autopilot == "px4":
            # OFFBOARD needs the stream first: refused without it, accepted after >= 1 s of it
            assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == (
                mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
            client.fly(lambda m: m.time_boot_ms >= t0 + 1000, north)
            assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == 0
            # the extra HEARTBEAT went out at once, before the ACK
            assert client.last["HEARTBEAT"].custom_mode == custom_mode("px4", FlightMode.GUIDED)
        first = client.fly(lambda _m: True)
        # 1 s to reach the speed (the velocity step settles in ~0.7 s), then 3 s at it
        start = client.fly(lambda m: m.time_boot_ms >= first.time_boot_ms + 1000, north)
        end = client.fly(lambda m: m.time_boot_ms >= start.time_boot_ms + 3000, north)
        assert end.vx == pytest.approx(1.0, abs=0.05)
        assert abs(end.vy) < 0.05
        assert end.x - start.x == pytest.approx(3.0, abs=0.15)
        assert abs(end.y - start.y) < 0.1
        assert end.z == pytest.approx(-5.0, abs=0.15)

        east = (0.0, 1.0, 0.0, 0.0)
        start = client.fly(lambda m: m.time_boot_ms >= end.time_boot_ms + 1000, east)
        end = client.fly(lambda m: m.time_boot_ms >= start.time_boot_ms + 3000, east)
        assert end.vy == pytest.approx(1.0, abs=0.05)
        assert abs(end.vx) < 0.05
        assert end.y - start.y == pytest.approx(3.0, abs=0.15)
        assert abs(end.x - start.x) < 0.15
        assert end.z == pytest.approx(-5.0, abs=0.15)
        last_sp_ms = end.time_boot_ms

        # the stream stops
        if autopilot == "ardupilot":
            # GUID_TIMEOUT 3 s: still flying east at 2.8 s, stopped (and still GUIDED) by 5 s
            still = client.fly(lambda m: m.time_boot_ms >= last_sp_ms + 2800)
            assert still.vy == pytest.approx(1.0, abs=0.1)
            stopped = client.fly(lambda m: m.time_boot_ms >= last_sp_ms + 5000)
            assert abs(stopped.vy) < 0.1
            assert abs(stopped.vx) < 0.1
            hb = client.wait("HEARTBEAT")
            assert hb.custom_mode == custom_mode("ardupilot", FlightMode.GUIDED)
        else:
            # COM_OF_LOSS_T 1 s: OFFBOARD until 1 s after the last setpoint, then AUTO.LOITER
            mode_at: dict[str, int] = {}

            def watch(m: Msg) -> bool:
                hb = client.last.get("HEARTBEAT")
                if hb is not None and hb.custom_mode == custom_mode("px4", FlightMode.HOLD):
                    mode_at.setdefault("hold", m.time_boot_ms)
                return m.time_boot_ms >= last_sp_ms + 3000

            client.fly(watch)
            assert "hold" in mode_at
            # seen from here, the last setpoint's arrival lags by the machine's load; the
            # truth file below has the exact figure
            assert 1000 <= mode_at["hold"] - last_sp_ms <= 1500
            hold = client.fly(lambda m: m.time_boot_ms >= last_sp_ms + 5000)
            assert abs(hold.vx) < 0.1
            assert abs(hold.vy) < 0.1
            assert any("Offboard lost" in t for t in client.texts())
    if autopilot == "px4":
        truth = read_truth(tmp_path / "t.csv")
        t, sp_ms, mode = truth.columns["t_s"], truth.columns["sp_time_ms"], truth.text["mode"]
        t_received = t[int(np.argmax(sp_ms == sp_ms.max()))]  # the last setpoint's arrival
        hold_rows = [i for i, m in enumerate(mode) if m == "AUTO.LOITER" and t[i] > t_received]
        assert t[hold_rows[0]] - t_received == pytest.approx(1.0, abs=0.006)  # COM_OF_LOSS_T


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_unsupported_setpoints_are_refused_not_guessed(autopilot: str) -> None:
    with running_sitl("--autopilot", autopilot) as (client, _):
        at_alt = takeoff(client, autopilot, alt_m=3.0)
        acceleration_mask = 0x0C3F  # acceleration only: neither autopilot flies it here
        t0 = at_alt.time_boot_ms
        if autopilot == "px4":
            client.fly(lambda m: m.time_boot_ms >= t0 + 1000, (0.0, 0.0, 0.0, 0.0))
            assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == 0
            t0 = client.now_ms()
        # an acceleration target, and a velocity in a frame neither takes (BODY_FRD): ignored
        client.fly(lambda m: m.time_boot_ms >= t0 + 700, (1.0, 0.0, 0.0, 0.0),
                   mask=acceleration_mask)
        end = client.fly(lambda m: m.time_boot_ms >= t0 + 1400, (1.0, 0.0, 0.0, 0.0),
                         frame=mavlink.MAV_FRAME_BODY_FRD)
        assert abs(end.vx) < 0.1
        assert abs(end.x - at_alt.x) < 0.2
        texts = client.texts()
        assert texts.count("Setpoint refused: acceleration only (not emulated)") == 1
        assert texts.count(f"Setpoint refused: coordinate_frame {mavlink.MAV_FRAME_BODY_FRD}") == 1


def test_body_frame_velocity_is_rotated_by_the_heading(tmp_path: Path) -> None:
    world = tmp_path / "w.yaml"
    world.write_text(
        "home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}\n"
        "start: {x: 0.0, y: 0.0, yaw_deg: 0.0}\n"  # facing east
    )
    with running_sitl("--world", str(world)) as (client, _):
        at_alt = takeoff(client, "ardupilot", alt_m=3.0)
        t0 = at_alt.time_boot_ms
        end = client.fly(lambda m: m.time_boot_ms >= t0 + 3000, (1.0, 0.0, 0.0, 0.0),
                         frame=mavlink.MAV_FRAME_BODY_NED)
        # forward is east: NED y grows, x does not
        assert end.vy == pytest.approx(1.0, abs=0.05)
        assert abs(end.vx) < 0.05
        assert end.y - at_alt.y > 2.0


def test_every_command_is_acknowledged() -> None:
    with running_sitl("--autopilot", "ardupilot") as (client, _):
        assert client.command(31999) == mavlink.MAV_RESULT_UNSUPPORTED
        client.conn.mav.command_int_send(1, 1, 0, 31998, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = client.wait("COMMAND_ACK", lambda m: m.command == 31998)
        assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
        assert ack.target_system == 255
        assert ack.target_component == 190

        # AUTOPILOT_VERSION both ways
        version_id = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        assert client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, version_id) == 0
        version = client.wait("AUTOPILOT_VERSION", timeout_s=2.0)
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        assert client.command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == 0
        client.wait("AUTOPILOT_VERSION", timeout_s=2.0)
        # an id it cannot send: FAILED, as the real ArduCopter 4.6.2 answers (test_clients_real)
        assert client.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 9999) == mavlink.MAV_RESULT_FAILED

        # SET_MESSAGE_INTERVAL: LOCAL_POSITION_NED at 10 Hz, then back to the default
        lpn_id = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
        assert client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn_id, 100_000) == 0
        stamps = [client.wait("LOCAL_POSITION_NED").time_boot_ms for _ in range(6)]
        assert steps_of(stamps) == 100
        assert client.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, lpn_id) == 0
        assert client.wait("MESSAGE_INTERVAL").interval_us == 100_000
        assert client.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, lpn_id, 0) == 0
        stamps = [client.wait("LOCAL_POSITION_NED").time_boot_ms for _ in range(6)]
        assert steps_of(stamps[2:]) == 20

        # arming refused honestly in LAND; accepted in GUIDED; retransmission is idempotent
        assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 9) == 0
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_DENIED
        assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6) == 0  # RTL: home is set
        assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4) == 0
        client.seen.clear()
        assert client.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, confirmation=1) == 0
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, confirmation=1) == 0
        assert client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 4.0) == 0
        client.fly(lambda m: m.z < -2.0)  # climbing
        # the take-off resent (as tools do when an ACK is lost): same answer, no second take-off
        assert client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 4.0,
                              confirmation=1) == 0
        assert client.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 4.0,
                              confirmation=2) == 0
        assert sum("Takeoff to" in t for t in client.texts()) == 1
        arm_changes = [m for m in client.seen if m.get_type() == "HEARTBEAT"
                       and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED]
        assert arm_changes, "an extra HEARTBEAT goes out at once on arming"
        # disarm in flight refused; LAND lands and disarms on the ground
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == (
            mavlink.MAV_RESULT_DENIED)
        assert client.command(mavlink.MAV_CMD_NAV_LAND) == 0
        landed = client.wait("HEARTBEAT",
                             lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                             timeout_s=20.0)
        assert landed.custom_mode == 9
        assert client.wait("LOCAL_POSITION_NED").z == pytest.approx(0.0, abs=0.02)


def test_timesync_vfr_hud_and_a_clean_sigint(tmp_path: Path) -> None:
    truth_path = tmp_path / "t.csv"
    with running_sitl("--truth", str(truth_path)) as (client, proc):
        client.conn.mav.timesync_send(0, 123_456_789)
        sync = client.wait("TIMESYNC", lambda m: m.ts1 == 123_456_789)
        lpn = client.wait("LOCAL_POSITION_NED")
        # tc1 is the simulated clock in ns: within a second of the latest LOCAL_POSITION_NED
        assert abs(sync.tc1 / 1e6 - lpn.time_boot_ms) < 1000
        hud = client.wait("VFR_HUD")
        assert hud.alt == pytest.approx(488.0)
        assert hud.heading == 90  # spawned facing east
        assert hud.throttle == 0  # disarmed
        proc.proc.send_signal(signal.SIGINT)
        assert proc.proc.wait(timeout=10) == 0
    truth = read_truth(truth_path)
    assert len(truth) > 10
    assert truth.columns["t_s"][-1] * 1000 >= lpn.time_boot_ms
    assert truth_path.read_text().endswith("\n")  # flushed to the last row on exit
