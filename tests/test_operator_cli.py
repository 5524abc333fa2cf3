"""The operator's day with the real CLI: ``geoavoid mission validate|upload|download|start|abort``
as subprocesses on their own ground port of ``geoavoid sitl --lockstep``, with ``geoavoid serve``
running behind the SITL's routing (tests/test_service_harness.py's rig).

- validate, upload (the guidance block lands as GA_* parameters, read back from component 191),
  download (a mission file that uploads back to the same items), start, the flight ends DONE
  at T;
- abort mid-flight: the vehicle holds within 1 m of where the service stopped it (truth);
- an upload cut off after two items (a relay socket that stops forwarding), or refused by the
  vehicle (more items than it holds), exits 1 and the vehicle keeps its previous mission;
- a bad file exits 2 with nothing sent; no vehicle exits 3 with no mission message sent.
"""

from __future__ import annotations

import math
import os
import pty
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.files import Mission, dump_mission_yaml, load_mission, load_world
from geoavoid_mav.ground.transfer import compare_items
from geoavoid_mav.mavlink.mission_client import download_mission
from geoavoid_mav.mavlink.mission_items import items_from_mission
from tests.tools.configs import CONFIGS
from tests.tools.net import LOOPBACK, free_udp_port
from tests.tools.processes import REPO_ROOT
from tests.tools.rig import SERVICE
from tests.tools.sitl import running_sitl

CLI_TIMEOUT_S = 120.0
FLIGHT_TIMEOUT_S = 180.0
#: Items carry positions on the 1e-7 degree grid (1.1 cm north, 0.75 cm east here), so metres
#: come back within half a cell; the items themselves come back identical.
GRID_M = 0.01


def cli(*args: str | Path, cwd: Path | None = None) -> tuple[int, str, str]:
    """``geoavoid ARGS`` as a subprocess; (exit code, stdout, stderr)."""
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    done = subprocess.run(
        [sys.executable, "-m", "geoavoid_mav", *map(str, args)],
        check=False, capture_output=True, text=True, timeout=CLI_TIMEOUT_S, env=env,
        cwd=cwd,
    )
    return done.returncode, done.stdout, done.stderr


def cli_background(*args: str | Path) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "geoavoid_mav", *map(str, args)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )


def cli_pumped(rig: Any, *args: str | Path) -> tuple[int, str, str]:
    """``geoavoid ARGS`` while the rig keeps reading its ground link: a blocking call would
    leave the SITL's stream to pile up in the socket, and on a busy machine the buffer
    overflows and drops the service's STATUSTEXTs sent meanwhile (FLYING among them)."""
    proc = cli_background(*args)
    deadline = time.monotonic() + CLI_TIMEOUT_S
    while proc.poll() is None and time.monotonic() < deadline:
        rig.pump(0.1)
    if proc.poll() is None:
        proc.kill()
    out, err = proc.communicate()
    return int(proc.returncode), out, err


def cli_on_tty_stderr(*args: str | Path) -> tuple[int, str]:
    """``geoavoid ARGS`` with stderr on a pseudo-terminal; (exit code, what stderr showed)."""
    master, slave = pty.openpty()
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "geoavoid_mav", *map(str, args)],
            stdout=subprocess.DEVNULL, stderr=slave, env=env,
        )
        os.close(slave)
        chunks: list[bytes] = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        code = proc.wait(timeout=CLI_TIMEOUT_S)
    finally:
        os.close(master)
    return code, b"".join(chunks).decode("utf-8", errors="replace")


def read_service_params(rig: Any, names: list[str]) -> dict[str, float]:
    """PARAM_REQUEST_READ each name from component 191 over the rig's ground link."""
    values: dict[str, float] = {}
    for name in names:
        request = mavlink.MAVLink_param_request_read_message(*SERVICE, name.encode(), -1)
        for _attempt in range(3):
            rig.ground.send(request)
            deadline = time.monotonic() + 2.0
            while name not in values and time.monotonic() < deadline:
                for msg in rig.pump(0.1):
                    if (
                        msg.get_type() == "PARAM_VALUE"
                        and msg.get_srcComponent() == SERVICE[1]
                        and msg.param_id == name
                    ):
                        values[name] = float(msg.param_value)
            if name in values:
                break
    return values


