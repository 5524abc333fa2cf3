"""Hostile input during a real flight: over 100 000 frames at the SITL and at the service.

The rig of the service tests (``geoavoid sitl --lockstep`` + ``geoavoid serve`` subprocesses,
a ground tool, UDP on 127.0.0.1) flies the paper's example 1 while a fuzzer thread sends:

- to the SITL, as a third ground endpoint (``--out`` to the fuzzer's port; the fuzzer answers
  the SITL's socket like any ground station): the SITL parses it and routes what is valid on
  to the service, exactly as an autopilot would forward a ground station's traffic;
- to the service's own ``udpin`` port, from a stranger's address: read (peer pinning must not
  let it take the setpoint stream, and frames claiming the autopilot's ids are dropped as
  spoofed).

Frames (seeded): random garbage, truncated frames, frames with a broken CRC, valid frames with
NaN / inf / absurd fields (LOCAL_POSITION_NED, ATTITUDE, OBSTACLE_DISTANCE, COMMAND_LONG,
PARAM_SET, MISSION_*), and a flood of valid messages at 5 kHz. None of the valid frames
is a command a ground station could legitimately give (no arm, mode, start, abort, clear): an
unauthenticated link cannot tell those from the operator's (that is what signing is for).

Judged on the truth and the processes' own counters: both processes alive and answering, the
flight DONE within 0.2 m of T with no collision, every setpoint the SITL accepted finite and
within the GA_* limits, none refused or saturated by the SITL, setpoints every guidance period
in simulated time (largest gap bounded), and the dropped-input counters visible as the
``RX_BAD`` NAMED_VALUE_INT of both and their ``rx dropped`` log lines.
"""

from __future__ import annotations

import math
import random
import re
import socket
import threading
import time
from pathlib import Path

import numpy as np
import yaml

from geoavoid_mav.mavlink.messages import mavlink, new_encoder
from tests.tools.configs import CONFIGS
from tests.tools.net import LOOPBACK
from tests.tools.rig import STALL_TOLERANT

FRAMES_TOTAL = 110_000
FLOOD_FRAMES = 20_000
# The fuzz is paced on the SITL's simulated clock (the time_boot_ms it sends the fuzzer's
# endpoint), not the wall clock: in lockstep the flight runs as fast as the machine lets both
# processes work, so a wall-paced fuzz was a heavier load per simulated second the busier the
# machine, and held them long enough for their wall-clock staleness checks to stop the flight.
# Per simulated second: 10 000 mixed frames, or the flood's 5 000.
STEP_MS = 20  # one burst per step of the lockstep (a LOCAL_POSITION_NED period)
BURST = 200  # mixed frames per step: 10 kHz of simulated time
FLOOD_BURST = 100  # flood frames per step: 5 kHz of simulated time
SEND_ATTEMPTS = 200
# The paper's example 1, then on to the east: a longer flight (lockstep runs faster than real
# time) so that the fuzz falls inside it.
TARGET = (81.0, 15.0)
FLIGHT_TIMEOUT_S = 240.0
NAN = float("nan")
INF = float("inf")
HOSTILE_FLOATS = (NAN, INF, -INF, 1e30, -1e30, 3.4e38, 1e-45)


