"""Service latency and setpoint jitter over real UDP; prints one JSON object.

    python bench/bench_service_latency.py                  # 60 s alone, then 60 s flooded
    python bench/bench_service_latency.py --duration-s 2   # what the test runs

What runs, all on 127.0.0.1: the real SITL (``geoavoid sitl --speedup 1``, paced by the wall
clock, PX4 personality) and the real service (``geoavoid serve``) as subprocesses, and between
them this process as a UDP relay that timestamps every datagram where it leaves or arrives
(``time.perf_counter_ns``, right at the socket call). An operator link on a third port uploads
a long straight mission (no obstacles) and starts it; the figures are taken once the service
streams setpoints, first for ``--duration-s`` with nothing else arriving, then for as long
again with ``--flood-hz`` other messages per second (VIBRATION and SCALED_PRESSURE from the
autopilot's ids, so the service must parse and dispatch them) sent to the service's port from
the relay's socket by a child process (the autopilot's address, as a router forwards them; a
flood sent from the relay's own thread would share its GIL and disturb the feeder).

The service answers each LOCAL_POSITION_NED with its setpoint (the setpoint clock is the
autopilot's stream, docs/service.md), so the setpoint period can be no steadier than the
positions it answers. A wall-paced SITL on a shared machine sends them with several ms of
jitter, so the relay is also the *feeder*: it holds each LOCAL_POSITION_NED (and whatever the
SITL sent after it) and releases it on an absolute 20 ms schedule -- select() until
``SPIN_S`` before the deadline, then spin on ``perf_counter`` -- three periods behind the
SITL (``FEED_DELAY_S``: the SITL's own jitter is absorbed), in SCHED_FIFO when the OS allows
(``--feeder-priority``; a real autopilot's stream is clocked by its hardware). Messages
between two positions pass at once, in the SITL's order.

latency: LOCAL_POSITION_NED handed to the service's socket -> the SET_POSITION_TARGET_LOCAL_NED
stamped with the same time_boot_ms back on the relay's socket (two loopback hops included).
period error: |interval between setpoints - 1 / guidance rate|, next to the same figure of the
feeder's own LOCAL_POSITION_NED releases (``input_period_err_p99_ms``): the service's share
is the part beyond the feeder's. ``service_cpu_*``: the service's own CPU time (thread time)
from the receive call's return to the setpoint's send, from its stats line (both windows).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import multiprocessing
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from geoavoid_mav.util.net import LOOPBACK, free_udp_ports
from sitl.netem import frame_headers

REPO = Path(__file__).resolve().parents[1]
MSG_LPN = 32
MSG_SETPOINT = 84
PERIOD_S = 0.02  # the service's default 50 Hz guidance rate
START_TIMEOUT_S = 90.0
#: The feeder's schedule runs this far behind the SITL's stream: a wall-paced SITL on a loaded
#: machine (normal priority) sends a position up to tens of ms late now and then; a position
#: that comes later than this is released on arrival and shows in the feeder's own figure.
FEED_DELAY_S = 3 * PERIOD_S
SPIN_S = 0.0008  # the feeder spins this long before each release instead of sleeping
FEEDER_RT_PRIORITY = 20  # SCHED_FIFO priority of the feeder thread (1..99)


def frames(data: bytes) -> list[tuple[int, int]]:
    """(msgid, time_boot_ms or -1) of each MAVLink frame in a datagram (the relay's parser)."""
    out: list[tuple[int, int]] = []
    for _sys, _comp, msgid, payload in frame_headers(data):
        if msgid in (MSG_LPN, MSG_SETPOINT):
            # time_boot_ms is the first field of both; MAVLink 2 trims trailing zero bytes.
            out.append((msgid, struct.unpack_from("<I", payload + b"\x00" * 4)[0]))
        else:
            out.append((msgid, -1))
    return out


def _flood_loop(sock: socket.socket, service: tuple[str, int], flood_hz: float,
                on: Any, stop: Any, count: Any) -> None:
    """The flood, in a child process: ``flood_hz`` VIBRATION / SCALED_PRESSURE a second to the
    service while ``on`` is set, paced on perf_counter in bursts of at most 50 (never catching
    up more than 0.1 s after a stall)."""
    packets = Relay._make_flood()
    k = 0
    due = time.perf_counter()
    while not stop.is_set():
        if not on.is_set():
            on.wait(0.05)
            due = time.perf_counter()
            continue
        t = time.perf_counter()
        owed = min(int((t - due) * flood_hz), 50)
        for _ in range(max(0, owed)):
            with contextlib.suppress(OSError):
                sock.sendto(packets[k % 2], service)
            k += 1
        if owed > 0:
            due += owed / flood_hz
            with count.get_lock():
                count.value += owed
        if t - due > 0.1:
            due = t
        time.sleep(0.0005)


class Relay(threading.Thread):
    """SITL <-> service relay that timestamps LOCAL_POSITION_NED out and setpoints back."""

    def __init__(
        self, sitl_side_port: int, service_port: int, flood_hz: float, realtime: bool = False
    ) -> None:
        super().__init__(daemon=True)
        self.realtime = realtime
        self.priority = "normal"
        #: SITL -> service datagrams not yet released: (data, LOCAL_POSITION_NED stamp or -1)
        self.queue: collections.deque[tuple[bytes, int]] = collections.deque()
        self.next_release = -1.0  # perf_counter deadline of the next LOCAL_POSITION_NED
        self.resyncs = 0  # the schedule fell a period behind (the feeder was not run)
        self.dropped = 0  # positions dropped from a backlog of more than MAX_QUEUED_LPN
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.a.bind((LOOPBACK, sitl_side_port))
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.b.bind((LOOPBACK, 0))
        self.service = (LOOPBACK, service_port)
        self.sitl_addr: tuple[str, int] | None = None
        self.flood_hz = flood_hz
        self.recording = False
        self.stop_flag = False
        self.sent_at: dict[int, int] = {}
        self.lpn_times: list[int] = []
        self.setpoint_times: list[int] = []
        self.latencies_ns: list[int] = []
        self.first_setpoint = threading.Event()
        # The flood comes from its own process, on this relay's socket (inherited by fork, so
        # the service sees it from the autopilot's address, as a router would forward it): in
        # this process it would share the GIL and the select loop with the paced feeder and
        # the latency stamps, and the bench would measure itself (seen idle: the feeder's own
        # period error 0.02 -> 1.0 ms p99 with the flood sent from here).
        ctx = multiprocessing.get_context("fork")
        self._flood_on = ctx.Event()
        self._flood_stop = ctx.Event()
        self._flood_count = ctx.Value("q", 0)
        self._flood_proc = ctx.Process(
            target=_flood_loop, daemon=True,
            args=(self.b, self.service, flood_hz, self._flood_on, self._flood_stop,
                  self._flood_count),
        )
        self._flood_proc.start()

    @property
    def flooding(self) -> bool:
        return self._flood_on.is_set()

    @flooding.setter
    def flooding(self, on: bool) -> None:
        if on:
            self._flood_on.set()
        else:
            self._flood_on.clear()

    @property
    def flood_sent(self) -> int:
        return int(self._flood_count.value)

    @flood_sent.setter
    def flood_sent(self, value: int) -> None:
        with self._flood_count.get_lock():
            self._flood_count.value = value

    @staticmethod
    def _make_flood() -> list[bytes]:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: PLC0415

        enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        msgs = [
            mavlink.MAVLink_vibration_message(1000, 0.1, 0.2, 0.3, 0, 0, 0),
            mavlink.MAVLink_scaled_pressure_message(1000, 1013.2, 0.1, 2100),
        ]
        return [m.pack(enc) for m in msgs]

    def reset(self) -> None:
        self.sent_at.clear()
        self.lpn_times = []
        self.setpoint_times = []
        self.latencies_ns = []
        self.resyncs = 0
        self.dropped = 0

    MAX_QUEUED_LPN = 6  # FEED_DELAY_S holds about 3

    def _release(self) -> None:
        """Forward the queue: other messages at once, each position at its deadline."""
        queue = self.queue
        while queue:
            data, stamp = queue[0]
            if stamp >= 0:
                now = time.perf_counter()
                if self.next_release < 0.0:
                    self.next_release = now + FEED_DELAY_S
                elif now - self.next_release > PERIOD_S:
                    self.next_release = now  # a period behind: restart the schedule here
                    self.resyncs += 1
                if now < self.next_release - SPIN_S:
                    return
                while time.perf_counter() < self.next_release:
                    pass
                self.b.sendto(data, self.service)
                sent = time.perf_counter_ns()
                self.sent_at[stamp] = sent
                if self.recording:
                    self.lpn_times.append(sent)
                self.next_release += PERIOD_S
            else:
                self.b.sendto(data, self.service)
            queue.popleft()

    def _enqueue(self, data: bytes) -> None:
        stamp = -1
        for msgid, frame_stamp in frames(data):
            if msgid == MSG_LPN:
                stamp = frame_stamp
        self.queue.append((data, stamp))
        if stamp >= 0 and sum(1 for _, st in self.queue if st >= 0) > self.MAX_QUEUED_LPN:
            for i, (_, st) in enumerate(self.queue):
                if st >= 0:
                    del self.queue[i]
                    self.dropped += 1
                    break

    def _wait_s(self, base_s: float) -> float:
        if self.queue and self.queue[0][1] >= 0 and self.next_release >= 0.0:
            return max(0.0, min(base_s, self.next_release - SPIN_S - time.perf_counter()))
        return 0.0 if self.queue and self.queue[0][1] < 0 else base_s

    def run(self) -> None:
        if self.realtime:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FEEDER_RT_PRIORITY))
                self.priority = f"SCHED_FIFO {FEEDER_RT_PRIORITY}"
            except (AttributeError, OSError) as error:
                self.priority = f"normal ({error.__class__.__name__})"
        while not self.stop_flag:
            timeout = self._wait_s(0.05)
            ready, _, _ = select.select([self.a, self.b], [], [], timeout)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                now = time.perf_counter_ns()
                if sock is self.a:
                    self.sitl_addr = addr
                    self._enqueue(data)
                elif self.sitl_addr is not None:
                    self.a.sendto(data, self.sitl_addr)
                    for msgid, stamp in frames(data):
                        if msgid == MSG_SETPOINT:
                            self.first_setpoint.set()
                            t_out = self.sent_at.pop(stamp, None)
                            if self.recording:
                                self.setpoint_times.append(now)
                                if t_out is not None:
                                    self.latencies_ns.append(now - t_out)
            self._release()
            if len(self.sent_at) > 1000:
                for stamp in sorted(self.sent_at)[:-100]:
                    del self.sent_at[stamp]

    def close(self) -> None:
        self.stop_flag = True
        self._flood_stop.set()
        self._flood_on.set()  # wake it to see the stop
        self._flood_proc.join(timeout=2.0)
        if self._flood_proc.is_alive():
            self._flood_proc.kill()
        self.join(timeout=2.0)
        self.a.close()
        self.b.close()


