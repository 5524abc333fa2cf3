"""Reviewing a flight from its .tlog: replay through the service, and the Figure-7 report.

:func:`replay_flight` rebuilds the service (the same :func:`~geoavoid_mav.service.app.build_service`
as ``geoavoid serve``, with a :class:`ReplayLink` that sends nothing) and feeds it every frame
the service received, in order, with the log's stamps as its wall clock; what it would send is
kept. The outer loop's per-message work is repeated (handle, the guidance-rate timer, command
resends, the rate check), so the service runs the same code on the same inputs.

Agreement is judged on the answers: the SET_POSITION_TARGET_LOCAL_NED stamped with the
time_boot_ms of a received LOCAL_POSITION_NED (the setpoint of each guidance tick). The log
holds them as float32 (the wire), so the replayed values are rounded the same way and must be
equal; any difference, or an answer one side has and the other lacks, is a disagreement. Same
code, config and parameters give the same setpoints; a changed gain or a changed law does not,
so a log from the field becomes a regression test.

:func:`review_report` uses the replay for what the wire does not say directly (the mission's
path as the service built it, its parameters, its events, and the obstacles as its perception
saw them) and the logged LOCAL_POSITION_NED / ATTITUDE as the track, then scores and draws with
the simulator's scorer and report (:mod:`geoavoid_mav.sim.summary`, :mod:`geoavoid_mav.sim.report`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.frames import enu_from_ned, omega_enu_from_yawrate_ned, psi_enu_from_yaw_ned
from geoavoid_mav.mavlink.link import LinkStats
from geoavoid_mav.mavlink.messages import SERVICE_COMPONENT_ID, SYSTEM_ID
from geoavoid_mav.mavlink.mission_items import f32
from geoavoid_mav.mavlink.typed import (
    Attitude,
    LocalPositionNed,
    Message,
    SetPositionTargetLocalNed,
)
from geoavoid_mav.service.config import ServiceConfig
from geoavoid_mav.sim.kinematic import WorldObstacle
from geoavoid_mav.tlog import TlogRecord, read_tlog

if TYPE_CHECKING:
    from geoavoid_mav.guidance import Obstacles
    from geoavoid_mav.service.runner import Service

#: the fields compared, in the order a disagreement names them
SETPOINT_FIELDS: tuple[str, ...] = ("vx", "vy", "vz", "yaw_rate")
PERCEIVED_SAMPLE_S = 0.2  # autopilot s between samples of the perceived obstacles
PERCEIVED_MERGE_M = 1.0  # sensed centres closer than this (plus the radius) are one obstacle
PERCEIVED_MIN_SAMPLES = 3  # an obstacle seen fewer times is a glimpse, not reported
DISAGREEMENTS_KEPT = 20


@dataclass(frozen=True)
class Setpoint:
    """One velocity setpoint as on the wire (NED m/s, rad/s; float32 values)."""

    time_boot_ms: int
    vx: float
    vy: float
    vz: float
    yaw_rate: float

    @classmethod
    def of(cls, msg: SetPositionTargetLocalNed) -> Setpoint:
        return cls(
            int(msg.time_boot_ms), f32(msg.vx), f32(msg.vy), f32(msg.vz), f32(msg.yaw_rate)
        )


class ReplayLink:
    """The service's link in a replay: nothing leaves; setpoints sent are kept in order."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=SERVICE_COMPONENT_ID)
        self.source_system = SYSTEM_ID
        self.source_component = SERVICE_COMPONENT_ID
        self.stats = LinkStats()
        self.last_recv_datagrams = 0
        self.recorder = None
        self.setpoints: list[Setpoint] = []
        self._heartbeat_s = -math.inf

    def send(self, msg: Message) -> None:
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            # cast: its type name was checked just above
            self.setpoints.append(Setpoint.of(cast(SetPositionTargetLocalNed, msg)))

    def heartbeat_due(self, now_s: float) -> bool:
        return now_s - self._heartbeat_s >= 1.0

    def send_heartbeat(self, now_s: float | None = None) -> None:
        self._heartbeat_s = now_s if now_s is not None else self._heartbeat_s

    def recv(self, timeout_s: float, max_datagrams: int | None = None) -> list[Message]:  # noqa: ARG002
        return []


