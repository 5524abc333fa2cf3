"""``geoavoid sim --model full``: one whole flight of the real stack, scored from the SITL's truth.

What runs (all on 127.0.0.1, free UDP ports picked by the OS):

- ``geoavoid sitl --lockstep --lockstep-pipeline`` (``--speedup 1`` with ``realtime``; see
  sitl.netem.sitl_pace) with the world (its ``seed``
  replaced by ``seed`` when given), ``--out`` to the service's port and to the ground port,
  ``--truth DIR/truth.csv``; its output goes to DIR/sitl.log;
- ``geoavoid serve --connect udpin:127.0.0.1:PORT`` with the default service config and
  ``--rerun save:DIR/flight.rrd`` (the service's own rerun logger; off with ``rrd=False``);
  its output goes to DIR/serve.log;
- this process as the operator on the ground port: the mission is uploaded, read back and its
  ``guidance:`` block set as GA_* parameters by the same code as ``geoavoid mission upload``
  (:func:`geoavoid_mav.ground.transfer.upload_to_vehicle`), then MAV_CMD_MISSION_START is
  sent to component 191 as ``geoavoid mission start`` does.

The flight ends when the service reports DONE, STOPPED or STOOD_DOWN (its STATUSTEXT
``geoavoid: <PHASE>``, routed to the ground by the SITL; should that one datagram be lost,
``HOLD_GRACE_S`` of the autopilot's own hold after FLYING ends it too) or at the time limit:
the flight's ``2 x path length / v_r + 30 s`` of simulated time from the start of tracking (the
kinematic model's limit), with up to ``STARTUP_LIMIT_S`` of simulated time before it for arming and
take-off; a wall-clock guard of ``2 x (both) + 60 s`` catches a stalled stack. At the limit the
service is told to abort (hold) and the flight is scored as it is (not a success). After the
end the autopilot's hold gets ``SETTLE_S`` of simulated time to bring the vehicle to rest (the
truth's last sample is where it stopped: ``reached_target`` needs it still), then the service
and the SITL get SIGTERM (SIGKILL after ``STOP_TIMEOUT_S``).

Where the summary's inputs come from:

- positions, velocities, attitude: the SITL's truth file;
- t_track_start_s and the guidance's mode changes (``guidance AVOID`` ...): the service's
  ``events`` in the stats line it prints on exit (``geoavoid serve: stats {...}``), stamped
  with the autopilot clock, so they are exact and the same in every lockstep run;
- avoidance episodes: an episode runs from a ``guidance AVOID`` or ``ESCAPE`` event to the
  last guidance step (one guidance period) before the next other mode. Its side and the
  sensed obstacle's centre come from the service's NAMED_VALUE_FLOAT telemetry on the ground
  port (``D_t``, ``alpha``, ``beta`` of the governing obstacle, 10 Hz, stamped
  ``time_boot_ms``): side = sign(beta) (beta+ is LEFT, Definition 4), centre = vehicle
  position + D_t (cos psi_mo, sin psi_mo) with psi_mo = psi - alpha (Eq. 17-18), psi the
  direction of the true velocity. An episode with no telemetry sample is attributed to the
  world obstacle nearest the vehicle and takes the side the truth shows. A change of the
  governing obstacle inside one AVOID stretch is not seen (one episode).
- the tracking CPU line on stderr (``tracking CPU: sitl S s, service S s``, for
  bench/bench_fullstack.py): each child's CPU seconds (:func:`process_cpu_s`) between the
  ground hearing ``geoavoid: FLYING`` and ``guidance ARRIVED``/``BLOCKED``;
- wall_time_s: wall time between the ground hearing ``geoavoid: FLYING`` and ``guidance
  ARRIVED``/``BLOCKED`` (or the end); total_wall_time_s: the whole command.

Repeatability: the whole flight is lockstepped (the service answers every LOCAL_POSITION_NED,
with GA_PHASE outside the setpoint stream; the SITL waits up to LOCKSTEP_TIMEOUT_S of wall time
for each answer, so machine load does not change it; pipelined: it simulates each period while
the service answers the position before it, and an answer takes effect one period after the
position it answers, docs/sitl.md) and the service begins the mission on a
whole second of autopilot time (``start_align_ms``), where every SITL schedule repeats. The
truth is scored up to SETTLE_S after the service's terminal phase (:func:`settled_truth`, not up
to the wall-clock moment the SITL is stopped). Two runs with the same seed give the same
summary.json in every field but wall_time_s and total_wall_time_s, exactly (docs/service.md).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import numpy as np
import yaml

from geoavoid_mav.errors import ConfigError, FlightError, LinkError, ProtocolError
from geoavoid_mav.files import load_world
from geoavoid_mav.ground.control import ABORT, START
from geoavoid_mav.ground.link import open_ground_link
from geoavoid_mav.ground.transfer import load_for_upload, upload_to_vehicle
from geoavoid_mav.guidance import GuidanceParams, Mode, Side
from geoavoid_mav.mavlink.commands import OPERATOR_POLICY, run_command
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.mavlink.messages import SERVICE_COMPONENT_ID, mavlink
from geoavoid_mav.mavlink.profiles import AutopilotProfile
from geoavoid_mav.service.config import default_config_path, load_service_config
from geoavoid_mav.service.params import GUIDANCE_FIELDS
from geoavoid_mav.sim.kinematic import KinematicScenario
from geoavoid_mav.sim.record import SERIES_NAMES, EpisodeRecord, FlightRecord, StopCause
from geoavoid_mav.sim.run import DEFAULT_GUIDANCE, guidance_base, scenario_from_files
from geoavoid_mav.sim.summary import Summary, score_flight, write_summary
from geoavoid_mav.util.atomic import write_text_atomic
from geoavoid_mav.util.net import LOOPBACK, free_udp_ports
from sitl.netem import LinkFaults, Relay, faults_report, sitl_pace
from sitl.world import obstacle_points, world_items

AUTOPILOTS = ("px4", "ardupilot")
START_TIMEOUT_S = 60.0  # wall: two interpreters starting on a loaded 2-core machine
STARTUP_LIMIT_S = 120.0  # simulated: mission start to tracking (arming, take-off, mode)
STOP_TIMEOUT_S = 5.0
#: The service's exit is waited for longer: a SIGKILL loses its stats line, and with it the
#: flight's events and final phase (it exits within SHUTDOWN_GRACE_S plus its interpreter's
#: teardown, which a loaded machine can stretch past STOP_TIMEOUT_S).
SERVICE_STOP_TIMEOUT_S = 20.0
LOCKSTEP_TIMEOUT_S = 2.0
#: The service begins the mission on a whole second of autopilot time, where every SITL
#: schedule repeats (docs/service.md, start alignment): the flight is a function of the clock.
SIM_START_ALIGN_MS = 1000
SETTLE_S = 3.0  # autopilot time the hold gets to stop the vehicle after DONE / STOPPED
SETTLE_WALL_S = 10.0
#: autopilot time in hold after FLYING with no terminal STATUSTEXT heard; above a HELD
#: flight's GA_RESUME_T (3 s) plus a cut's length, so a service that says STOPPED when the link
#: returns is heard (docs/reliability.md)
HOLD_GRACE_S = 10.0
SERVICE_READY_TEXT = "geoavoid: autopilot link up"
TERMINAL_RE = re.compile(r"^geoavoid: (DONE|STOPPED|STOOD_DOWN)\b")
FLYING_TEXT = "geoavoid: FLYING"
STOP_TEXT_RE = re.compile(r"^geoavoid: guidance (ARRIVED|BLOCKED)\b")
STATS_PREFIX = "geoavoid serve: stats "
SIM_TELEMETRY_HZ = 10.0  # GA_TLM_HZ of a simulated flight (the scorer's telemetry rate)
START_ATTEMPTS = 20  # MISSION_START refused while the service waits for fresh positions
GUIDANCE_PERIOD_S = 0.02  # the service's default 50 Hz: one guidance step

_GUIDANCE_EVENT = re.compile(r"^guidance ([A-Z]+)$")
_AVOIDING = {"AVOID", "ESCAPE"}
#: The service has started the mission: a phase past IDLE, or a retry refused in one.
_STARTED_RE = re.compile(
    r"^geoavoid: (start refused in )?(LOADING|ENTERING_MODE|ARMING|TAKING_OFF|"
    r"ENTERING_OFFBOARD|FLYING)\b"
)


@dataclass(frozen=True)
class FullStackOptions:
    """One full-stack flight.

    mission_path / world_path: the files. out_dir: DIR (created). autopilot: px4 | ardupilot.
    seed: replaces the world's ``seed`` (None keeps it). rrd: write DIR/flight.rrd. realtime:
    the SITL paced 1:1 by the wall clock instead of lockstep. report: write DIR/report.png.
    """

    mission_path: Path
    world_path: Path
    out_dir: Path
    autopilot: str = "px4"
    seed: int | None = None
    rrd: bool = True
    realtime: bool = False
    report: bool = True
    # A fault-injecting relay between the SITL and the service (sitl/netem.py); None: direct.
    link_faults: LinkFaults | None = None
    # The guidance parameter set the service flies (GUIDANCE_SETS of geoavoid_mav.sim.run).
    guidance: str = DEFAULT_GUIDANCE


@dataclass
class GroundLog:
    """What the operator's ground link heard from the service (component 191).

    texts: (wall s, text) of each STATUSTEXT. named: (time_boot_ms, name, value) of each
    NAMED_VALUE_FLOAT. last_t_ms: the newest autopilot LOCAL_POSITION_NED time_boot_ms.
    """

    texts: list[tuple[float, str]] = field(default_factory=list)
    named: list[tuple[int, str, float]] = field(default_factory=list)
    last_t_ms: int = -1
    autopilot_heartbeat: mavlink.MAVLink_message | None = None
    service_heard: bool = False

    def take(self, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        if msg.get_srcComponent() == 1:
            if kind == "LOCAL_POSITION_NED":
                self.last_t_ms = int(msg.time_boot_ms)
            elif kind == "HEARTBEAT":
                self.autopilot_heartbeat = msg
            return
        if msg.get_srcComponent() != SERVICE_COMPONENT_ID:
            return
        if kind == "HEARTBEAT":
            self.service_heard = True
        elif kind == "STATUSTEXT":
            self.texts.append((time.monotonic(), str(msg.text)))
        elif kind == "NAMED_VALUE_FLOAT":
            self.named.append((int(msg.time_boot_ms), str(msg.name), float(msg.value)))

    def first_text(self, pattern: re.Pattern[str] | str) -> tuple[float, str] | None:
        regex = re.compile(pattern) if isinstance(pattern, str) else pattern
        for wall, text in self.texts:
            if regex.search(text):
                return wall, text
        return None


@dataclass(frozen=True)
class FullStackResult:
    """What one full-stack flight produced (``scenario`` as the kinematic model's, so the demo
    prints one table for both)."""

    summary: Summary
    record: FlightRecord
    scenario: KinematicScenario
    summary_path: Path
    report_path: Path | None
    rrd_path: Path | None
    stats: dict[str, Any]
    #: summary.json's additive fields over a faulty link (sitl.netem.faults_report), else {}
    extras: dict[str, Any] = field(default_factory=dict)


def process_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a running process (Linux /proc), NaN when unknown.

    For speed figures on a shared machine: CPU time is what an idle one would show."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text(encoding="ascii")
        fields = stat[stat.rindex(")") + 2 :].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return math.nan


class _Child:
    """A subprocess with its output in a log file; :meth:`stop` is SIGTERM, then SIGKILL."""

    def __init__(self, argv: Sequence[str], log_path: Path) -> None:
        self.argv = list(argv)
        self.log_path = log_path
        self._log: IO[str] = log_path.open("w", encoding="utf-8")
        env = dict(os.environ)
        env["PYTHONUNBUFFERED"] = "1"
        self.proc = subprocess.Popen(
            self.argv,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,  # a Ctrl-C of the sim does not hit the children first
        )

    def alive(self) -> bool:
        return self.proc.poll() is None

    def tail(self, lines: int = 15) -> str:
        self._log.flush()
        text = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        return "\n".join(text[-lines:])

    def terminate(self) -> None:
        """SIGTERM, without waiting (:meth:`stop` waits)."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(signal.SIGTERM)

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> int:
        if self.proc.poll() is None:
            self.terminate()
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    self.proc.kill()
                self.proc.wait(timeout=timeout_s)
        self._log.close()
        return int(self.proc.returncode)