def _stats(relay: Relay, window_s: float) -> dict[str, float | int]:
    lat = np.array(relay.latencies_ns, dtype=np.float64) / 1e6
    sp = np.diff(np.array(relay.setpoint_times, dtype=np.float64)) / 1e6
    lp = np.diff(np.array(relay.lpn_times, dtype=np.float64)) / 1e6
    period_ms = PERIOD_S * 1e3

    def p(a: np.ndarray, q: float) -> float:
        return round(float(np.percentile(a, q)), 3) if a.size else float("nan")

    return {
        "window_s": window_s,
        "samples": int(lat.size),
        "latency_median_ms": p(lat, 50),
        "latency_p99_ms": p(lat, 99),
        "latency_max_ms": round(float(lat.max()), 3) if lat.size else float("nan"),
        "setpoint_period_median_ms": p(sp, 50),
        "period_err_p99_ms": p(np.abs(sp - period_ms), 99),
        "input_period_err_p99_ms": p(np.abs(lp - period_ms), 99),
        "input_period_err_max_ms": round(float(np.abs(lp - period_ms).max()), 3)
        if lp.size else float("nan"),
        "period_err_max_ms": round(float(np.abs(sp - period_ms).max()), 3)
        if sp.size else float("nan"),
        "feeder_resyncs": relay.resyncs,
        "feeder_dropped": relay.dropped,
        "flood_msgs_per_s": round(relay.flood_sent / window_s, 1) if relay.flooding else 0.0,
    }