class Fuzzer:
    """Builds the frames (seeded) and sends them from a thread to two addresses."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOOPBACK, 0))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.stranger.bind((LOOPBACK, 0))
        # non-blocking: on loopback a sender's buffer drains only as the receiver reads, and a
        # stalled receiver must show up as a failed count, not as a hung test
        self.stranger.setblocking(False)
        self.encoders = {
            ids: new_encoder(*ids) for ids in ((1, 1), (1, 50), (42, 1), (255, 77), (7, 158))
        }
        self.sent = {"sitl": 0, "service": 0}
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self._sim_ms = -1
        self.kinds: dict[str, int] = {}
        self.errors = 0

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def sitl_address(self, timeout_s: float) -> tuple[str, int]:
        """The SITL endpoint's address, learnt from its first datagram to the fuzzer."""
        self.sock.settimeout(timeout_s)
        _data, address = self.sock.recvfrom(65535)
        self.sock.setblocking(False)
        return address[0], int(address[1])

    def sim_ms(self) -> int:
        """The SITL's newest time_boot_ms, from the telemetry it sends the fuzzer's endpoint
        (read without waiting; the fuzzer is one of its ground stations)."""
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return self._sim_ms
            for msg in self.parser.parse_buffer(data) or []:
                if (
                    msg.get_type() in ("LOCAL_POSITION_NED", "ATTITUDE")
                    and (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 1)
                ):
                    self._sim_ms = max(self._sim_ms, int(msg.time_boot_ms))

    def _wait_sim(self, t_ms: int, stop: threading.Event) -> bool:
        """Wait until the simulated clock reaches ``t_ms``; False if told to stop."""
        while self.sim_ms() < t_ms:
            if stop.is_set():
                return False
            time.sleep(0.001)
        return not stop.is_set()

    # --- frames

    def _f(self) -> float:
        r = self.rng.random()
        if r < 0.6:
            return self.rng.choice(HOSTILE_FLOATS)
        return self.rng.uniform(-1e6, 1e6)

    def _encoder(self) -> mavlink.MAVLink:
        return self.encoders[self.rng.choice(list(self.encoders))]

    def valid_hostile(self) -> bytes:
        """One well-formed frame with hostile field values (see the module docstring)."""
        e = self._encoder()
        f = self._f
        rng = self.rng
        choice = rng.randrange(8)
        if choice == 0:
            msg = e.local_position_ned_encode(rng.randrange(2**32), f(), f(), f(), f(), f(), f())
        elif choice == 1:
            msg = e.attitude_encode(rng.randrange(2**32), f(), f(), f(), f(), f(), f())
        elif choice == 2:
            distances = [rng.choice((0, 1, 65535, rng.randrange(65536))) for _ in range(72)]
            msg = e.obstacle_distance_encode(
                rng.randrange(2**64), 0, distances, rng.randrange(256),
                rng.randrange(65536), rng.randrange(65536), f(), f(), rng.randrange(256),
            )
        elif choice == 3:
            # no arm / mode / start / abort: commands nobody implements, hostile params
            command = rng.choice((rng.randrange(32000, 40000), 511, 512, 520))
            if command in (511, 512, 520):
                params = [NAN, NAN, f(), f(), f(), f(), f()]
            else:
                params = [f() for _ in range(7)]
            msg = e.command_long_encode(
                1, rng.choice((1, 191, 0)), command, rng.randrange(256), *params
            )
        elif choice == 4:
            name = rng.choice((b"GA_K1", b"GA_V_MAX", b"GA_VZ_MAX", b"GA_W_MAX", b"XX_NONE"))
            msg = e.param_set_encode(1, rng.choice((1, 191)), name, rng.choice(
                (NAN, INF, -INF, 1e30, -1e30)), rng.randrange(1, 11))
        elif choice == 5:
            msg = e.mission_item_int_encode(
                1, rng.choice((1, 191)), rng.randrange(65536), rng.randrange(256),
                rng.randrange(65536), 0, 1, f(), f(), f(), f(),
                rng.randrange(-2**31, 2**31), rng.randrange(-2**31, 2**31), f(), 0,
            )
        elif choice == 6:
            msg = e.mission_request_int_encode(1, rng.choice((1, 191)), rng.randrange(65536), 0)
        else:
            msg = e.mission_ack_encode(1, rng.choice((1, 191)), rng.randrange(256), 0)
        self.kinds[msg.get_type()] = self.kinds.get(msg.get_type(), 0) + 1
        return msg.pack(e)

    def frame(self) -> bytes:
        rng = self.rng
        r = rng.random()
        if r < 0.2:
            self.kinds["garbage"] = self.kinds.get("garbage", 0) + 1
            head = rng.choice((b"", b"\xfd", b"\xfe"))
            return head + rng.randbytes(rng.randrange(1, 300))
        good = self.valid_hostile()
        if r < 0.4:
            self.kinds["truncated"] = self.kinds.get("truncated", 0) + 1
            return good[: rng.randrange(1, len(good))]
        if r < 0.6:
            self.kinds["bad_crc"] = self.kinds.get("bad_crc", 0) + 1
            spot = rng.randrange(10, len(good))
            return good[:spot] + bytes([good[spot] ^ 0xFF]) + good[spot + 1 :]
        return good

    def flood_frame(self) -> bytes:
        e = self.encoders[(42, 1)]
        if self.rng.random() < 0.5:
            msg = e.heartbeat_encode(6, 8, 0, 0, 4)
        else:
            msg = e.attitude_encode(self.rng.randrange(2**32), 0.1, 0.1, 0.1, 0, 0, 0)
        self.kinds["flood"] = self.kinds.get("flood", 0) + 1
        return msg.pack(e)

    # --- sending

    def _send(self, data: bytes, to: str, sitl: tuple[str, int], service: tuple[str, int]) -> None:
        sock, address = (self.sock, sitl) if to == "sitl" else (self.stranger, service)
        for _attempt in range(SEND_ATTEMPTS):
            try:
                sock.sendto(data, address)
            except BlockingIOError:  # the receiver is behind: let it read
                time.sleep(0.001)
                continue
            except OSError:
                break
            self.sent[to] += 1
            return
        self.errors += 1  # that frame is lost; the count says so

    def prepare(self) -> None:
        """Build every frame beforehand (packing costs more than sending)."""
        mixed = FRAMES_TOTAL - FLOOD_FRAMES
        self.mixed = [self.frame() for _ in range(mixed)]
        self.flood = [self.flood_frame() for _ in range(FLOOD_FRAMES)]

    def run(self, sitl: tuple[str, int], service: tuple[str, int], stop: threading.Event) -> None:
        """Half the mixed frames, the flood, then the other half: one burst per simulated
        step, alternately to the SITL and to the service."""
        first = len(self.mixed) // 2
        phases = (
            (self.mixed[:first], BURST),
            (self.flood, FLOOD_BURST),
            (self.mixed[first:], BURST),
        )
        next_ms = self.sim_ms()
        for frames, burst in phases:
            for start in range(0, len(frames), burst):
                if not self._wait_sim(next_ms, stop):
                    return
                next_ms = max(next_ms, self._sim_ms) + STEP_MS
                for i, data in enumerate(frames[start : start + burst], start):
                    self._send(data, "sitl" if i % 2 else "service", sitl, service)

    def close(self) -> None:
        self.sock.close()
        self.stranger.close()