@dataclass(frozen=True)
class Disagreement:
    """One answer the replay gives differently (or not at all: NaN on the missing side)."""

    time_boot_ms: int
    field: str
    logged: float
    replayed: float


@dataclass
class ReplayResult:
    """What a replay found; :attr:`agrees` is the verdict of ``geoavoid replay``."""

    compared: int = 0
    disagreements: int = 0
    first: list[Disagreement] = field(default_factory=list)
    logged_answers: int = 0
    replayed_answers: int = 0

    @property
    def agrees(self) -> bool:
        return self.compared > 0 and self.disagreements == 0


@dataclass
class _Cluster:
    x_sum: float
    y_sum: float
    r_sum: float
    n: int

    def centre(self) -> tuple[float, float]:
        return self.x_sum / self.n, self.y_sum / self.n


@dataclass
class Track:
    """The logged vehicle track (autopilot s, ENU) for the report."""

    t_s: list[float] = field(default_factory=list)
    x_m: list[float] = field(default_factory=list)
    y_m: list[float] = field(default_factory=list)
    vx_mps: list[float] = field(default_factory=list)
    vy_mps: list[float] = field(default_factory=list)
    psi_rad: list[float] = field(default_factory=list)
    phi_rad: list[float] = field(default_factory=list)
    theta_rad: list[float] = field(default_factory=list)
    omega_rad_s: list[float] = field(default_factory=list)

    @property
    def columns(self) -> dict[str, np.ndarray]:
        return {name: np.asarray(values, dtype=float) for name, values in vars(self).items()}


def is_service_frame(msg: Message) -> bool:
    """Sent by the service (system 1, component 191); everything else it received."""
    return msg.get_srcSystem() == SYSTEM_ID and msg.get_srcComponent() == SERVICE_COMPONENT_ID


@dataclass
class Replay:
    """A replayed flight: the rebuilt service, its verdict, and what the report needs."""

    service: Service
    result: ReplayResult
    track: Track
    named: list[tuple[int, str, float]]
    obstacles: tuple[WorldObstacle, ...]
    autopilot: str