def without_guidance(mission: Mission, path: Path) -> Path:
    path.write_text(dump_mission_yaml(msgspec.structs.replace(mission, guidance=None)), "utf-8")
    return path


def test_operator_uploads_checks_and_flies_a_mission(rig_factory, tmp_path: Path) -> None:
    world_path = CONFIGS / "worlds" / "paper_example2.yaml"
    mission_path = CONFIGS / "missions" / "paper_example2.yaml"
    rig = rig_factory("px4", world_path, extra_ground=True)
    rig.start_up()
    url = f"udpin:{LOOPBACK}:{rig.cli_port}"

    code, out, err = cli("mission", "validate", mission_path)
    assert code == 0, err
    assert "5 waypoints" in out
    code, out, err = cli("mission", "upload", mission_path, "--connect", url)
    assert code == 0, err
    assert "uploaded and read back identical" in out
    assert "GA_K1=0.5" in out
    # Table 3's gains are in force on the service (its defaults are Table 2's 0.8, 1.2, 1.8).
    values = read_service_params(rig, ["GA_K1", "GA_K2", "GA_K3", "GA_K_AVOID"])
    assert values == pytest.approx({"GA_K1": 0.5, "GA_K2": 0.8, "GA_K3": 2.8, "GA_K_AVOID": 10.0})

    back_path = tmp_path / "from vehicle.yaml"
    code, _, err = cli("mission", "download", "--connect", url, "-o", back_path)
    assert code == 0, err
    original = load_mission(mission_path)
    back = load_mission(back_path)
    assert back.name == "from_vehicle"
    assert back.frame.value == "enu"
    for field in ("altitude_m", "speed_mps", "turn_radius_m", "final_approach_m", "on_arrival"):
        assert getattr(back, field) == getattr(original, field), field
    assert len(back.waypoints) == len(original.waypoints)
    for a, b in zip(back.waypoints, original.waypoints, strict=True):
        assert math.hypot(a.x - b.x, a.y - b.y) <= GRID_M
    # The downloaded file goes back up as the very same items.
    code, _, err = cli("mission", "upload", back_path, "--connect", url)
    assert code == 0, err
    items = download_mission(rig.ground, on_message=rig._record)
    home = load_world(world_path).home
    # Same items as the original file encodes (the vehicle's ``current`` cursor aside).
    compare_items(items_from_mission(original, home, with_home_item=False), items)

    code, out, err = cli("mission", "start", "--connect", url)
    assert code == 0, err
    rig.wait_text(r"geoavoid: (DONE|STOPPED|STOOD_DOWN)", FLIGHT_TIMEOUT_S)
    stats = rig.stop_service()
    flight = rig.close()
    assert (stats["phase"], stats["reason"]) == ("DONE", "arrived")
    x, y = flight.column("x_m")[-1], flight.column("y_m")[-1]
    assert math.hypot(x - 17.6, y - 14.6) <= 0.2
    print(f"\noperator flight: arrived {math.hypot(x - 17.6, y - 14.6):.3f} m from T")


