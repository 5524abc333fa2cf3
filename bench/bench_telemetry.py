"""Bytes per second the service sends to the ground port, in IDLE and in flight; one JSON object.

    python bench/bench_telemetry.py                 # 10 s of IDLE, then paper example 1
    python bench/bench_telemetry.py --idle-s 3      # what the test runs

What runs, all on 127.0.0.1: the real SITL (``geoavoid sitl --speedup 1``, paced by the wall
clock as a vehicle is, PX4 personality, the paper's example 1 world) sending its ground stream
to this process and its onboard stream to the real service (``geoavoid serve``) with the
service config as deploy/install.sh installs it (the packaged one with ``lockstep_answer:
false``: a vehicle does not lockstep). The SITL routes the service's broadcast messages to the
ground port as an autopilot does (its targeted setpoints stay on the onboard link).

This process is the operator: its ground link counts the bytes of every frame from the service
(system 1, component 191) as the link's recorder hook sees them (whole frames, header and CRC
included), first ``--idle-s`` of wall time after the link is up (IDLE), then uploads example 1
and starts it, and counts from ``FLYING`` to ``guidance ARRIVED``/``BLOCKED`` (in flight).
``*_bps`` are bytes per wall second; ``*_by_message`` splits them by message type. The target
is ``flight_bps <= 300`` (a 57600-baud radio carries about 5 700 B/s).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from geoavoid_mav.ground.control import START  # noqa: E402
from geoavoid_mav.ground.transfer import load_for_upload, upload_to_vehicle  # noqa: E402
from geoavoid_mav.mavlink.commands import run_command  # noqa: E402
from geoavoid_mav.mavlink.link import MavlinkLink  # noqa: E402
from geoavoid_mav.mavlink.messages import SERVICE_COMPONENT_ID, SYSTEM_ID, mavlink  # noqa: E402
from geoavoid_mav.util.net import LOOPBACK, free_udp_ports  # noqa: E402

MISSION = REPO / "configs" / "missions" / "paper_example1.yaml"
WORLD = REPO / "configs" / "worlds" / "paper_example1.yaml"
TARGET_FLIGHT_BPS = 300.0
FLIGHT_LIMIT_S = 120.0


class GroundCounter:
    """Counts the service's frames arriving on the ground link (bytes per message type)."""

    def __init__(self) -> None:
        self.counting = False
        self.bytes = 0
        self.by_message: collections.Counter[str] = collections.Counter()
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True

    def frame(self, data: bytes) -> None:
        if not self.counting or len(data) < 8:
            return
        v2 = data[0] == mavlink.PROTOCOL_MARKER_V2
        system, component = (data[5], data[6]) if v2 else (data[3], data[4])
        if (system, component) != (SYSTEM_ID, SERVICE_COMPONENT_ID):
            return
        self.bytes += len(data)
        msg_id = int.from_bytes(data[7:10], "little") if v2 else data[5]
        name = mavlink.mavlink_map[msg_id].msgname if msg_id in mavlink.mavlink_map else "?"
        self.by_message[name] += len(data)

    def window(self) -> tuple[int, dict[str, int]]:
        """(bytes, by message) since the last call; starts counting."""
        out = (self.bytes, dict(self.by_message))
        self.bytes = 0
        self.by_message.clear()
        self.counting = True
        return out


def _texts(link: MavlinkLink, seconds: float, texts: list[str]) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        for msg in link.recv(0.05):
            if msg.get_type() == "STATUSTEXT" and msg.get_srcComponent() == SERVICE_COMPONENT_ID:
                texts.append(str(msg.text))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--idle-s", type=float, default=10.0)
    args = parser.parse_args()

    ground_port, service_port = free_udp_ports(2)
    env = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1"}
    py = [sys.executable, "-m", "geoavoid_mav", "--log-level", "warning"]
    with tempfile.TemporaryDirectory(prefix="bench-telemetry-") as scratch:
        config = Path(scratch) / "service.yaml"
        packaged = (REPO / "configs" / "service.yaml").read_text(encoding="utf-8")
        config.write_text(
            packaged.replace("lockstep_answer: true", "lockstep_answer: false"), encoding="utf-8"
        )
        sitl = subprocess.Popen(
            [*py, "sitl", "--autopilot", "px4", "--world", str(WORLD), "--speedup", "1",
             "--out", f"udpout:{LOOPBACK}:{ground_port}",
             "--out", f"udpout:{LOOPBACK}:{service_port}"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        serve = subprocess.Popen(
            [*py, "serve", "--config", str(config),
             "--connect", f"udpin:{LOOPBACK}:{service_port}"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        counter = GroundCounter()
        texts: list[str] = []
        try:
            with MavlinkLink.open(
                f"udpin:{LOOPBACK}:{ground_port}", source_system=245, source_component=250
            ) as link:
                link.recorder = counter.frame
                link.wait_heartbeat(30.0)
                # The service's HEARTBEAT through the SITL's routing: the service is up.
                deadline = time.monotonic() + 30.0
                while time.monotonic() < deadline and not any("link up" in t for t in texts):
                    _texts(link, 0.2, texts)
                counter.window()
                t0 = time.monotonic()
                _texts(link, args.idle_s, texts)
                idle_bytes, idle_by = counter.window()
                idle_s = time.monotonic() - t0
                counter.counting = False
                mission, params = load_for_upload(MISSION)
                upload_to_vehicle(link, mission, params)
                run_command(link, START[0], START[1], target=(SYSTEM_ID, SERVICE_COMPONENT_ID))
                deadline = time.monotonic() + FLIGHT_LIMIT_S
                while time.monotonic() < deadline and not any(t.endswith("FLYING") for t in texts):
                    _texts(link, 0.05, texts)
                counter.window()
                t1 = time.monotonic()
                done = False
                while time.monotonic() < deadline and not done:
                    _texts(link, 0.05, texts)
                    done = any("ARRIVED" in t or "BLOCKED" in t for t in texts)
                flight_bytes, flight_by = counter.window()
                flight_s = time.monotonic() - t1
        finally:
            for child in (serve, sitl):
                child.terminate()
            for child in (serve, sitl):
                try:
                    child.wait(10)
                except subprocess.TimeoutExpired:
                    child.kill()
    flight_bps = flight_bytes / flight_s if flight_s > 0 else float("nan")
    print(json.dumps({
        "bench": "telemetry",
        "idle_s": round(idle_s, 2),
        "idle_bps": round(idle_bytes / idle_s, 1),
        "idle_by_message": idle_by,
        "flight_s": round(flight_s, 2),
        "flight_bps": round(flight_bps, 1),
        "flight_by_message": flight_by,
        "flight_completed": done,
        "target_flight_bps": TARGET_FLIGHT_BPS,
        "within_target": bool(flight_bps <= TARGET_FLIGHT_BPS),
    }))


if __name__ == "__main__":
    main()
