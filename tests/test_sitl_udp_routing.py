"""Routing between the SITL's endpoints (a ground tool on one, the service on another), the
command line's refusals, and parameters the core registered, over real UDP."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError
from sitl.autopilot.endpoints import parse_out_url
from sitl.autopilot.truth import read_truth
from tests.tools.ground_client import GroundClient, running_sitl
from tests.tools.net import free_udp_ports
from tests.tools.processes import REPO_ROOT, geoavoid


def test_ground_reaches_the_service_and_back_through_the_sitl() -> None:
    ground_port, service_port = free_udp_ports(2)
    ground = GroundClient(ground_port)
    service = GroundClient(service_port, system=1, component=191)
    service.keep.add("COMMAND_LONG")
    ground.keep.add("COMMAND_LONG")
    proc = geoavoid("sitl", "--speedup", "5", "--out", f"udpout:127.0.0.1:{ground_port}",
                    "--out", f"udpout:127.0.0.1:{service_port}")
    try:
        # both endpoints get the telemetry
        assert ground.wait("LOCAL_POSITION_NED", timeout_s=30).get_srcComponent() == 1
        assert service.wait("LOCAL_POSITION_NED").get_srcComponent() == 1
        # the service's heartbeat reaches the ground
        deadline = time.monotonic() + 10.0
        seen = None
        while seen is None and time.monotonic() < deadline:
            service.conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                            mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            for _ in range(5):
                msg = ground.recv(0.05)
                if msg is not None and msg.get_type() == "HEARTBEAT" and (
                        msg.get_srcComponent() == 191):
                    seen = msg
        assert seen is not None
        assert seen.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        # a command for component 191 goes to the service, not the autopilot
        ground.conn.mav.command_long_send(1, 191, 31010, 0, 1.0, 0, 0, 0, 0, 0, 0)
        cmd = service.wait("COMMAND_LONG", lambda m: m.command == 31010)
        assert (cmd.get_srcSystem(), cmd.get_srcComponent()) == (255, 190)
        service.conn.mav.command_ack_send(31010, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 255, 190)
        ack = ground.wait("COMMAND_ACK", lambda m: m.command == 31010)
        assert ack.get_srcComponent() == 191
        assert not [m for m in ground.seen if m.get_type() == "COMMAND_ACK"
                    and m.command == 31010 and m.get_srcComponent() == 1]
        # a command for the autopilot is answered by it and not forwarded to the service
        ground.conn.mav.command_long_send(1, 1, 31011, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = ground.wait("COMMAND_ACK", lambda m: m.command == 31011)
        assert ack.get_srcComponent() == 1
        assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
        service.wait("LOCAL_POSITION_NED")
        for _ in range(20):
            service.recv(0.02)
        assert not [m for m in service.seen
                    if m.get_type() == "COMMAND_LONG" and m.command == 31011]
    finally:
        rc = proc.stop()
        ground.close()
        service.close()
    assert rc == 0


def test_px4_takeoff_altitude_from_the_parameter_it_registered(tmp_path: Path) -> None:
    with running_sitl("--autopilot", "px4", "--truth", str(tmp_path / "t.csv")) as (client, _):
        client.conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 4.0,
                                       mavlink.MAV_PARAM_TYPE_REAL32)
        value = client.wait("PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        assert value.param_value == pytest.approx(4.0)
        assert client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert client.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == 0
        hb = client.wait("HEARTBEAT", timeout_s=2.0)
        assert hb.custom_mode == (4 << 16) | (2 << 24)  # AUTO.TAKEOFF
        client.wait("HEARTBEAT", lambda m: m.custom_mode == (4 << 16) | (3 << 24), 20.0)
        lpn = client.fly(lambda _m: True)
        settled = client.fly(lambda m: m.time_boot_ms >= lpn.time_boot_ms + 3000)
        assert settled.z == pytest.approx(-4.0, abs=0.1)
        # the COM_OF_LOSS_T the core reads back is the parameter server's
        client.conn.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
        assert client.wait("PARAM_VALUE", lambda m: m.param_id == "COM_OF_LOSS_T").param_value \
            == pytest.approx(1.0)
    truth = read_truth(tmp_path / "t.csv")
    assert "AUTO.TAKEOFF" in truth.text["mode"]
    assert truth.meta["autopilot"] == "px4"
    assert truth.columns["z_m"].max() == pytest.approx(4.0, abs=0.15)


@pytest.mark.parametrize(("url", "needle"), [
    ("udpin:0.0.0.0:14550", "expected udpout:HOST:PORT"),
    ("udpout:127.0.0.1:99999", "port 99999"),
    ("udpout:127.0.0.1:x", "port 'x'"),
    ("udpout:example.com:14550", "IPv4"),
])
def test_out_urls_are_checked(url: str, needle: str) -> None:
    with pytest.raises(ConfigError, match="--out") as error:
        parse_out_url(url)
    assert needle in str(error.value)
    assert parse_out_url("udpout:localhost:14550") == ("127.0.0.1", 14550)


@pytest.mark.parametrize(("args", "needle"), [
    (["--autopilot", "inav"], "--autopilot"),
    (["--speedup", "nan"], "--speedup"),
    (["--out", "udpin:0.0.0.0:14550"], "--out"),
    (["--lockstep", "--speedup", "3"], "not allowed with"),
    (["--vehicle", "/nonexistent/v.yaml"], "v.yaml"),
])
def test_bad_flags_exit_2_naming_the_field(args: list[str], needle: str) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "geoavoid_mav", "sitl", *args], cwd=REPO_ROOT,
        capture_output=True, text=True, timeout=60, check=False,
    )
    assert result.returncode == 2, result.stderr
    assert needle in result.stderr
    assert "Traceback" not in result.stderr


def test_bad_world_field_is_named(tmp_path: Path) -> None:
    world = tmp_path / "w.yaml"
    world.write_text("home: {lat: 47.4, lon: 8.5, alt_m: 488.0}\nstart: {x: 0, y: 0}\n"
                     "sensor: {sectors: 72, rate_hz: 7.0}\n")
    result = subprocess.run(
        [sys.executable, "-m", "sitl", "--world", str(world), "--out",
         "udpout:127.0.0.1:9"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=60,
        check=False,
    )
    assert result.returncode == 2, result.stderr
    assert "sensor.rate_hz" in result.stderr  # 7 Hz is not a divisor of the 200 Hz step
    assert "Traceback" not in result.stderr


def test_truth_reader_names_what_is_wrong(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_m\n1,2\n")
    with pytest.raises(ConfigError, match="not a geoavoid truth file"):
        read_truth(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        read_truth(tmp_path / "missing.csv")
