"""Full-stack simulation speed; prints one JSON object.

    python bench/bench_fullstack.py            # geoavoid sim on paper example 1; SITL alone 60 s
    python bench/bench_fullstack.py --tiny     # a 4 m mission and 3 s of SITL (the test uses it)

1. ``geoavoid sim MISSION --world WORLD --model full --no-rrd`` (SITL ``--lockstep`` and
   ``geoavoid serve`` as subprocesses over UDP): the real-time factor is the summary's
   ``flight_time_s / wall_time_s`` (simulated over wall seconds while tracking);
   ``total_wall_s`` is the whole command, start-up, take-off and scoring included.
2. The SITL alone: ``geoavoid sitl --lockstep`` (ArduPilot personality, physics at 1 kHz,
   autopilot step 200 Hz) driven by this process as a scripted client that answers every
   LOCAL_POSITION_NED with a SET_POSITION_TARGET_LOCAL_NED of the same stamp (GUIDED, armed,
   take-off to 3 m, then a turning velocity); simulated seconds per wall second, measured
   after the first simulated second.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from bench_service_latency import MSG_LPN, frames  # a sibling script (bench/ is on sys.path)

from geoavoid_mav.sim.fullstack import process_cpu_s

REPO = Path(__file__).resolve().parents[1]
LOOPBACK = "127.0.0.1"
PY = [sys.executable, "-m", "geoavoid_mav"]


def load_average() -> float:
    """The 1-minute load average (/proc/loadavg; NaN elsewhere): how shared the machine was."""
    try:
        return float(Path("/proc/loadavg").read_text(encoding="ascii").split()[0])
    except (OSError, ValueError, IndexError):
        return math.nan


def full_sim(mission: Path, world: Path, out: Path) -> dict[str, float | bool]:
    t0 = time.monotonic()
    proc = subprocess.run(
        [*PY, "sim", str(mission), "--world", str(world), "--model", "full", "--no-rrd",
         "--out", str(out)],
        capture_output=True, text=True, timeout=600, check=False,
        env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=REPO,
    )
    total = time.monotonic() - t0
    cpu = re.search(r"tracking CPU: sitl ([0-9.]+) s, service ([0-9.]+) s", proc.stderr)
    summary_path = out / "summary.json"
    if not summary_path.is_file():
        raise RuntimeError(f"geoavoid sim wrote no summary (rc={proc.returncode}):\n"
                           f"{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    s = json.loads(summary_path.read_text())
    wall = float(s["wall_time_s"])
    flight = float(s["flight_time_s"])
    out_: dict[str, float | bool] = {
        "success": bool(s["success"]),
        "flight_time_s": flight,
        "tracking_wall_s": wall,
        "realtime_factor": round(flight / wall, 2) if wall > 0 else math.inf,
        "total_wall_s": round(total, 2),
        "total_realtime_factor": round(flight / total, 3),
    }
    if cpu is not None:
        sitl_cpu, service_cpu = float(cpu.group(1)), float(cpu.group(2))
        out_.update({
            "tracking_cpu_sitl_s": sitl_cpu,
            "tracking_cpu_service_s": service_cpu,
            # What an idle 2-core machine allows: the pipelined lockstep runs both processes
            # at once (bounded by the busier one), the plain one in turn (their sum).
            "cpu_realtime_factor_pipelined": round(flight / max(sitl_cpu, service_cpu), 2),
            "cpu_realtime_factor_in_turn": round(flight / (sitl_cpu + service_cpu), 2),
        })
    return out_


def sitl_alone(sim_s: float, world: Path) -> dict[str, float]:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: PLC0415

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    port = int(sock.getsockname()[1])
    enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    proc = subprocess.Popen(
        [*PY, "sitl", "--lockstep", "--lockstep-timeout", "2.0", "--autopilot", "ardupilot",
         "--world", str(world), "--out", f"udpout:{LOOPBACK}:{port}"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True, cwd=REPO,
    )

    def command(cmd: int, *params: float) -> bytes:
        p = [*params, *([0.0] * (7 - len(params)))]
        return mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p).pack(enc)

    def setpoint(t_ms: int, vx: float, vy: float, vz: float, yaw_rate: float) -> bytes:
        return mavlink.MAVLink_set_position_target_local_ned_message(
            t_ms, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x05C7, 0.0, 0.0, 0.0, vx, vy, vz,
            0.0, 0.0, 0.0, 0.0, yaw_rate,
        ).pack(enc)

    script = {
        20: command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4),
        200: command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1),
        400: command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0),
    }
    end_ms = round(sim_s * 1000) + 1000
    out: dict[str, float] = {}
    try:
        deadline = time.monotonic() + 60.0
        addr = None
        while addr is None:
            if time.monotonic() > deadline:
                raise RuntimeError("the SITL sent nothing")
            ready, _, _ = select.select([sock], [], [], 0.5)
            if ready:
                _, addr = sock.recvfrom(65535)
        sock.sendto(setpoint(0, 0.0, 0.0, 0.0, 0.0), addr)
        wall_start = math.nan
        cpu_start = (math.nan, math.nan)
        deadline = time.monotonic() + 20.0 * sim_s + 60.0
        done = False
        while not done and time.monotonic() < deadline:
            ready, _, _ = select.select([sock], [], [], 0.5)
            if not ready:
                continue
            data, addr = sock.recvfrom(65535)
            for msgid, t in frames(data):
                if msgid != MSG_LPN:
                    continue
                if t == 1000:
                    wall_start = time.monotonic()
                    cpu_start = process_cpu_s(proc.pid), time.process_time()
                if t >= end_ms:
                    out["sim_s"] = (t - 1000) / 1000.0
                    wall = time.monotonic() - wall_start
                    sitl_cpu = process_cpu_s(proc.pid) - cpu_start[0]
                    client_cpu = time.process_time() - cpu_start[1]
                    out["realtime_factor"] = round(out["sim_s"] / wall, 2)
                    out["sitl_cpu_s"] = round(sitl_cpu, 3)
                    out["cpu_realtime_factor"] = round(out["sim_s"] / sitl_cpu, 2)
                    out["client_cpu_s"] = round(client_cpu, 3)
                    done = True
                    break
                if t in script:
                    sock.sendto(script.pop(t), addr)
                # Hover through the take-off, then fly east-north while turning.
                sp = (0.0, 0.0, 0.0, 0.0) if t < 4000 else (1.0, 0.5, 0.0, 0.2)
                sock.sendto(setpoint(t, *sp), addr)
        if not done:
            raise RuntimeError("the SITL lockstep flight did not finish")
    finally:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        sock.close()
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiny", action="store_true", help="a short mission and SITL run")
    parser.add_argument("--sitl-s", type=float, default=None,
                        help="simulated seconds of the SITL-alone run (default 60, tiny 3)")
    parser.add_argument("--skip-full", action="store_true", help="only the SITL-alone part")
    args = parser.parse_args()
    sitl_s = args.sitl_s if args.sitl_s is not None else (3.0 if args.tiny else 60.0)
    result: dict[str, object] = {"bench": "fullstack", "tiny": args.tiny,
                                 "loadavg_start": load_average()}
    with tempfile.TemporaryDirectory(prefix="geoavoid-bench-") as scratch:
        d = Path(scratch)
        world = REPO / "configs" / "worlds" / "paper_example1.yaml"
        mission = REPO / "configs" / "missions" / "paper_example1.yaml"
        if args.tiny:
            mission = d / "short.yaml"
            mission.write_text(yaml.safe_dump({
                "name": "short", "frame": "enu", "altitude_m": 2.0, "speed_mps": 2.0,
                "turn_radius_m": 0.0, "final_approach_m": 2.0, "on_arrival": "hold",
                "waypoints": [[0.0, 0.0], [-4.0, 0.0]],
            }))
        if not args.skip_full:
            result["sim_" + mission.stem] = full_sim(mission, world, d / "out")
        result["sitl_alone"] = sitl_alone(sitl_s, world)
    result["loadavg_end"] = load_average()
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