def _service_config_for(out: Path, guidance: str = DEFAULT_GUIDANCE) -> list[str]:
    """``--config DIR/service.yaml``: the default config with ``start_align_ms`` =
    SIM_START_ALIGN_MS (a lossy link needs nothing else: the service judges the link by all
    its traffic, not by the 1 Hz HEARTBEAT alone, docs/reliability.md), and the GA_* defaults
    of the ``guidance`` set (:func:`service_guidance_fields`)."""
    base = default_config_path()
    overrides = {
        "start_align_ms": SIM_START_ALIGN_MS,
        "lockstep_answer": True,  # the SITL runs in lockstep
    }
    data = yaml.safe_load(base.read_text(encoding="utf-8")) if base.is_file() else {}
    # The scorer samples the episodes' side and sensed centre from the telemetry: 10 Hz.
    data = data or {}
    data["guidance"] = {
        **(data.get("guidance") or {}),
        **service_guidance_fields(guidance),
        "tlm_hz": SIM_TELEMETRY_HZ,
    }
    path = out / "service.yaml"
    write_text_atomic(path, yaml.safe_dump({**(data or {}), **overrides}, sort_keys=False))
    return ["--config", str(path)]


def _geoavoid_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "geoavoid_mav", *args]


def flight_time_limit_s(scenario: KinematicScenario) -> float:
    """The flight's limit from the start of tracking (the kinematic model's rule)."""
    return 2.0 * scenario.reference.length_m / scenario.params.v_ref_mps + 30.0


