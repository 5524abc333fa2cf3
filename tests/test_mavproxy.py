"""MAVProxy, the outside ground tool, against the real ``geoavoid sitl`` over UDP on 127.0.0.1.

MAVProxy runs as a subprocess with its commands written to its stdin (``--cmd`` would run before
the link is up), no GUI modules, its state and logs in a temporary directory. A pymavlink ground
tool on a second SITL endpoint checks what the vehicle itself reports.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.tools.ground import UdpGround
from tests.tools.net import free_udp_port
from tests.tools.processes import Process, geoavoid

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
MODULES = "link,param,wp,mode,arm,cmdlong,ftp"  # no console, map or other GUI module
STEP_TIMEOUT_S = 20.0
GUIDED = 4  # ArduCopter custom_mode
AUTO = 3

# QGC WPL 110: seq, current, frame, command, p1..p4, lat, lon, alt, autocontinue (tab-separated).
WAYPOINTS = [
    (0, 1, 0, 16, 0, 0, 0, 0, 47.397742, 8.545594, 488.0, 1),  # home (ArduPilot seq 0)
    # DO_CHANGE_SPEED 2 m/s, in MAV_FRAME_MISSION (PX4 refuses it in a global frame)
    (1, 0, 2, 178, 1, 2.0, -1, 0, 0.0, 0.0, 0.0, 1),
    (2, 0, 3, 16, 0, 0, 1.5, 0, 47.3978773, 8.5457672, 5.0, 1),
    (3, 0, 3, 16, 0, 0, 0, 0, 47.3979774, 8.5458300, 5.0, 1),
]


def write_wpl(path: Path) -> None:
    lines = ["QGC WPL 110"]
    lines += ["\t".join(str(v) for v in row) for row in WAYPOINTS]
    path.write_text("\n".join(lines) + "\n")


def mavproxy(port: int, workdir: Path) -> Process:
    env = dict(os.environ)
    env["HOME"] = str(workdir)  # no ~/.mavinit.scr or other user state, nothing left behind
    return Process(
        [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}",
         f"--state-basedir={workdir}", f"--default-modules={MODULES}", "--mav20"],
        cwd=workdir, env=env, stdin=True,
    )  # fmt: skip


def heartbeat(tool: UdpGround, predicate, timeout_s: float = STEP_TIMEOUT_S):
    return tool.wait(
        lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and predicate(m),
        timeout_s,
    )


def download(tool: UdpGround) -> list:
    tool.send(mavlink.MAVLink_mission_request_list_message(1, 1, 0))
    count = tool.wait("MISSION_COUNT", STEP_TIMEOUT_S).count
    items = []
    for seq in range(count):
        tool.send(mavlink.MAVLink_mission_request_int_message(1, 1, seq, 0))
        items.append(tool.wait(lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s,
                               STEP_TIMEOUT_S))  # fmt: skip
    tool.send(mavlink.MAVLink_mission_ack_message(1, 1, mavlink.MAV_MISSION_ACCEPTED, 0))
    return items


def test_mavproxy_params_arm_mode_takeoff_and_wp_load(tmp_path: Path) -> None:
    t_start = time.monotonic()
    wpl = tmp_path / "mission.waypoints"
    write_wpl(wpl)
    mavproxy_port = free_udp_port()
    client = UdpGround(250, 190)
    gcs = mavproxy(mavproxy_port, tmp_path)
    sitl = geoavoid(
        "sitl", "--autopilot", "ardupilot", "--speedup", "2",
        "--out", f"udpout:127.0.0.1:{mavproxy_port}", "--out", client.out_url,
    )  # fmt: skip
    try:
        # Connect, then the parameter list: MAVProxy tries MAVFTP first; the NAK sends it to
        # the parameter protocol at once.
        gcs.wait_for(r"Detected vehicle 1:1", 30.0)
        received = gcs.wait_for(r"Received (\d+) parameters", STEP_TIMEOUT_S)
        n_params = int(received.group(1))
        client.wait("HEARTBEAT", STEP_TIMEOUT_S)
        client.send(mavlink.MAVLink_param_request_list_message(1, 1))
        # The whole list, however long a loaded machine takes to send it (collect, not wait:
        # one datagram of the SITL carries several PARAM_VALUEs).
        values: list = []
        deadline = time.monotonic() + STEP_TIMEOUT_S
        while len({v.param_index for v in values}) < n_params and time.monotonic() < deadline:
            values += client.collect("PARAM_VALUE", 0.5)
        assert values, "no PARAM_VALUE"
        assert n_params == values[0].param_count
        assert sorted({v.param_index for v in values}) == list(range(n_params))
        gcs.write("param fetch")
        again = gcs.wait_for(r"Received (\d+) parameters", STEP_TIMEOUT_S)
        assert int(again.group(1)) == n_params
        gcs.write("param show GUID_TIMEOUT")
        gcs.wait_for(r"GUID_TIMEOUT\s+3(\.0+)?\b", STEP_TIMEOUT_S)

        gcs.write("mode guided")
        gcs.wait_for(r"DO_SET_MODE: ACCEPTED", STEP_TIMEOUT_S)
        heartbeat(client, lambda m: m.custom_mode == GUIDED)

        gcs.write("arm throttle")
        gcs.wait_for(r"COMPONENT_ARM_DISARM: ACCEPTED", STEP_TIMEOUT_S)
        heartbeat(client, lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

        gcs.write("takeoff 5")
        gcs.wait_for(r"NAV_TAKEOFF: ACCEPTED", STEP_TIMEOUT_S)
        high = client.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -4.5,
                           STEP_TIMEOUT_S)  # fmt: skip
        assert high.z > -5.5  # climbed to about 5 m, not beyond

        gcs.write(f"wp load {wpl}")
        gcs.wait_for(r"Loaded 4 waypoints? from", STEP_TIMEOUT_S)
        gcs.wait_for(r"MISSION_ACK: TYPE_MISSION: ACCEPTED|Sent all 4 waypoints", STEP_TIMEOUT_S)
        items = download(client)
        assert len(items) == 4
        for item, row in zip(items[1:], WAYPOINTS[1:], strict=True):
            # ArduCopter reads a command without a location back in frame 0 (MAV_FRAME_GLOBAL)
            frame = 0 if row[3] == mavlink.MAV_CMD_DO_CHANGE_SPEED else row[2]
            assert (item.seq, item.frame, item.command) == (row[0], frame, row[3])
            assert (item.param1, item.param2, item.param3) == (row[4], row[5], row[6])
            if row[3] == mavlink.MAV_CMD_NAV_WAYPOINT:
                assert abs(item.x - round(row[8] * 1e7)) <= 1
                assert abs(item.y - round(row[9] * 1e7)) <= 1
            assert item.z == row[10]

        # AUTO flies the uploaded mission to its end: 2 m/s (DO_CHANGE_SPEED), a 1.5 s hold at
        # seq 2, then seq 3, where ArduPilot holds, still in AUTO.
        client.received.clear()
        gcs.write("mode auto")
        heartbeat(client, lambda m: m.custom_mode == AUTO)
        reached = client.wait(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 3,
                              3 * STEP_TIMEOUT_S)  # fmt: skip
        seqs = [m.seq for m in client.received if m.get_type() == "MISSION_ITEM_REACHED"]
        assert seqs == [2, 3]  # NAV items only, in order
        assert reached.seq == 3
        at_end = client.wait("LOCAL_POSITION_NED", STEP_TIMEOUT_S)
        assert math.hypot(at_end.x - 26.2, at_end.y - 17.8) < 2.5  # WPNAV_RADIUS 2 m
        assert at_end.z == pytest.approx(-5.0, abs=0.5)
        speeds = [math.hypot(m.vx, m.vy) for m in client.received
                  if m.get_type() == "LOCAL_POSITION_NED"]
        assert max(speeds) == pytest.approx(2.0, abs=0.3)  # DO_CHANGE_SPEED, not WPNAV_SPEED
        output = "\n".join(gcs.drain())
        assert not re.search(r"FTP: request timed out", output), output
    finally:
        if gcs.proc.poll() is None:
            with contextlib.suppress(BrokenPipeError):
                gcs.write("exit")
        gcs.stop()
        sitl.stop()
        client.close()
    assert time.monotonic() - t_start < 60.0


def read_wpl(path: Path) -> list[tuple[float, ...]]:
    lines = path.read_text().splitlines()
    assert lines[0].startswith("QGC WPL 110"), lines[:1]
    return [tuple(float(v) for v in line.split("\t")) for line in lines[1:] if line.strip()]


def test_mavproxy_px4_bytewise_params_refused_set_and_wp_round_trip(tmp_path: Path) -> None:
    """PX4 personality: MAVProxy decodes the INT32 MAV_SYS_ID bytewise (its own PX4 code path),
    sees an out-of-range set refused with the old value, and reads its uploaded plan back."""
    sent = tmp_path / "sent.waypoints"
    write_wpl(sent)
    mavproxy_port = free_udp_port()
    client = UdpGround(250, 190)
    gcs = mavproxy(mavproxy_port, tmp_path)
    sitl = geoavoid(
        "sitl", "--autopilot", "px4", "--speedup", "2",
        "--out", f"udpout:127.0.0.1:{mavproxy_port}", "--out", client.out_url,
    )  # fmt: skip
    try:
        gcs.wait_for(r"Detected vehicle 1:1", 30.0)
        n_params = int(gcs.wait_for(r"Received (\d+) parameters", STEP_TIMEOUT_S).group(1))
        client.wait("HEARTBEAT", STEP_TIMEOUT_S)
        client.send(mavlink.MAVLink_param_request_list_message(1, 1))
        assert client.wait("PARAM_VALUE", STEP_TIMEOUT_S).param_count == n_params

        gcs.write("param show MAV_SYS_ID")
        gcs.wait_for(r"^(\S+> )*MAV_SYS_ID\s+1$", STEP_TIMEOUT_S)  # an integer, not 1.4e-45

        gcs.write("param set COM_OF_LOSS_T 2.5")
        changed = client.wait(
            lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OF_LOSS_T",
            STEP_TIMEOUT_S,
        )
        assert changed.param_value == 2.5  # the change is broadcast to the other endpoint too

        gcs.write("param set MAV_SYS_ID 300")
        gcs.wait_for(r"MAV_SYS_ID refused: 300 > max 255", STEP_TIMEOUT_S)

        gcs.write(f"wp load {sent}")
        gcs.wait_for(r"MISSION_ACK: TYPE_MISSION: ACCEPTED", STEP_TIMEOUT_S)
        gcs.write("wp list")
        saved = gcs.wait_for(r"Saved 4 waypoints to (\S+)", STEP_TIMEOUT_S)
        back = read_wpl(Path(saved.group(1)))
        assert len(back) == len(WAYPOINTS)
        for got, row in zip(back, WAYPOINTS, strict=True):
            assert got[:8] == tuple(float(v) for v in row[:8])  # seq, current, frame, cmd, p1-4
            # MAVProxy writes 6 decimals (0.1 m); the exact int32 x/y are checked over MAVLink
            # in the ArduPilot test above.
            assert got[8] == pytest.approx(row[8], abs=1e-6)
            assert got[9] == pytest.approx(row[9], abs=1e-6)
            assert got[10:] == (float(row[10]), float(row[11]))
    finally:
        if gcs.proc.poll() is None:
            with contextlib.suppress(BrokenPipeError):
                gcs.write("exit")
        gcs.stop()
        sitl.stop()
        client.close()


def test_mavproxy_lists_and_sets_the_services_ga_parameters(tmp_path: Path) -> None:
    """MAVProxy, told to target component 191, fetches the service's own parameter list through
    the SITL's routing (``geoavoid serve`` on the onboard endpoint) and sets a GA_* gain: the
    service takes it, says so to every endpoint, and refuses one out of its range."""
    mavproxy_port, service_port = free_udp_port(), free_udp_port()
    client = UdpGround(250, 190)
    gcs = mavproxy(mavproxy_port, tmp_path)
    service = geoavoid("serve", "--config", str(Path("configs/service.yaml").resolve()),
                       "--connect", f"udpin:127.0.0.1:{service_port}")
    sitl = geoavoid(
        "sitl", "--autopilot", "ardupilot",
        "--out", f"udpout:127.0.0.1:{mavproxy_port}", "--out", client.out_url,
        "--out", f"udpout:127.0.0.1:{service_port}",
    )  # fmt: skip
    try:
        gcs.wait_for(r"Detected vehicle 1:1", 30.0)
        gcs.wait_for(r"Received (\d+) parameters", STEP_TIMEOUT_S)  # the autopilot's
        client.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191,
                    30.0)  # fmt: skip
        # The service has no MAVFTP (MAVProxy's FTP try would time out before it falls back
        # to the parameter protocol): fetch with the protocol itself.
        gcs.write("set param_ftp 0")
        gcs.write("set target_component 191")
        gcs.write("param fetch")
        got = gcs.wait_for(r"Received (\d+) parameters", STEP_TIMEOUT_S)
        output = "\n".join(gcs.drain())
        assert "FTP: request timed out" not in output, output
        client.send(mavlink.MAVLink_param_request_list_message(1, 191))
        ours = client.collect(lambda m: m.get_type() == "PARAM_VALUE"
                              and m.get_srcComponent() == 191, 2.0)  # fmt: skip
        names = {m.param_id for m in ours}
        assert ours
        assert len(names) == ours[0].param_count
        assert all(n.startswith("GA_") for n in names)
        assert int(got.group(1)) == len(names)  # MAVProxy got the service's list
        gcs.write("param show GA_K1")
        gcs.wait_for(r"GA_K1\s+0\.80*\d*\s*$", STEP_TIMEOUT_S)
        gcs.write("param set GA_K1 1.1")
        changed = client.wait(lambda m: m.get_type() == "PARAM_VALUE"
                              and m.get_srcComponent() == 191 and m.param_id == "GA_K1",
                              STEP_TIMEOUT_S)  # fmt: skip
        assert changed.param_value == pytest.approx(1.1)
        # MAVProxy shows its cached value, updated when its own copy of that PARAM_VALUE is
        # read: on a busy machine a show right after the set may still print 0.8, so ask again.
        deadline = time.monotonic() + STEP_TIMEOUT_S
        while True:
            gcs.write("param show GA_K1")
            shown = gcs.wait_for(r"GA_K1\s+(\S+)\s*$", STEP_TIMEOUT_S)
            if shown.group(1).startswith("1.1"):
                break
            assert time.monotonic() < deadline, f"MAVProxy still shows GA_K1 {shown.group(1)}"
            time.sleep(0.5)
        client.received.clear()
        gcs.write("param set GA_K1 500")  # outside 0.01..20: refused, the old value stays
        kept = client.wait(lambda m: m.get_type() == "PARAM_VALUE"
                           and m.get_srcComponent() == 191 and m.param_id == "GA_K1",
                           STEP_TIMEOUT_S)  # fmt: skip
        assert kept.param_value == pytest.approx(1.1)
    finally:
        if gcs.proc.poll() is None:
            with contextlib.suppress(BrokenPipeError):
                gcs.write("exit")
        gcs.stop()
        service.stop()
        sitl.stop()
        client.close()
