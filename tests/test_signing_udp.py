"""MAVLink 2 signing with the real processes over UDP on 127.0.0.1.

- ``geoavoid sitl --signing-key K``: the signed CLI (``mission upload`` / ``download
  --signing-key K``) works; the same upload unsigned, or signed with another key, changes
  nothing and is counted by the SITL (its ``rx dropped`` line); a replayed signed COMMAND_LONG
  gets no answer and is counted as replayed.
- ``geoavoid serve`` with ``signing:`` in its config: a signed PARAM_SET is applied; unsigned,
  wrongly signed and replayed ones are ignored and counted (``rx_dropped`` of its stats line).
- The key appears in no output of either process or the CLI.
"""

from __future__ import annotations

import json
import os
import re
import socket
import time
from pathlib import Path

import pytest

from geoavoid_mav.mavlink.link import MavlinkLink, SigningConfig
from geoavoid_mav.mavlink.messages import mavlink, new_encoder
from geoavoid_mav.mavlink.signing import configure_encoder
from tests.tools.net import LOOPBACK, free_udp_ports
from tests.tools.processes import REPO_ROOT, Process, geoavoid

CONFIGS = REPO_ROOT / "configs"
KEY = bytes(range(200, 232))
OTHER_KEY = bytes(range(32))
# no guidance: block (that would need the service, absent here)
MISSION_TEXT = (
    "name: signed\nframe: enu\naltitude_m: 5.0\nspeed_mps: 2.0\n"
    "waypoints:\n  - [0.0, 0.0]\n  - [21.0, 15.0]\n"
)
START_TIMEOUT_S = 40.0
CLI_TIMEOUT_S = 90.0


def key_file(tmp_path: Path, name: str, key: bytes) -> Path:
    path = tmp_path / name
    path.write_text(key.hex() + "\n")
    os.chmod(path, 0o600)
    return path


def rx_line(lines: list[str], who: str) -> dict[str, int]:
    """The last ``geoavoid WHO: rx dropped a=1 b=2`` line as a dict."""
    found = [ln for ln in lines if f"geoavoid {who}: rx dropped " in ln]
    assert found, "no rx dropped line:\n" + "\n".join(lines[-20:])
    text = found[-1].split("rx dropped ", 1)[1]
    return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", text)}


def no_key_in(lines: list[str]) -> None:
    text = "\n".join(lines)
    for key in (KEY, OTHER_KEY):
        assert key.hex() not in text
        assert key.hex().upper() not in text


def cli(*args: str) -> tuple[int, list[str]]:
    proc = geoavoid(*args)
    try:
        rc = proc.proc.wait(timeout=CLI_TIMEOUT_S)
    finally:
        proc.stop()
    return rc, proc.lines


@pytest.fixture
def signed_sitl(tmp_path: Path):
    """``geoavoid sitl`` signing with KEY, its ground --out on a free port; the port yielded."""
    ground_port, probe_port = free_udp_ports(2)
    key = key_file(tmp_path, "sitl.key", KEY)
    sitl = geoavoid(
        "sitl", "--autopilot", "ardupilot", "--signing-key", str(key), "--signing-link-id", "1",
        "--out", f"udpout:{LOOPBACK}:{ground_port}", "--out", f"udpout:{LOOPBACK}:{probe_port}",
    )
    try:
        sitl.wait_for(r"signing on", START_TIMEOUT_S)
        yield sitl, ground_port, probe_port
    finally:
        sitl.stop()