def service_guidance_fields(guidance: str = DEFAULT_GUIDANCE) -> dict[str, float]:
    """The service config's ``guidance:`` values that make the service fly the set
    ``guidance``: none for ``default``; for ``paper`` every GA_* guidance field at
    GuidanceParams.paper()'s value. The service builds its parameters as
    ``GuidanceParams.defaults(**GA_*)``, so a field of paper() with no GA_* parameter
    (``lead_max_m``: the paper's unbounded lead) keeps the service's default there."""
    if guidance == DEFAULT_GUIDANCE:
        return {}
    base = guidance_base(guidance)
    return {name: float(getattr(base, name)) for name in sorted(GUIDANCE_FIELDS)}


def service_params(guidance: str = DEFAULT_GUIDANCE) -> GuidanceParams:
    """The GuidanceParams the service flies: configs/service.yaml's guidance block, with the
    set ``guidance`` over it (:func:`service_guidance_fields`)."""
    path = default_config_path()
    overrides = load_service_config(path).guidance if path.is_file() else {}
    fields = {k: v for k, v in overrides.items() if _is_field(k)}
    return GuidanceParams.defaults(**{**fields, **service_guidance_fields(guidance)})


def _is_field(name: str) -> bool:
    return name in GuidanceParams.__dataclass_fields__