def replay_flight(
    records: Iterable[TlogRecord],
    config: ServiceConfig,
    param_overrides: Mapping[str, float] | None = None,
) -> Replay:
    """Feed the logged inputs to a rebuilt service and compare its answers (module docstring).

    ``param_overrides``: GA_* values (by MAVLink name) pinned for the whole replay: set before
    the first message and again after each logged PARAM_SET (a mission upload sets its
    ``guidance:`` gains), so a tuning change is tried on a logged flight."""
    from geoavoid_mav.service.app import build_service  # noqa: PLC0415 - heavy imports
    from geoavoid_mav.service.machine import Phase  # noqa: PLC0415

    clock = [0.0]
    link = ReplayLink()
    # ReplayLink stands in for the MavlinkLink build_service takes (mav, ids, stats, send,
    # recv, heartbeat: what the service uses) without subclassing it; the service has no
    # link Protocol of its own yet, so the nominal type does not match.
    service = build_service(
        config, link=link, wall_clock=lambda: clock[0]  # type: ignore[arg-type]
    )
    pinned = dict(param_overrides or {})

    def pin() -> None:
        for name, value in pinned.items():
            if service.params.value(name) != float(value):
                reason = service.params.set(name, float(value))
                if reason:
                    raise ConfigError(f"--param {name}={value:g}: {reason}")

    for name in pinned:
        if name not in {spec.name for spec in service.params.specs}:
            raise ConfigError(f"--param {name}: not a parameter of the service (GA_*)")
    pin()
    period_s = 1.0 / config.guidance_rate_hz
    next_tick = math.nan
    logged: dict[int, Setpoint] = {}
    answered_ms: set[int] = set()
    track = Track()
    named: list[tuple[int, str, float]] = []
    clusters: list[_Cluster] = []
    sampled_t_s = -math.inf
    attitude: Attitude | None = None
    for record in records:
        msg = record.msg
        kind = msg.get_type()
        if is_service_frame(msg):
            if kind == "SET_POSITION_TARGET_LOCAL_NED":
                logged.setdefault(int(msg.time_boot_ms), Setpoint.of(msg))
            elif kind == "NAMED_VALUE_FLOAT":
                named.append((int(msg.time_boot_ms), str(msg.name), float(msg.value)))
            continue
        now = record.t_s
        clock[0] = now
        if math.isnan(next_tick):
            next_tick = now + period_s
        if kind == "ATTITUDE":
            attitude = msg
        service.handle(msg, now)
        if pinned and kind == "PARAM_SET":
            pin()
        if kind == "LOCAL_POSITION_NED" and msg.get_srcComponent() == config.target_component:
            t_ms = int(msg.time_boot_ms)
            answered_ms.add(t_ms)
            _track(track, msg, attitude)
            flying = service.state.phase is Phase.FLYING
            t_s = t_ms / 1000.0
            if flying and t_s - sampled_t_s >= PERCEIVED_SAMPLE_S:
                sampled_t_s = t_s
                x_m, y_m, _ = enu_from_ned(float(msg.x), float(msg.y), float(msg.z))
                _sample_obstacles(clusters, service.feed.obstacles(t_s, x_m, y_m))
        if now >= next_tick:
            service.timer_tick(now)
            next_tick = now + period_s
        service.commands.tick(now)
        service.rates.check()
    replayed: dict[int, Setpoint] = {}
    for setpoint in link.setpoints:
        replayed.setdefault(setpoint.time_boot_ms, setpoint)
    result = _compare(
        {k: v for k, v in logged.items() if k in answered_ms},
        {k: v for k, v in replayed.items() if k in answered_ms},
    )
    profile = service.flight.profile
    return Replay(
        service=service,
        result=result,
        track=track,
        named=named,
        obstacles=_perceived(clusters),
        autopilot=profile.name if profile is not None else "unknown",
    )


def _track(track: Track, lpn: LocalPositionNed, attitude: Attitude | None) -> None:
    x, y, _ = enu_from_ned(float(lpn.x), float(lpn.y), float(lpn.z))
    vx, vy, _ = enu_from_ned(float(lpn.vx), float(lpn.vy), float(lpn.vz))
    track.t_s.append(int(lpn.time_boot_ms) / 1000.0)
    track.x_m.append(float(x))
    track.y_m.append(float(y))
    track.vx_mps.append(float(vx))
    track.vy_mps.append(float(vy))
    if attitude is not None:
        track.psi_rad.append(float(psi_enu_from_yaw_ned(float(attitude.yaw))))
        track.phi_rad.append(float(attitude.roll))
        track.theta_rad.append(float(attitude.pitch))
        track.omega_rad_s.append(float(omega_enu_from_yawrate_ned(float(attitude.yawspeed))))
    else:
        for values in (track.psi_rad, track.phi_rad, track.theta_rad, track.omega_rad_s):
            values.append(0.0)


def _sample_obstacles(clusters: list[_Cluster], obstacles: Obstacles) -> None:
    for ox, oy, r, ok in zip(
        obstacles.x_m[0], obstacles.y_m[0], obstacles.radius_m[0], obstacles.valid[0],
        strict=True,
    ):
        if not ok or not math.isfinite(float(ox)):
            continue
        for cluster in clusters:
            cx, cy = cluster.centre()
            if math.hypot(cx - ox, cy - oy) < PERCEIVED_MERGE_M + float(r):
                cluster.x_sum += float(ox)
                cluster.y_sum += float(oy)
                cluster.r_sum += float(r)
                cluster.n += 1
                break
        else:
            clusters.append(_Cluster(float(ox), float(oy), float(r), 1))