def _counter(lines: list[str], pattern: str) -> dict[str, int]:
    found = [ln for ln in lines if re.search(pattern, ln)]
    assert found, f"no line matching {pattern!r}:\n" + "\n".join(lines[-20:])
    return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", found[-1])}


def test_flight_survives_100k_hostile_frames(rig_factory, tmp_path: Path) -> None:
    world = CONFIGS / "worlds" / "paper_example1.yaml"
    plan = yaml.safe_load((CONFIGS / "missions" / "paper_example1.yaml").read_text())
    plan["waypoints"] = [[0.0, 0.0], [21.0, 15.0], list(TARGET)]
    mission = tmp_path / "long.yaml"
    mission.write_text(yaml.safe_dump(plan))
    rig = rig_factory("px4", world, extra_ground=True, **STALL_TOLERANT)
    # the fuzzer takes the third --out's port (the rig's CLI port, free until now)
    fuzzer = Fuzzer(seed=6)
    fuzzer.sock.close()
    fuzzer.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fuzzer.sock.bind((LOOPBACK, rig.cli_port))
    stop = threading.Event()
    thread: threading.Thread | None = None
    rx_bad: dict[int, list[int]] = {1: [], 191: []}
    try:
        fuzzer.prepare()
        rig.start_up()
        rig.upload(mission)
        sitl_address = fuzzer.sitl_address(30.0)
        thread = threading.Thread(
            target=fuzzer.run, args=(sitl_address, (LOOPBACK, rig.service_port), stop),
            daemon=True,
        )
        t0 = time.monotonic()
        thread.start()
        rig.start()  # the operator's start, sent while the fuzz is on
        deadline = time.monotonic() + FLIGHT_TIMEOUT_S
        final = ""
        sent_before_done = -1
        sent_at_flying = -1
        while time.monotonic() < deadline:
            for msg in rig.pump(0.1):
                if msg.get_type() == "NAMED_VALUE_INT" and msg.name == "RX_BAD":
                    rx_bad.setdefault(msg.get_srcComponent(), []).append(int(msg.value))
            done = [t for _, t in rig.texts if re.search(r"geoavoid: (DONE|STOPPED|STOOD_DOWN)", t)]
            if sent_at_flying < 0 and any(t == "geoavoid: FLYING" for _, t in rig.texts):
                sent_at_flying = sum(fuzzer.sent.values())
            if done and sent_before_done < 0:
                sent_before_done = sum(fuzzer.sent.values())
            if done and not thread.is_alive():
                final = done[0]
                break
        fuzz_wall_s = time.monotonic() - t0
        assert not thread.is_alive(), "the fuzzer did not finish"
        # both still alive and answering after the fuzz
        assert rig.sitl.proc.poll() is None
        assert rig.service.proc.poll() is None
        assert abs(rig.set_param("GA_K1", 0.8) - 0.8) < 1e-6
        assert final == "geoavoid: DONE (arrived)", (final, [t for _, t in rig.texts][-10:])
        stats = rig.stop_service()
        flight = rig.close()
    finally:
        stop.set()
        if thread is not None:
            thread.join(5.0)
        fuzzer.close()

    sent = sum(fuzzer.sent.values())
    assert sent + fuzzer.errors >= FRAMES_TOTAL
    assert sent >= 100_000
    # the fuzz ran during the flight (from the start command on): most of it before the vehicle
    # reached T, a good part of it while FLYING
    assert sent_before_done >= 60_000, sent_before_done
    assert sent_before_done - sent_at_flying >= 20_000, (sent_at_flying, sent_before_done)
    assert stats["phase"] == "DONE"
    assert stats["setpoints_link_down"] == 0

    # the flight: arrived, no collision (truth)
    x = flight.column("x_m")
    y = flight.column("y_m")
    assert math.hypot(x[-1] - TARGET[0], y[-1] - TARGET[1]) <= 0.2
    for oid in ("O1", "O2"):
        ox, oy = flight.truth.obstacle_xy(oid)[0]
        assert float(np.min(np.hypot(x - ox, y - oy))) >= 1.0 + 0.35

    # every setpoint the SITL accepted: finite, within the service's GA_* limits
    t = flight.column("t_s")
    sp_ms = flight.column("sp_time_ms")
    have = sp_ms >= 0
    vx, vy = flight.column("sp_vx_mps")[have], flight.column("sp_vy_mps")[have]
    vz, om = flight.column("sp_vz_mps")[have], flight.column("sp_omega_rad_s")[have]
    for values in (vx, vy, vz, om):
        assert np.all(np.isfinite(values))
    assert float(np.max(np.hypot(vx, vy))) <= 4.0 + 1e-5  # GA_V_MAX
    assert float(np.max(np.abs(vz))) <= 1.0 + 1e-5  # GA_VZ_MAX
    assert float(np.max(np.abs(om))) <= 3.0 + 1e-5  # GA_W_MAX
    sitl_sp = _counter(rig.sitl.lines, r"geoavoid sitl: setpoints refused=")
    assert sitl_sp == {"refused": 0, "saturated": 0}

    # the setpoint stream's rhythm in simulated time while flying: a new stamp every 20 ms
    command = np.asarray(flight.truth.text["command"])
    flying = have & (t >= flight.t_track_s) & (command == "VelocityYawRate")
    stamps = np.unique(sp_ms[flying])
    gaps_ms = np.diff(stamps)
    assert len(stamps) > 500
    # With the shipped 0.2 s lockstep wait a burst parsed on a loaded machine could hold the
    # service past it: then one gap of a few hundred simulated ms. The rig waits 5 s now
    # (STALL_TOLERANT); the margin stays for a stall beyond that.
    late = int(np.count_nonzero(gaps_ms > 40.0))
    assert float(np.median(gaps_ms)) == 20.0
    assert float(np.percentile(gaps_ms, 99)) <= 40.0
    assert late <= 3, late
    assert float(np.max(gaps_ms)) <= 600.0

    # what was dropped is visible: RX_BAD from both, and the log lines
    sitl_rx = _counter(rig.sitl.lines, r"geoavoid sitl: rx dropped ")
    service_rx = stats["rx_dropped"]
    assert sitl_rx["bad_data"] > 1000
    assert sitl_rx["truncated"] > 1000
    assert sitl_rx["spoofed"] > 100
    assert service_rx["bad_data"] > 1000
    assert service_rx["truncated"] > 1000
    assert service_rx["spoofed"] > 100
    assert service_rx["invalid"] > 100
    assert rx_bad[1]
    assert rx_bad[191]
    assert max(rx_bad[1]) > 1000
    assert max(rx_bad[191]) > 1000
    assert any("geoavoid serve: rx dropped" in ln for ln in rig.service.lines)
    speed = sent / fuzz_wall_s
    print(
        f"\nfuzz: {sent} frames sent ({fuzzer.sent}, {fuzzer.errors} send errors) over "
        f"{fuzz_wall_s:.1f} s wall ({speed:.0f}/s), {sent_at_flying} before FLYING, "
        f"{sent_before_done} before DONE, "
        f"kinds {fuzzer.kinds}\n"
        f"SITL dropped {sitl_rx}; service dropped {service_rx}\n"
        f"setpoint gaps (sim ms): median {np.median(gaps_ms):.0f}, p99 "
        f"{np.percentile(gaps_ms, 99):.0f}, max {np.max(gaps_ms):.0f}, {late} over 40 ms; "
        f"RX_BAD last: SITL {rx_bad[1][-1]}, service {rx_bad[191][-1]}"
    )