def seeded_world(world_path: Path, seed: int | None, directory: Path) -> Path:
    """The world file to give the SITL: the original, or a copy with ``seed`` replaced."""
    if seed is None:
        return world_path
    data = yaml.safe_load(world_path.read_text(encoding="utf-8"))
    data["seed"] = int(seed)
    copy = directory / "world.yaml"
    copy.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    load_world(copy)  # the copy must still be a valid world (it is the same plus a seed)
    return copy


class _Flight:
    """The running stack and the operator's link (see the module docstring)."""

    def __init__(self, options: FullStackOptions, world_for_sitl: Path) -> None:
        self.options = options
        out = options.out_dir
        service_port, ground_port = free_udp_ports(2)
        self.truth_path = out / "truth.csv"
        self.rrd_path = out / "flight.rrd" if options.rrd else None
        if self.rrd_path is not None and self.rrd_path.exists():
            self.rrd_path.unlink()
        self.log = GroundLog()
        self.cpu_at_track: tuple[float, float] | None = None  # (SITL, service) CPU seconds
        self.cpu_at_stop: tuple[float, float] | None = None
        self.profile: AutopilotProfile | None = None
        # Bound before the SITL starts, so nothing it sends to the ground port is lost.
        self.link: MavlinkLink = open_ground_link(f"udpin:{LOOPBACK}:{ground_port}")
        faults = options.link_faults
        self.relay = Relay(service_port, faults).start() if faults is not None else None
        service_out = (
            self.relay.vehicle_url if self.relay is not None
            else f"udpout:{LOOPBACK}:{service_port}"
        )
        serve = ["serve", "--connect", f"udpin:{LOOPBACK}:{service_port}"]
        serve += _service_config_for(out, options.guidance)
        serve += ["--log-dir", str(out)]  # the flight record: DIR/service.tlog
        if self.rrd_path is not None:
            serve += ["--rerun", f"save:{self.rrd_path}"]
        self.service = _Child(_geoavoid_argv(*serve), out / "serve.log")
        # A loaded machine must not change a lockstep flight: the SITL waits up to
        # LOCKSTEP_TIMEOUT_S of wall time for each setpoint before it advances without one.
        pace = sitl_pace(faults, options.realtime, LOCKSTEP_TIMEOUT_S)
        self.sitl = _Child(
            _geoavoid_argv(
                "sitl", *pace, "--autopilot", options.autopilot, "--world", str(world_for_sitl),
                "--out", f"udpout:{LOOPBACK}:{ground_port}",
                "--out", service_out,
                "--truth", str(self.truth_path),
            ),
            out / "sitl.log",
        )

    def _check_children(self) -> None:
        for name, child in (("geoavoid sitl", self.sitl), ("geoavoid serve", self.service)):
            if not child.alive():
                raise FlightError(
                    f"{name} exited early (rc={child.proc.returncode}); "
                    f"{child.log_path}:\n{child.tail()}"
                )

    def pump(self, timeout_s: float) -> None:
        for msg in self.link.recv(timeout_s):
            self.log.take(msg)
        self._sample_cpu()
        now = time.monotonic()
        if self.link.heartbeat_due(now):
            self.link.send_heartbeat(now)

    def _sample_cpu(self) -> None:
        """The children's CPU seconds when tracking starts and when it stops (as heard)."""
        if self.cpu_at_track is None:
            if self.log.first_text(re.escape(FLYING_TEXT)) is not None:
                self.cpu_at_track = self._cpu_now()
        elif self.cpu_at_stop is None and self.log.first_text(STOP_TEXT_RE) is not None:
            self.cpu_at_stop = self._cpu_now()

    def _cpu_now(self) -> tuple[float, float]:
        return process_cpu_s(self.sitl.proc.pid), process_cpu_s(self.service.proc.pid)

    def tracking_cpu_s(self) -> tuple[float, float] | None:
        """(SITL, service) CPU seconds between ``geoavoid: FLYING`` and ARRIVED/BLOCKED as
        heard on the ground, or None (not both heard, or no /proc)."""
        if self.cpu_at_track is None or self.cpu_at_stop is None:
            return None
        sitl_s, service_s = (b - a for a, b in zip(self.cpu_at_track, self.cpu_at_stop,
                                                   strict=True))
        return None if math.isnan(sitl_s + service_s) else (sitl_s, service_s)

    def wait_ready(self) -> None:
        """Autopilot heartbeat, then the service's: its 1 Hz HEARTBEAT or its 'autopilot link
        up' STATUSTEXT (a single datagram may be lost; the heartbeat repeats). Exit 3 if not."""
        try:
            info = self.link.wait_heartbeat(START_TIMEOUT_S)
        except LinkError:
            self._check_children()
            raise
        self.profile = info.profile
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (
            self.log.service_heard or self.log.first_text(re.escape(SERVICE_READY_TEXT))
        ):
            self._check_children()
            if time.monotonic() > deadline:
                raise LinkError(
                    f"the service (component {SERVICE_COMPONENT_ID}) was not heard within "
                    f"{START_TIMEOUT_S:g} s"
                )
            self.pump(0.1)

    def _service_target(self) -> tuple[int, int]:
        """The service: component 191 of the vehicle's system."""
        return (self.link.target_system, SERVICE_COMPONENT_ID)

    def start_mission(self) -> None:
        """MAV_CMD_MISSION_START to component 191, retried while it is temporarily refused."""
        command_id, params = START
        for _attempt in range(START_ATTEMPTS):
            pending = run_command(
                self.link, command_id, params, target=self._service_target(), check=False,
                on_message=self.log.take, policy=OPERATOR_POLICY,  # the operator CLI's resends
            )
            if pending.accepted or self.log.first_text(_STARTED_RE) is not None:
                return  # over a lossy link the ACCEPTED may be lost and a retry refused
            # Over the faulty link no ACK at all (TIMEOUT) is a loss to retry, not a refusal.
            retry = {"TEMPORARILY_REJECTED"} | ({"TIMEOUT"} if self.relay is not None else set())
            if pending.result is not None and pending.result.name not in retry:
                raise FlightError(
                    f"MAV_CMD_MISSION_START refused: MAV_RESULT_{pending.result.name}"
                )
            self.pump(0.25)
        raise FlightError(f"MAV_CMD_MISSION_START refused {START_ATTEMPTS} times")

    def fly(self, flight_limit_s: float) -> bool:
        """Wait for a terminal phase; False when the time limit ran out (then abort)."""
        t_start_ms = self.log.last_t_ms
        wall_limit = 2.0 * (STARTUP_LIMIT_S + flight_limit_s) + 60.0
        wall_deadline = time.monotonic() + wall_limit
        track_t_ms: int | None = None
        hold_since_ms: int | None = None
        while True:
            self.pump(0.1)
            if any(TERMINAL_RE.search(text) for _, text in self.log.texts):
                self._settle()
                return True
            self._check_children()
            t_ms = self.log.last_t_ms
            if track_t_ms is None and self.log.first_text(re.escape(FLYING_TEXT)) is not None:
                track_t_ms = t_ms
            # Should the terminal STATUSTEXT be lost, the autopilot's own hold after FLYING
            # (the service hands over to it at the end) ends the wait after HOLD_GRACE_S.
            beat = self.log.autopilot_heartbeat
            holding = (
                track_t_ms is not None
                and beat is not None
                and self.profile is not None
                and self.profile.is_hold(beat)
            )
            if not holding:
                hold_since_ms = None
            elif hold_since_ms is None:
                hold_since_ms = t_ms
            if hold_since_ms is not None and (t_ms - hold_since_ms) / 1e3 >= HOLD_GRACE_S:
                return True
            over_sim = (
                (t_ms - t_start_ms) / 1e3 > STARTUP_LIMIT_S
                if track_t_ms is None
                else (t_ms - track_t_ms) / 1e3 > flight_limit_s
            )
            if over_sim or time.monotonic() > wall_deadline:
                self._abort()
                return False

    def _settle(self) -> None:
        """Let the autopilot's hold bring the vehicle to rest (SETTLE_S of autopilot time, at
        most SETTLE_WALL_S of wall time): the truth's last sample is where it stopped."""
        t_end_ms = self.log.last_t_ms + int(SETTLE_S * 1e3)
        deadline = time.monotonic() + SETTLE_WALL_S
        while self.log.last_t_ms < t_end_ms and time.monotonic() < deadline:
            self._check_children()
            self.pump(0.05)

    def _abort(self) -> None:
        command_id, params = ABORT
        with contextlib.suppress(LinkError):
            run_command(
                self.link, command_id, params, target=self._service_target(), check=False,
                on_message=self.log.take,
            )
        deadline = time.monotonic() + STOP_TIMEOUT_S
        while time.monotonic() < deadline:
            if any(TERMINAL_RE.search(text) for _, text in self.log.texts):
                self._settle()
                return
            self.pump(0.1)

    def close(self) -> dict[str, Any]:
        """Stop the service (its stats line is read) and the SITL; close the link. Both get
        SIGTERM at once: the flight is over and each takes a tenth of a second or more to exit
        (the SITL's lockstep wait notices within sitl.autopilot.runner.STOP_POLL_S)."""
        self.service.terminate()
        self.sitl.terminate()
        try:
            self.service.stop(SERVICE_STOP_TIMEOUT_S)
        finally:
            self.sitl.stop()
            self.link.close()
            if self.relay is not None:
                self.relay.stop()
        stats: dict[str, Any] = {}
        for line in self.service.log_path.read_text(encoding="utf-8").splitlines():
            if line.startswith(STATS_PREFIX):
                stats = json.loads(line[len(STATS_PREFIX) :])
        return stats