def _write_files(directory: Path, flight_s: float) -> tuple[Path, Path]:
    speed = 3.0
    length = speed * flight_s
    mission = {
        "name": "bench_latency", "frame": "enu", "altitude_m": 2.5, "speed_mps": speed,
        "turn_radius_m": 0.0, "final_approach_m": 2.0, "on_arrival": "hold",
        "waypoints": [[0.0, 0.0], [length, 0.0]],
    }
    world = {
        "home": {"lat": 47.397742, "lon": 8.545594, "alt_m": 488.0},
        "start": {"x": 0.0, "y": 0.0, "yaw_deg": 0.0},
        "obstacles": [],
    }
    mp, wp = directory / "mission.yaml", directory / "world.yaml"
    mp.write_text(yaml.safe_dump(mission), encoding="utf-8")
    wp.write_text(yaml.safe_dump(world), encoding="utf-8")
    return mp, wp


def _spawn(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with log.open("wb") as out:
        return subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out,
                                stderr=subprocess.STDOUT, env=env, start_new_session=True)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5.0)


def _service_linked(msg: object) -> bool:
    """True for the service's "link up" STATUSTEXT or any HEARTBEAT from component 191."""
    from geoavoid_mav.mavlink.messages import SERVICE_COMPONENT_ID  # noqa: PLC0415

    kind = msg.get_type()  # type: ignore[attr-defined]
    if kind == "STATUSTEXT":
        return "link up" in str(msg.text)  # type: ignore[attr-defined]
    source = msg.get_srcComponent()  # type: ignore[attr-defined]
    return kind == "HEARTBEAT" and source == SERVICE_COMPONENT_ID