def test_signed_cli_works_and_unsigned_wrong_key_and_replay_are_ignored(
    tmp_path: Path, signed_sitl: tuple[Process, int, int]
) -> None:
    sitl, ground_port, probe_port = signed_sitl
    url = f"udpin:{LOOPBACK}:{ground_port}"
    good = key_file(tmp_path, "good.key", KEY)
    wrong = key_file(tmp_path, "wrong.key", OTHER_KEY)
    mission = tmp_path / "signed.yaml"
    mission.write_text(MISSION_TEXT)

    rc, lines = cli("mission", "upload", str(mission), "--connect", url, "--signing-key", str(good))
    assert rc == 0, "\n".join(lines)
    assert "read back identical" in "\n".join(lines)
    out = tmp_path / "back.yaml"
    rc, lines = cli("mission", "download", "--connect", url, "--signing-key", str(good),
                    "-o", str(out))
    assert rc == 0, "\n".join(lines)
    assert "waypoints" in out.read_text()

    # Unsigned: the SITL's signed HEARTBEATs still parse, but nothing the CLI sends is taken.
    rc_unsigned, lines_unsigned = cli("mission", "upload", str(mission), "--connect", url)
    rc_wrong, lines_wrong = cli("mission", "upload", str(mission), "--connect", url,
                                "--signing-key", str(wrong))
    assert rc_unsigned in (1, 3), "\n".join(lines_unsigned)
    # Wrong key: the CLI refuses the SITL's messages too, so it finds no vehicle (exit 3).
    assert rc_wrong == 3, "\n".join(lines_wrong)

    # Wrong key, then right key, then the same bytes again (a replay): one answer only.
    probe = MavlinkLink.open(f"udpin:{LOOPBACK}:{probe_port}", source_system=255,
                             source_component=191 - 1, signing=SigningConfig(KEY, link_id=7))
    try:
        probe.wait_heartbeat(START_TIMEOUT_S)
        peer = probe.peer_address
        assert peer is not None
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        frames = []
        for key in (OTHER_KEY, KEY):
            encoder = new_encoder(255, 190)
            configure_encoder(encoder, key, 8)
            frames.append(encoder.command_long_encode(
                1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0,
            ).pack(encoder))
        frames.append(frames[-1])
        acks = []
        for frame in frames:
            raw.sendto(frame, peer)  # to the probe's endpoint: the ACK comes back to the probe
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                acks += [m for m in probe.recv(0.1) if m.get_type() == "COMMAND_ACK"
                         and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE]
        raw.close()
    finally:
        probe.close()
    assert len(acks) == 1
    sitl.stop()
    counts = rx_line(sitl.lines, "sitl")
    assert counts["unsigned"] >= 1
    assert counts["bad_signature"] - counts["unsigned"] - counts["replayed"] == 1  # wrong key
    assert counts["replayed"] == 1
    no_key_in(sitl.lines + lines_unsigned + lines_wrong)
    print(f"\nSITL refused: {counts}")


def _param_values(link: MavlinkLink, name: str, wait_s: float) -> list[float]:
    got = []
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        got += [float(m.param_value) for m in link.recv(0.1)
                if m.get_type() == "PARAM_VALUE" and m.param_id == name]
    return got


def test_signed_service_applies_signed_param_set_and_ignores_the_rest(tmp_path: Path) -> None:
    (port,) = free_udp_ports(1)
    key = key_file(tmp_path, "service.key", KEY)
    config = tmp_path / "service.yaml"
    config.write_text(f"signing:\n  key_file: {key}\n  link_id: 3\n")
    service = geoavoid("serve", "--config", str(config), "--connect", f"udpin:{LOOPBACK}:{port}")
    ground = MavlinkLink.open(f"udpout:{LOOPBACK}:{port}", source_system=255,
                              source_component=190, signing=SigningConfig(KEY, link_id=4))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        def param_set(encoder: mavlink.MAVLink, value: float) -> bytes:
            return encoder.param_set_encode(1, 191, b"GA_K1", value,
                                            mavlink.MAV_PARAM_TYPE_REAL32).pack(encoder)

        signed = new_encoder(255, 190)
        configure_encoder(signed, KEY, 5)
        first = param_set(signed, 0.9)
        deadline = time.monotonic() + START_TIMEOUT_S
        values: list[float] = []
        while not values and time.monotonic() < deadline:  # the service may still be starting
            ground.send(ground.mav.param_request_read_encode(1, 191, b"GA_K1", -1))
            values = _param_values(ground, "GA_K1", 0.5)
        assert values, "\n".join(service.drain()[-20:])
        # signed through the ground link (replies come back to it)
        ground.send(ground.mav.param_set_encode(1, 191, b"GA_K1", 0.9,
                                                mavlink.MAV_PARAM_TYPE_REAL32))
        assert pytest.approx(_param_values(ground, "GA_K1", 1.0)[-1]) == 0.9
        ground.send(ground.mav.param_set_encode(1, 191, b"GA_K1", 1.1,
                                                mavlink.MAV_PARAM_TYPE_REAL32))
        assert pytest.approx(_param_values(ground, "GA_K1", 1.0)[-1]) == 1.1
        # from another socket: a signed frame (accepted), then hostile ones
        sender.sendto(first, (LOOPBACK, port))
        time.sleep(0.3)
        sender.sendto(first, (LOOPBACK, port))  # replayed
        sender.sendto(param_set(new_encoder(255, 190), 2.0), (LOOPBACK, port))  # unsigned
        forged = new_encoder(255, 190)
        configure_encoder(forged, OTHER_KEY, 5)
        sender.sendto(param_set(forged, 3.0), (LOOPBACK, port))  # wrong key
        time.sleep(0.5)
        ground.send(ground.mav.param_request_read_encode(1, 191, b"GA_K1", -1))
        final = _param_values(ground, "GA_K1", 1.0)
        assert final, "no PARAM_VALUE after the hostile frames"
        assert final[-1] == pytest.approx(0.9)  # the first signed frame, once; nothing else
    finally:
        sender.close()
        ground.close()
        service.stop()
    stats_lines = [ln for ln in service.lines if ln.startswith("geoavoid serve: stats ")]
    assert stats_lines, "\n".join(service.lines[-20:])
    dropped = json.loads(stats_lines[-1][len("geoavoid serve: stats "):])["rx_dropped"]
    assert dropped["replayed"] == 1
    assert dropped["unsigned"] == 1
    assert dropped["bad_signature"] == 3  # all refusals: replay + unsigned + wrong key
    no_key_in(service.lines)
    print(f"\nservice refused: {dropped}")