def _perceived(clusters: list[_Cluster]) -> tuple[WorldObstacle, ...]:
    kept = [c for c in clusters if c.n >= PERCEIVED_MIN_SAMPLES]
    return tuple(
        WorldObstacle(f"P{i + 1}", *c.centre(), c.r_sum / c.n) for i, c in enumerate(kept)
    )


def _compare(logged: dict[int, Setpoint], replayed: dict[int, Setpoint]) -> ReplayResult:
    result = ReplayResult(logged_answers=len(logged), replayed_answers=len(replayed))
    for t_ms in sorted(set(logged) | set(replayed)):
        a = logged.get(t_ms)
        b = replayed.get(t_ms)
        if a is not None and b is not None:
            result.compared += 1
        differing = [
            (name, getattr(a, name) if a else math.nan, getattr(b, name) if b else math.nan)
            for name in SETPOINT_FIELDS
            if a is None or b is None or getattr(a, name) != getattr(b, name)
        ]
        if differing:
            result.disagreements += 1
            if len(result.first) < DISAGREEMENTS_KEPT:
                name, x, y = differing[0]
                result.first.append(Disagreement(t_ms, name, x, y))
    return result


def load_records(path: str | Path) -> list[TlogRecord]:
    """The log's records; ConfigError when it holds nothing of the service's."""
    records = list(read_tlog(path))
    if not any(is_service_frame(r.msg) for r in records):
        raise ConfigError(f"{path}: no frame of the service (system 1, component 191) in it")
    return records


def review_report(replay: Replay, out_dir: Path, title: str) -> tuple[Path, Path | None]:
    """summary.json and report.png of the replayed flight (obstacles as perceived)."""
    from geoavoid_mav.sim.fullstack import build_record  # noqa: PLC0415 - the scorer's inputs
    from geoavoid_mav.sim.kinematic import KinematicScenario  # noqa: PLC0415
    from geoavoid_mav.sim.report import write_report  # noqa: PLC0415
    from geoavoid_mav.sim.summary import score_flight, write_summary  # noqa: PLC0415

    service = replay.service
    mission = service.flight.mission
    params = service.flight.tuning.guidance
    if mission is None or not replay.track.t_s:
        raise ConfigError(f"{title}: the log holds no flight (no mission was flown)")
    stats = service.summary()
    columns = replay.track.columns
    record = build_record(
        replay.track, stats, replay.named, mission.target_xy_m, replay.obstacles
    )
    scenario = KinematicScenario(
        name=title,
        # ignore: as in service/guide.py (guidance.types.Reference is narrower than
        # ReferencePath's read-only length_m and overloaded sample()).
        reference=mission.reference,  # type: ignore[arg-type]
        start_xy_m=(float(columns["x_m"][0]), float(columns["y_m"][0])),
        start_psi_rad=float(columns["psi_rad"][0]),
        target_xy_m=mission.target_xy_m,
        obstacles=replay.obstacles,
        params=params,
    )
    summary = score_flight(
        record,
        replay.obstacles,
        title,
        vehicle_radius_m=params.r_mc_m,
        autopilot=replay.autopilot,
        wall_time_s=0.0,
        total_wall_time_s=0.0,
    )
    summary_path = write_summary(summary, out_dir)
    report_path = write_report(
        out_dir / "report.png", record, scenario, truth=replay.track,
        title=f"{title} (from its flight log; obstacles as perceived)",
    )
    return summary_path, report_path


__all__ = [
    "Disagreement", "Replay", "ReplayLink", "ReplayResult", "Setpoint",
    "load_records", "replay_flight", "review_report",
]