_TERMINAL_PHASES = ("DONE", "STOPPED", "STOOD_DOWN")


def settled_truth(truth: Any, stats: dict[str, Any]) -> Any:
    """The truth up to SETTLE_S of autopilot time after the service's first terminal phase.

    The SITL runs on until the orchestrator stops it, a wall-clock-dependent moment; scoring
    the rows up to a time of the service's own (autopilot) clock keeps the summary the same in
    every lockstep run. Unchanged when no terminal phase is known."""
    ends = [float(t) for t, text in stats.get("events", []) if str(text) in _TERMINAL_PHASES]
    if not ends:
        return truth
    keep = truth.columns["t_s"] <= ends[0] + SETTLE_S + 1e-9
    if bool(keep.all()) or not bool(keep.any()):
        return truth
    return replace(
        truth,
        columns={k: v[keep] for k, v in truth.columns.items()},
        text={k: tuple(x for x, ok in zip(v, keep, strict=True) if ok)
              for k, v in truth.text.items()},
    )


def _mode_events(stats: dict[str, Any]) -> list[tuple[float, str]]:
    out: list[tuple[float, str]] = []
    for t_s, text in stats.get("events", []):
        match = _GUIDANCE_EVENT.match(str(text))
        if match and match.group(1) in Mode.__members__:
            out.append((float(t_s), match.group(1)))
    return out


