"""The service pipeline's small objects on their own: the scan queue's bounds, the start
alignment, the telemetry gate, the tuning built from GA_* values, and the guidance stage's
output against the shaping rules it applies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geoavoid_mav.guidance import Mode, Obstacles
from geoavoid_mav.mavlink.messages import mavlink
from geoavoid_mav.path import ReferencePath
from geoavoid_mav.service.ground import StartRequests
from geoavoid_mav.service.guide import GuidanceStage
from geoavoid_mav.service.machine import OnArrival, Phase, StopReason
from geoavoid_mav.service.params import ParamStore
from geoavoid_mav.service.ports import LoadedMission
from geoavoid_mav.service.scans import (
    MAX_PENDING_SCANS,
    MAX_PENDING_SCANS_TOTAL,
    PendingScan,
    ScanQueue,
)
from geoavoid_mav.service.snapshot import PositionSample, snapshot
from geoavoid_mav.service.telemetry import Announcer, Telemetry
from geoavoid_mav.service.tuning import build_tuning
from geoavoid_mav.shaping import altitude_hold_vz, heading_rad, shape_guidance

pytestmark = [pytest.mark.unit]

Message = mavlink.MAVLink_message


class Outbox:
    """Collects what would go on the link (in-process: a unit test opens no socket)."""

    def __init__(self) -> None:
        self.sent: list[Message] = []

    def send(self, msg: Message) -> None:
        self.sent.append(msg)


class Feed:
    """Perception that accepts every scan with an even angle_offset and records the order."""

    def __init__(self) -> None:
        self.seen: list[float] = []

    def on_scan(
        self, msg: Message, t_s: float, x_m: float, y_m: float, psi_rad: float, wall_s: float,  # noqa: ARG002
    ) -> bool:
        self.seen.append(float(msg.angle_offset))
        return int(msg.angle_offset) % 2 == 0


def _scan(source: tuple[int, int], tag: int) -> PendingScan:
    msg = mavlink.MAVLink_obstacle_distance_message(
        0, 0, [65535] * 72, 5, 20, 1000, 5.0, float(tag), 12
    )
    return PendingScan(msg, source, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_scan_queue_evicts_the_flooding_senders_oldest_only() -> None:
    queue = ScanQueue()
    queue.push(_scan((1, 1), 0))  # the autopilot's
    for tag in range(1, MAX_PENDING_SCANS + 3):
        queue.push(_scan((7, 99), tag))  # a flooding sender
    assert len(queue) == 1 + MAX_PENDING_SCANS
    assert queue.dropped == 2
    feed = Feed()
    assert queue.perceive(feed)
    assert feed.seen == [0.0, *map(float, range(3, MAX_PENDING_SCANS + 3))]  # oldest first
    assert queue.rejected == sum(1 for a in feed.seen if int(a) % 2)
    assert len(queue) == 0


def test_scan_queue_bounds_all_senders_together() -> None:
    queue = ScanQueue()
    for i in range(MAX_PENDING_SCANS_TOTAL + 1):
        queue.push(_scan((2, i % 16), i))  # 16 senders: none reaches its own bound
    assert len(queue) == MAX_PENDING_SCANS_TOTAL
    assert queue.dropped == 1


def test_a_start_begins_at_the_next_aligned_second_and_an_abort_cancels_it() -> None:
    outbox = Outbox()
    starts = StartRequests(outbox, Announcer(outbox, None), start_align_ms=1000)
    starts.request(12.34)  # accepted at t = 12.34 s: begins at 13 s
    assert not starts.start_due(12.999)
    assert starts.start_due(13.0)
    starts.taken(started=False)
    assert starts.start_requested  # not due yet: still waiting
    starts.abort_requested = True
    starts.taken(started=False)
    assert not starts.start_requested
    assert not starts.abort_requested


def test_telemetry_phase_goes_at_the_rate_and_at_once_after_a_change() -> None:
    outbox = Outbox()
    telemetry = Telemetry(outbox)
    telemetry.period_s = 0.5
    for t_ms in range(0, 2000, 20):  # 2 s of positions at 50 Hz
        telemetry.phase(t_ms, t_ms / 1000.0, Phase.IDLE, every_time=False)
    assert [m.time_boot_ms for m in outbox.sent] == [0, 500, 1000, 1500]
    telemetry.phase_changed(1520, StopReason.NONE)
    telemetry.phase(1540, 1.54, Phase.LOADING, every_time=False)
    assert [m.name for m in outbox.sent[-2:]] == ["GA_STOP", "GA_PHASE"]


def test_tuning_reads_the_ga_values_once_into_typed_parts() -> None:
    params = ParamStore({"lead_s": 0.4, "lag_margin_m": 0.2, "v_max_mps": 3.5, "tlm_hz": 4.0})
    tuning = build_tuning(params, None, math.nan, math.nan, None)
    assert tuning.shaping.lead_s == pytest.approx(0.4)
    assert tuning.guidance.barrier_lag_s == pytest.approx(0.4)  # one tau for both
    assert tuning.shaping.lag_margin_m == pytest.approx(0.2)
    assert tuning.limits.v_max_mps == pytest.approx(3.5) == tuning.shaping.v_max_mps
    assert tuning.telemetry_period_s == pytest.approx(0.25)
    # A shaping time constant (real ArduCopter, 0.5 s) leads more, and grows the margin only
    # once the mission's v_r is known.
    slow = build_tuning(params, None, 0.5, math.nan, tuning.guidance)
    assert slow.shaping.lead_s > tuning.shaping.lead_s
    assert slow.shaping.lag_margin_m == pytest.approx(0.2)


def test_guidance_stage_output_is_the_shaping_of_the_cores_command() -> None:
    path = ReferencePath.from_waypoints([(0.0, 0.0), (20.0, 0.0)], [0.0, 0.0])
    mission = LoadedMission(path, (20.0, 0.0), 5.0, 2.0, 1.0, OnArrival.HOLD,
                            ((0.0, 0.0), (20.0, 0.0)))
    tuning = build_tuning(ParamStore({}), mission, math.nan, math.nan, None)
    stage = GuidanceStage()
    stage.start(0.0)
    # NED north 1, east 2, 4.5 m up over a home 0.5 m below the origin; flying east at 1 m/s
    sample = PositionSample(1000, 1.0, 2.0, -4.0, 0.0, 1.0, 0.0)
    snap = snapshot(sample, math.radians(80.0), 0.5)
    assert (snap.x_m, snap.y_m, snap.altitude_m, snap.vx_mps) == (2.0, 1.0, 4.5, 1.0)
    none = Obstacles(np.zeros((1, 1)), np.zeros((1, 1)), np.ones((1, 1)), np.zeros((1, 1), bool))
    out = stage.step(snap, none, mission, tuning)
    assert out.mode is Mode.TRACK
    assert not out.mode_changed
    psi = heading_rad(1.0, 0.0, 0.0, snap.psi_meas_rad, tuning.shaping)
    assert out.psi_rad == psi == 0.0  # moving: the ground track, not the nose (10 deg)
    vz = altitude_hold_vz(4.5, 5.0, tuning.shaping)
    assert out.setpoint.vz_enu_mps == pytest.approx(0.5) == vz
    omega = out.setpoint.psi_cmd_rad / 1e-3  # first step: dt = DT_MIN_S
    again = shape_guidance(psi, snap.psi_meas_rad, int(Mode.TRACK), math.hypot(
        out.setpoint.vx_enu_mps, out.setpoint.vy_enu_mps), omega, 0.0, 0.0, vz, 1e-3,
        tuning.shaping)
    assert out.setpoint.yaw_rate_enu_rad_s == pytest.approx(again.yaw_rate_enu_rad_s, abs=1e-9)
    assert out.setpoint.vy_enu_mps == pytest.approx(again.vy_enu_mps, abs=1e-9)
    assert out.obstacles.radius_m[0, 0] == pytest.approx(1.0 + tuning.shaping.lag_margin_m)