def test_abort_mid_flight_holds_where_it_was_sent(rig_factory, tmp_path: Path) -> None:
    # A long straight line at 1.5 m/s with nothing in the way: wherever the abort lands (the
    # CLI's start-up puts it a few seconds into the flight), the vehicle is cruising.
    world_path = tmp_path / "open.yaml"
    world_path.write_text(
        "home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}\n"
        "start: {x: 0.0, y: 0.0, yaw_deg: 0.0}\nobstacles: []\n", encoding="utf-8",
    )
    mission_path = tmp_path / "line.yaml"
    mission_path.write_text(
        "name: line\nframe: enu\naltitude_m: 5.0\nspeed_mps: 1.5\n"
        "waypoints:\n  - [0.0, 0.0]\n  - [60.0, 0.0]\n", encoding="utf-8",
    )
    rig = rig_factory("ardupilot", world_path, extra_ground=True)
    rig.start_up()
    url = f"udpin:{LOOPBACK}:{rig.cli_port}"
    code, _, err = cli_pumped(rig, "mission", "upload", mission_path, "--connect", url)
    assert code == 0, err
    code, _, err = cli_pumped(rig, "mission", "start", "--connect", url)
    assert code == 0, err
    rig.wait_text(r"geoavoid: FLYING", FLIGHT_TIMEOUT_S)
    abort = cli_background("mission", "abort", "--connect", url)
    while abort.poll() is None:
        rig.pump(0.1)
    out, err = abort.communicate()
    assert abort.returncode == 0, err
    assert "abort accepted" in out
    rig.wait_text(r"geoavoid: STOPPED \(aborted\)", 30.0)
    end = time.monotonic() + 3.0  # the hold keeps the vehicle there (SITL free-runs at 20x)
    while time.monotonic() < end:
        rig.pump(0.1)
    stats = rig.stop_service()
    flight = rig.close()
    t_stop = rig.event_time("STOPPED")
    t = flight.column("t_s")
    k = int(np.searchsorted(t, t_stop))
    x, y = flight.column("x_m"), flight.column("y_m")
    speed = np.hypot(flight.column("vx_mps"), flight.column("vy_mps"))
    assert speed[k] >= 1.0, "the abort must come while the vehicle is flying"
    assert x[k] <= 55.0, "and before the end of the line"
    drift = np.hypot(x[k:] - x[k], y[k:] - y[k])
    assert float(drift.max()) <= 1.0, float(drift.max())
    assert t[-1] - t_stop >= 5.0  # held for a while, not just stopped at the end of the file
    assert speed[-1] < 0.1
    assert stats["reason"] == "aborted"
    print(
        f"\nabort at t = {t_stop - flight.t_track_s:.2f} s into the flight at "
        f"{speed[k]:.2f} m/s: held within {float(drift.max()):.3f} m"
    )


class CuttingRelay(threading.Thread):
    """Forwards datagrams between the SITL (one of its --out ports) and a CLI's port until
    ``cut_after`` MISSION_ITEM_INT have passed from the CLI; then drops everything."""

    def __init__(self, sock: socket.socket, sitl: tuple[str, int], cli_port: int) -> None:
        super().__init__(daemon=True)
        self.sock = sock
        self.sitl = sitl
        self.cli = (LOOPBACK, cli_port)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.cut_after: int | None = None
        self.items_passed = 0
        self.cut = False
        self.running = True
        self.sitl_parser = mavlink.MAVLink(None)
        self.sitl_parser.robust_parsing = True
        # Set when the SITL, cut off, gives the upload up itself (MISSION_ACK CANCELLED).
        self.sitl_gave_up = threading.Event()

    def arm(self, cut_after: int | None) -> None:
        self.cut_after = cut_after
        self.items_passed = 0
        self.cut = False

    def run(self) -> None:
        self.sock.settimeout(0.05)
        while self.running:
            try:
                data, address = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            if address == self.sitl:
                if not self.cut:
                    self.sock.sendto(data, self.cli)
                elif any(
                    m.get_type() == "MISSION_ACK"
                    and m.type == mavlink.MAV_MISSION_OPERATION_CANCELLED
                    for m in self.sitl_parser.parse_buffer(data) or []
                ):
                    self.sitl_gave_up.set()
                continue
            items = sum(
                m.get_type() == "MISSION_ITEM_INT" for m in self.parser.parse_buffer(data) or []
            )
            if self.cut_after is not None and self.items_passed + items > self.cut_after:
                self.cut = True
            if not self.cut:
                self.items_passed += items
                self.sock.sendto(data, self.sitl)