def _mode_series(t_s: np.ndarray, t0: float, events: list[tuple[float, str]]) -> np.ndarray:
    """Guidance Mode per truth sample (-1 before tracking), from the service's mode events."""
    mode = np.full(t_s.shape, -1, dtype=np.int8)
    if math.isfinite(t0):
        mode[t_s >= t0] = int(Mode.TRACK)
    for t_event, name in events:
        mode[t_s >= t_event] = int(Mode[name])
    return mode


def _named_arrays(named: list[tuple[int, str, float]]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    by_name: dict[str, tuple[list[float], list[float]]] = {}
    for t_ms, name, value in named:
        times, values = by_name.setdefault(name, ([], []))
        times.append(t_ms / 1e3)
        values.append(value)
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, (times, values) in by_name.items():
        order = np.argsort(np.asarray(times), kind="stable")
        out[name] = (np.asarray(times)[order], np.asarray(values)[order])
    return out


def _hold(t_s: np.ndarray, samples: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """Telemetry held from each sample to the next, onto the truth's times (0 before)."""
    if samples is None or samples[0].size == 0:
        return np.zeros(t_s.shape)
    times, values = samples
    k = np.searchsorted(times, t_s, side="right") - 1
    return np.where(k >= 0, values[np.clip(k, 0, None)], 0.0)


def _episodes(
    events: list[tuple[float, str]],
    named: dict[str, tuple[np.ndarray, np.ndarray]],
    t: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    vx: np.ndarray,
    vy: np.ndarray,
    obstacles: Sequence[Any],
    t_track_start_s: float = 0.0,
) -> tuple[EpisodeRecord, ...]:
    """Avoidance episodes from the mode events and the telemetry (module docstring)."""
    spans: list[tuple[float, float]] = []
    open_at: float | None = None
    for t_event, name in events:
        if name in _AVOIDING and open_at is None:
            open_at = t_event
        elif name not in _AVOIDING and open_at is not None:
            spans.append((open_at, max(open_at, t_event - GUIDANCE_PERIOD_S)))
            open_at = None
    if open_at is not None:
        spans.append((open_at, float(t[-1])))
    d_t = named.get("D_t")
    alpha = named.get("alpha")
    beta = named.get("beta")
    out: list[EpisodeRecord] = []
    for t0, t1 in spans:
        sample = None
        if d_t is not None:
            inside = np.flatnonzero((d_t[0] >= t0) & (d_t[0] <= t1 + 1e-9) & (d_t[1] > 0.0))
            if inside.size:
                sample = int(inside[0])
        k = min(int(np.searchsorted(t, t0)), t.size - 1)
        if sample is not None and d_t is not None and alpha is not None and beta is not None:
            ts = d_t[0][sample]
            j = min(int(np.searchsorted(t, ts)), t.size - 1)
            a = float(np.interp(ts, alpha[0], alpha[1]))
            b = float(np.interp(ts, beta[0], beta[1]))
            psi = math.atan2(float(vy[j]), float(vx[j]))
            psi_mo = psi - a  # Eq. (17)
            dist = float(d_t[1][sample])
            sensed = (float(x[j]) + dist * math.cos(psi_mo), float(y[j]) + dist * math.sin(psi_mo))
            side = Side.LEFT if b > 0.0 else Side.RIGHT
        else:
            sensed = (float(x[k]), float(y[k]))
            side = _truth_side(x, y, vx, vy, k, obstacles, t0 - t_track_start_s)
        out.append(EpisodeRecord(sensed, side, t0, t1))
    return tuple(out)


def _truth_side(
    x: np.ndarray, y: np.ndarray, vx: np.ndarray, vy: np.ndarray, k: int,
    obstacles: Sequence[Any], t_world_s: float,
) -> Side:
    if not obstacles:
        return Side.NONE
    # Where each obstacle was (world time: since tracking started, sitl.world.motion).
    centres = obstacle_points(world_items(obstacles), max(t_world_s, 0.0), x[k], y[k])
    ox, oy = min(centres, key=lambda c: math.hypot(c[0] - x[k], c[1] - y[k]))
    cross = vx[k] * (oy - y[k]) - vy[k] * (ox - x[k])
    return Side.LEFT if cross < 0.0 else Side.RIGHT


def build_record(
    truth: Any,
    stats: dict[str, Any],
    named: list[tuple[int, str, float]],
    target_xy_m: tuple[float, float],
    obstacles: Sequence[Any],
) -> FlightRecord:
    """The FlightRecord of a full-stack flight: truth, service events and telemetry."""
    cols = truth.columns
    t = cols["t_s"]
    x, y = cols["x_m"], cols["y_m"]
    vx, vy = cols["vx_mps"], cols["vy_mps"]
    t0 = float(stats.get("tracking_start_t_s") or math.nan)
    events = _mode_events(stats)
    t_stop: float | None = None
    cause = StopCause.TIMEOUT
    for t_event, name in events:
        if name in ("ARRIVED", "BLOCKED"):
            t_stop = t_event
            cause = StopCause.ARRIVED if name == "ARRIVED" else StopCause.BLOCKED
            break
    if not math.isfinite(t0):
        # Tracking never started: score the whole record (it is no success anyway).
        t0 = float(t[0])
    arrays = _named_arrays(named)
    series = {name: np.zeros(t.shape) for name in SERIES_NAMES}
    for series_name, telemetry_name in (
        ("e1_m", "e1"), ("e2_m", "e2"), ("e3_rad", "e3"), ("d_m", "D_t"),
        ("alpha_rad", "alpha"), ("beta_rad", "beta"), ("e_rad", "e"),
    ):
        series[series_name] = _hold(t, arrays.get(telemetry_name))
    series["speed_mps"] = np.hypot(vx, vy)
    series["omega_rad_s"] = cols["omega_rad_s"]
    mode = _mode_series(t, t0, events)
    series["avoid_law"] = (mode == int(Mode.AVOID)).astype(np.float64)
    return FlightRecord(
        t_s=t, x_m=x, y_m=y, vx_mps=vx, vy_mps=vy, psi_rad=cols["psi_rad"], mode=mode,
        t_track_start_s=t0, t_stop_s=t_stop, target_xy_m=target_xy_m,
        episodes=_episodes(events, arrays, t, x, y, vx, vy, obstacles, t0),
        stop_cause=cause, series=series,
    )


#: Whole-upload attempts over a lossy link: each exchange of the upload retries a few times,
#: but 36 % of round trips are lost at 20 % loss each way, so one run of retries can run out.
LOSSY_UPLOAD_ATTEMPTS = 6


def _upload(flight: _Flight, mission: Any, params: Any) -> None:
    """upload_to_vehicle, tried again from the start over a faulty link (idempotent: the
    mission is replaced, the parameters set to the same values)."""
    attempts = LOSSY_UPLOAD_ATTEMPTS if flight.relay is not None else 1
    for attempt in range(attempts):
        try:
            upload_to_vehicle(flight.link, mission, params, on_message=flight.log.take)
            return
        except (LinkError, ProtocolError):
            if attempt + 1 == attempts:
                raise
            _say(f"upload failed over the faulty link; attempt {attempt + 2} of {attempts}")


def _preload_report() -> threading.Thread:
    """Import matplotlib for report.png in a background thread while the vehicle flies.

    The import is ~0.7 s of CPU that would otherwise come after the flight, on the command's
    critical path; during a lockstep flight the SITL and the service leave part of the
    second core idle (they take turns within each period), and this process only waits for
    datagrams. The Agg backend is chosen before pyplot's import, as write_report does."""

    def load() -> None:
        with contextlib.suppress(ImportError):  # no ``plot`` extra: write_report says so
            import matplotlib  # noqa: PLC0415 - optional and heavy: only for the report

            matplotlib.use("Agg")
            import matplotlib.pyplot  # noqa: PLC0415

            import geoavoid_mav.sim.report  # noqa: F401, PLC0415

    thread = threading.Thread(target=load, name="report-preload", daemon=True)
    thread.start()
    return thread


def _say(text: str) -> None:
    """Progress of a full-stack run on stderr (stdout carries summary.json)."""
    print(f"geoavoid sim: {text}", file=sys.stderr, flush=True)


def run_fullstack(
    options: FullStackOptions, *, t_command_start: float | None = None
) -> FullStackResult:
    """Fly, score, write DIR/summary.json (and report.png, flight.rrd). Raises ConfigError for
    bad files (before anything starts), LinkError when the stack is not heard in time."""
    started = time.monotonic() if t_command_start is None else t_command_start
    if options.autopilot not in AUTOPILOTS:
        raise ConfigError(f"--autopilot: expected one of {', '.join(AUTOPILOTS)}")
    mission, params = load_for_upload(options.mission_path)
    world = load_world(options.world_path)
    mission.reference_path(world.home)  # the path must be buildable in this world's frame
    scenario = scenario_from_files(mission, world, service_params(options.guidance))
    limit_s = flight_time_limit_s(scenario)
    out = options.out_dir
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="geoavoid-sim-") as scratch:
        world_for_sitl = seeded_world(options.world_path, options.seed, Path(scratch))
        flight = _Flight(options, world_for_sitl)
        wall_track = wall_stop = math.nan
        preload: threading.Thread | None = None
        try:
            flight.wait_ready()
            _say(f"SITL ({options.autopilot}) and service up; uploading {mission.name}")
            _upload(flight, mission, params)
            flight.start_mission()
            _say(f"mission started; flying (time limit {limit_s:.0f} s from tracking start)")
            preload = _preload_report() if options.report else None
            finished = flight.fly(limit_s)
            _say("service done" if finished else "time limit: aborted")
            flying = flight.log.first_text(re.escape(FLYING_TEXT))
            stopping = flight.log.first_text(STOP_TEXT_RE)
            wall_track = flying[0] if flying else math.nan
            if flying is None and flight.relay is not None:  # the text lost after the relay
                wall_track = flight.relay.track_start_wall_s or math.nan
            wall_stop = stopping[0] if stopping else time.monotonic()
            cpu = flight.tracking_cpu_s()
            if cpu is not None:
                _say(f"tracking CPU: sitl {cpu[0]:.3f} s, service {cpu[1]:.3f} s")
        finally:
            stats = flight.close()
    from sitl.autopilot.truth import read_truth  # noqa: PLC0415 - the SITL package is heavy

    truth = read_truth(flight.truth_path)
    if len(truth) == 0:
        raise FlightError(f"{flight.truth_path}: the SITL wrote no truth rows")
    truth = settled_truth(truth, stats)
    record = build_record(
        truth, stats, flight.log.named, scenario.target_xy_m, scenario.obstacles
    )
    wall = wall_stop - wall_track if math.isfinite(wall_track) else 0.0
    summary = score_flight(
        record,
        scenario.obstacles,
        mission.name,
        vehicle_radius_m=scenario.params.r_mc_m,
        autopilot=options.autopilot,
        wall_time_s=wall,
        total_wall_time_s=0.0,
        time_limit_s=limit_s,
    )
    report_path = None
    if options.report:
        if preload is not None:
            preload.join()  # an import of the same modules would wait for it anyway
        from geoavoid_mav.sim.report import write_report  # noqa: PLC0415 - matplotlib is heavy

        report_path = write_report(
            out / "report.png", record, scenario, truth=truth, title=f"{mission.name} "
            f"({options.autopilot}, full stack)",
        )
    summary = summary.with_total_wall_time(time.monotonic() - started)
    path = write_summary(summary, out)
    extras = faults_report(flight.relay, stats) if flight.relay is not None else {}
    if extras:  # additive fields after the contract's, the file replaced atomically
        write_text_atomic(path, json.dumps({**summary.to_dict(), **extras}, indent=2) + "\n")
    rrd = flight.rrd_path if flight.rrd_path is not None and flight.rrd_path.exists() else None
    return FullStackResult(summary, record, scenario, path, report_path, rrd, stats, extras)