def test_signed_stack_cli_upload_start_abort_through_sitl_and_service(tmp_path: Path) -> None:
    """SITL and service both signing: the signed CLI uploads (its guidance: block reaches the
    service as signed PARAM_SETs routed by the SITL), starts and aborts; the unsigned CLI's
    start is ignored (no answer: exit 3) and the service never flies on it."""
    ground_port, service_port = free_udp_ports(2)
    key = key_file(tmp_path, "stack.key", KEY)
    config = tmp_path / "service.yaml"
    config.write_text(f"signing:\n  key_file: {key}\n  link_id: 2\n")
    service = geoavoid("serve", "--config", str(config), "--connect",
                       f"udpin:{LOOPBACK}:{service_port}")
    sitl = geoavoid(
        "sitl", "--autopilot", "px4", "--signing-key", str(key), "--signing-link-id", "1",
        "--world", str(CONFIGS / "worlds" / "paper_example1.yaml"),
        "--out", f"udpout:{LOOPBACK}:{ground_port}", "--out", f"udpout:{LOOPBACK}:{service_port}",
    )
    url = f"udpin:{LOOPBACK}:{ground_port}"
    try:
        sitl.wait_for(r"signing on", START_TIMEOUT_S)
        rc, lines = cli("mission", "upload", str(CONFIGS / "missions" / "paper_example1.yaml"),
                        "--connect", url, "--signing-key", str(key))
        assert rc == 0, "\n".join(lines) + "\n" + "\n".join(service.drain()[-10:])
        assert "GA_K1=0.8" in "\n".join(lines)  # confirmed by the signed service
        rc, lines_unsigned = cli("mission", "start", "--connect", url)
        assert rc == 3, "\n".join(lines_unsigned)
        rc, lines = cli("mission", "start", "--connect", url, "--signing-key", str(key))
        assert rc == 0, "\n".join(lines)
        rc, lines = cli("mission", "abort", "--connect", url, "--signing-key", str(key))
        assert rc == 0, "\n".join(lines)
        assert "the service holds" in "\n".join(lines)
    finally:
        service.stop()
        sitl.stop()
    stats_lines = [ln for ln in service.lines if ln.startswith("geoavoid serve: stats ")]
    stats = json.loads(stats_lines[-1][len("geoavoid serve: stats "):])
    events = [e for _, e in stats["events"]]
    assert events.count("ARMING") == 1  # one start: the signed one
    assert stats["rx_dropped"]["bad_signature"] == 0  # the unsigned start never got past the SITL
    counts = rx_line(sitl.lines, "sitl")
    assert counts["unsigned"] >= 1
    no_key_in(service.lines + sitl.lines + lines_unsigned)