def test_upload_cut_off_midway_keeps_the_previous_mission(tmp_path: Path) -> None:
    previous = without_guidance(
        load_mission(CONFIGS / "missions" / "paper_example2.yaml"), tmp_path / "previous.yaml"
    )
    new = without_guidance(
        load_mission(CONFIGS / "missions" / "paper_example1.yaml"), tmp_path / "new.yaml"
    )
    world = CONFIGS / "worlds" / "paper_example2.yaml"
    with running_sitl("ardupilot", extra_args=("--world", str(world))) as (_proc, (ground,)):
        assert ground.peer is not None
        cli_port = free_udp_port()
        relay = CuttingRelay(ground.sock, ground.peer, cli_port)
        relay.start()
        url = f"udpin:{LOOPBACK}:{cli_port}"
        try:
            code, progress = cli_on_tty_stderr("mission", "upload", previous, "--connect", url)
            assert code == 0, progress
            # ArduPilot: home, speed, 5 waypoints, loiter; a terminal sees the count go up.
            assert "uploading: 1/8 items" in progress
            assert "uploading: 8/8 items" in progress
            relay.arm(cut_after=2)
            started = time.monotonic()
            # --retries 5: the vehicle's re-requests wait 0.5 s x 6 for the stalled item.
            code, _, err = cli("mission", "upload", new, "--connect", url, "--retries", "5")
            took = time.monotonic() - started
            assert code == 1, err
            assert "uploading:" not in err  # stderr is a pipe here: no progress
            assert "stalled" in err or "no MISSION_REQUEST" in err, err
            assert relay.cut
            assert relay.items_passed == 2
            # The client's cancel was cut off too, so the SITL ends the upload on its own
            # timeout, a few seconds on; its MISSION_ACK CANCELLED must not reach the next
            # upload (on a loaded machine it did, and that upload read it as its refusal).
            assert relay.sitl_gave_up.wait(60.0), "the SITL never gave the cut upload up"
            relay.arm(cut_after=None)
            # More items than the vehicle holds (2000): refused with NO_SPACE, nothing replaced.
            too_long = tmp_path / "too_long.yaml"
            points = "".join(f"  - [{i}.0, 0.0]\n" for i in range(2001))
            too_long.write_text(
                "name: too_long\nframe: enu\naltitude_m: 5.0\nspeed_mps: 2.0\n"
                f"waypoints:\n{points}", encoding="utf-8",
            )
            code, _, err = cli("mission", "upload", too_long, "--connect", url)
            assert code == 1, err
            assert "NO_SPACE" in err
            back_path = tmp_path / "back.yaml"
            code, _, err = cli("mission", "download", "--connect", url, "-o", back_path)
            assert code == 0, err
        finally:
            relay.running = False
            relay.join(timeout=2.0)
    back = load_mission(back_path)
    kept = load_mission(previous)
    assert len(back.waypoints) == len(kept.waypoints) == 5
    for a, b in zip(back.waypoints, kept.waypoints, strict=True):
        assert math.hypot(a.x - b.x, a.y - b.y) <= GRID_M
    assert back.turn_radius_m == kept.turn_radius_m == 1.5
    print(f"\ncut-off upload failed after {took:.1f} s; the vehicle kept the previous mission")


def test_bad_file_sends_nothing_and_no_vehicle_is_exit_3(tmp_path: Path) -> None:
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind((LOOPBACK, 0))
    listener.settimeout(0.2)
    url = f"udpout:{LOOPBACK}:{listener.getsockname()[1]}"
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: bad\nframe: enu\naltitude_m: 5.0\nspeed_mps: 2.0\nturn_radius_m: 40.0\n"
        "waypoints:\n  - [0.0, 0.0]\n  - [5.0, 0.0]\n  - [5.0, 5.0]\n", encoding="utf-8",
    )
    unknown = tmp_path / "unknown_key.yaml"
    unknown.write_text(
        "name: u\nframe: enu\naltitude_m: 5.0\nspeed_mps: 2.0\n"
        "waypoints:\n  - [0.0, 0.0]\n  - [5.0, 0.0]\nguidance: {lead_max_m: 1.0}\n",
        encoding="utf-8",
    )
    try:
        for path, field in ((bad, "waypoints[1]: fillet radius"), (unknown, "guidance.lead_max_m")):
            code, _, err = cli("mission", "upload", path, "--connect", url)
            assert code == 2, err
            assert field in err
            with pytest.raises(TimeoutError):
                listener.recvfrom(65535)  # not even a heartbeat went out
        good = CONFIGS / "missions" / "paper_example1.yaml"
        code, _, err = cli("mission", "upload", good, "--connect", url)
        assert code == 3, err
        assert "no HEARTBEAT" in err
        parser = mavlink.MAVLink(None)
        seen: set[str] = set()
        while True:
            try:
                data, _ = listener.recvfrom(65535)
            except TimeoutError:
                break
            seen |= {m.get_type() for m in parser.parse_buffer(data) or []}
        assert seen == {"HEARTBEAT"}  # it asked for the vehicle, and sent no mission
    finally:
        listener.close()