def _loadavg() -> str:
    """/proc/loadavg's first three fields (1, 5, 15 min), or "" where there is none."""
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return ""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=60.0,
                        help="length of each measuring window (alone, then flooded)")
    parser.add_argument("--flood-hz", type=float, default=2000.0,
                        help="other messages per second in the second window")
    parser.add_argument("--feeder-priority", choices=("fifo", "normal"), default="fifo",
                        help="the feeder thread's scheduling (fifo falls back to normal when "
                        "the OS refuses; the service always runs at normal priority)")
    parser.add_argument("--service-priority", choices=("fifo", "normal"), default="normal",
                        help="the service's scheduling: fifo is what a unit with "
                        "CPUSchedulingPolicy=fifo would give it (default: normal, as shipped)")
    parser.add_argument("--profile-service", metavar="FILE", default="",
                        help="run the service under cProfile, writing its profile to FILE")
    args = parser.parse_args()
    if not (args.duration_s > 0 and args.flood_hz >= 0):
        parser.error("--duration-s must be > 0 and --flood-hz >= 0")

    from geoavoid_mav.ground.control import START  # noqa: PLC0415
    from geoavoid_mav.ground.link import open_ground_link  # noqa: PLC0415
    from geoavoid_mav.ground.transfer import load_for_upload, upload_to_vehicle  # noqa: PLC0415
    from geoavoid_mav.mavlink.commands import run_command  # noqa: PLC0415
    from geoavoid_mav.mavlink.messages import SERVICE_COMPONENT_ID  # noqa: PLC0415

    relay_port, service_port, ground_port = free_udp_ports(3)
    py = [sys.executable, "-m", "geoavoid_mav"]
    result: dict[str, object] = {"bench": "service_latency", "duration_s": args.duration_s}
    with tempfile.TemporaryDirectory(prefix="geoavoid-bench-") as scratch:
        d = Path(scratch)
        mission_path, world_path = _write_files(d, 2 * args.duration_s + 40.0)
        relay = Relay(relay_port, service_port, args.flood_hz,
                      realtime=args.feeder_priority == "fifo")
        relay.start()
        ground = open_ground_link(f"udpin:{LOOPBACK}:{ground_port}")
        profiled = [sys.executable, "-m", "cProfile", "-o",
                    str(Path(args.profile_service).resolve()), "-m", "geoavoid_mav"]
        service = _spawn([*(profiled if args.profile_service else py), "serve",
                          "--connect", f"udpin:{LOOPBACK}:{service_port}"], d / "serve.log")
        result["service_priority"] = "normal"
        if args.service_priority == "fifo":
            try:
                os.sched_setscheduler(service.pid, os.SCHED_FIFO,
                                      os.sched_param(FEEDER_RT_PRIORITY - 1))
                result["service_priority"] = f"SCHED_FIFO {FEEDER_RT_PRIORITY - 1}"
            except (AttributeError, OSError) as error:
                result["service_priority"] = f"normal ({error.__class__.__name__})"
        sitl = _spawn([*py, "sitl", "--speedup", "1", "--autopilot", "px4", "--world",
                       str(world_path), "--out", f"udpout:{LOOPBACK}:{ground_port}",
                       "--out", f"udpout:{LOOPBACK}:{relay_port}"], d / "sitl.log")
        t_start = time.monotonic()
        try:
            ground.wait_heartbeat(START_TIMEOUT_S)
            mission, params = load_for_upload(mission_path)
            # The service must hear the autopilot first (its mission download needs it): its
            # one-shot "link up" text, or its 1 Hz HEARTBEAT routed to us by the autopilot
            # (the text alone can be lost, or read while waiting for the autopilot's heartbeat).
            deadline = time.monotonic() + START_TIMEOUT_S
            while not any(_service_linked(m) for m in ground.recv(0.2)):
                if time.monotonic() > deadline or service.poll() is not None:
                    raise RuntimeError("the service never reported 'autopilot link up'")
            upload_to_vehicle(ground, mission, params)
            command_id, cparams = START
            for _ in range(40):
                pending = run_command(
                    ground, command_id, cparams,
                    target=(ground.target_system, SERVICE_COMPONENT_ID), check=False,
                )
                if pending.accepted:
                    break
                ground.recv(0.25)
            else:
                raise RuntimeError("MAV_CMD_MISSION_START was never accepted")
            if not relay.first_setpoint.wait(START_TIMEOUT_S):
                raise RuntimeError("no setpoint from the service")
            result["startup_wall_s"] = round(time.monotonic() - t_start, 2)
            time.sleep(1.5)  # PX4: into OFFBOARD and FLYING (the guidance path) first
            if args.feeder_priority == "fifo":
                # This thread shares the GIL with the feeder: preempted while holding it (a
                # loaded machine), it would hold the feeder back. It only sleeps from here on,
                # and the processes it starts were started already (they keep normal priority).
                with contextlib.suppress(AttributeError, OSError):
                    os.sched_setscheduler(0, os.SCHED_FIFO,
                                          os.sched_param(FEEDER_RT_PRIORITY - 2))
            for name, flood in (("alone", False), ("flooded", True)):
                relay.reset()
                relay.flood_sent = 0
                relay.flooding = flood and args.flood_hz > 0
                relay.recording = True
                end = time.monotonic() + args.duration_s
                while time.monotonic() < end:
                    time.sleep(0.5)
                    if ground.heartbeat_due(time.monotonic()):
                        ground.send_heartbeat(time.monotonic())
                relay.recording = False
                result[name] = _stats(relay, args.duration_s)
                relay.flooding = False
        finally:
            relay.close()
            _stop(service)
            _stop(sitl)
            ground.close()
        stats_line = [ln for ln in (d / "serve.log").read_text(errors="replace").splitlines()
                      if ln.startswith("geoavoid serve: stats ")]
        if stats_line:
            stats = json.loads(stats_line[-1][len("geoavoid serve: stats "):])
            result["service_own_latency_p99_ms"] = stats.get("latency_p99_ms")
            result["service_cpu_median_ms"] = stats.get("latency_cpu_median_ms")
            result["service_cpu_p99_ms"] = stats.get("latency_cpu_p99_ms")
            result["service_phase_at_end"] = stats.get("phase")
    result["feeder_priority"] = relay.priority
    result["loadavg"] = _loadavg()
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
