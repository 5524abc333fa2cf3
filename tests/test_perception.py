"""Perception against the ray-cast of true cylinders, through the real OBSTACLE_DISTANCE fields."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geoavoid_mav.guidance import Obstacles
from geoavoid_mav.perception import (
    CentreMethod,
    DetectionConfig,
    ObstacleSet,
    Perception,
    PerceptionConfig,
    PoseEnu,
    RangeScan,
    RejectReason,
    ScanFrame,
)
from geoavoid_mav.perception.detect import detect
from geoavoid_mav.perception.scan import MAV_FRAME_LOCAL_NED, UINT16_MAX
from sitl.sensors.range import RangeSensor, RangeSensorConfig


def _wire(scan: RangeScan) -> RangeScan:
    """Through the message fields and back: centimetres, UINT16_MAX, max + 1."""
    f = scan.to_obstacle_distance_fields()
    return RangeScan.from_obstacle_distance_fields(
        f.distances_cm,
        f.increment_deg,
        f.increment_f_deg,
        f.angle_offset_deg,
        f.min_distance_cm,
        f.max_distance_cm,
        f.frame,
        scan.t_s,
        scan.source_id,
    )


def _look(
    pose: PoseEnu, obstacles: list[tuple[float, float, float]], sensor: RangeSensor | None = None
) -> RangeScan:
    sensor = sensor or RangeSensor(RangeSensorConfig(), np.random.default_rng(0))
    ox, oy, r = (list(c) for c in zip(*obstacles, strict=True)) if obstacles else ([], [], [])
    return _wire(sensor.scan(pose.t_s, pose.x_m, pose.y_m, pose.psi_rad, ox, oy, r))


def _centre_errors(method: CentreMethod, radius: float, yaws: np.ndarray) -> list[float]:
    """Centre error of the single detection of a cylinder whose near surface is 3 m away."""
    cfg = DetectionConfig(method=method)
    errors = []
    for k, psi in enumerate(yaws):
        bearing = 0.37 + 2.1 * k  # the obstacle's direction, spread round the vehicle
        pose = PoseEnu(0.0, 1.0, -2.0, float(psi))
        ox = pose.x_m + (3.0 + radius) * math.cos(bearing)
        oy = pose.y_m + (3.0 + radius) * math.sin(bearing)
        dets = detect(_look(pose, [(ox, oy, radius)]), pose, cfg)
        assert len(dets) == 1
        errors.append(math.hypot(dets[0].x_m - ox, dets[0].y_m - oy))
    return errors


@pytest.mark.parametrize("radius", [0.3, 1.0, 1.5])
def test_centre_error_at_3_m_before_and_after_yaw(radius: float) -> None:
    yaws = np.linspace(-math.pi, math.pi, 25)  # the vehicle yaws through a full turn
    fit = _centre_errors(CentreMethod.FIT, radius, yaws)
    arc = _centre_errors(CentreMethod.ARC, radius, yaws)
    # Measured: FIT max 0.13 m (R 0.3), 0.02 m (R 1.0, 1.5); ARC max 0.15 / 0.18 / 0.21 m.
    assert max(fit) < 0.3
    assert max(arc) < 0.3
    assert np.mean(fit) <= np.mean(arc)  # why FIT is the default
    if radius >= 1.0:
        assert max(fit) < 0.05


def test_radius_is_estimated_and_clamped() -> None:
    pose = PoseEnu(0.0, 0.0, 0.0, 0.0)
    det = detect(_look(pose, [(4.0, 0.0, 1.0)]), pose, DetectionConfig())[0]
    assert det.radius_m == pytest.approx(1.0, abs=0.03)
    assert det.range_m == pytest.approx(3.0, abs=0.006)
    assert det.shaped
    small = detect(_look(pose, [(4.0, 0.0, 1.0)]), pose, DetectionConfig(radius_max_m=0.5))[0]
    assert small.radius_m == 0.5
    # Clamped, the near surface stays where it was seen: centre at r_min + R.
    assert math.hypot(small.x_m, small.y_m) == pytest.approx(3.5, abs=0.01)


def test_two_nearby_cylinders_separate() -> None:
    pose = PoseEnu(0.0, 0.0, 0.0, 0.0)
    side_by_side = [(4.0, 0.8, 0.5), (4.0, -0.8, 0.5)]  # 0.6 m gap between surfaces
    behind = [(2.5, 0.5, 0.5), (4.2, -0.6, 0.6)]  # overlapping in bearing, 1.2 m deeper
    for truth in (side_by_side, behind):
        dets = detect(_look(pose, truth), pose, DetectionConfig())
        assert len(dets) == 2
        for ox, oy, _ in truth:
            assert min(math.hypot(d.x_m - ox, d.y_m - oy) for d in dets) < 0.3


def test_tracking_holds_the_centre_steady_while_flying_past() -> None:
    # Flying the paper's example-1 heading at 2 m/s, passing 1 m clear of a radius-1 cylinder.
    heading = 0.62
    truth = (
        7.6 * math.cos(heading) - 2.0 * math.sin(heading),
        7.6 * math.sin(heading) + 2.0 * math.cos(heading),
        1.0,
    )
    perception = Perception()
    centres = []
    ids = set()
    for k in range(60):  # 10 Hz, 2 m/s along the paper's example-1 line
        t = 0.1 * k
        s = 2.0 * t
        pose = PoseEnu(t, s * math.cos(heading), s * math.sin(heading), heading)
        perception.add_scan(_look(pose, [truth]), pose)
        seen = perception.obstacles(t, pose).obstacles
        if seen:
            ids.add(seen[0].id)
            centres.append((seen[0].x_m, seen[0].y_m, seen[0].radius_m))
    assert len(ids) == 1
    c = np.array(centres)
    assert len(c) > 30
    steps = np.hypot(np.diff(c[:, 0]), np.diff(c[:, 1]))
    assert steps.max() < 0.1  # measured 0.052 m (0.022 m after the first three sightings)
    err = np.hypot(c[:, 0] - truth[0], c[:, 1] - truth[1])
    assert err.max() < 0.3  # the first sight, cut by the 5 m range: measured 0.19 m
    assert err[3:].max() < 0.1  # measured 0.07 m
    assert abs(c[-1, 2] - 1.0) < 0.1
    assert perception.obstacles(6.0).obstacles[0].n_hits == len(c)


def test_timeout_forgets_an_obstacle_no_longer_seen() -> None:
    perception = Perception(PerceptionConfig(timeout_s=1.0))
    pose = PoseEnu(0.0, 0.0, 0.0, 0.0)
    perception.add_scan(_look(pose, [(4.0, 0.0, 1.0)]), pose)
    for k in range(1, 15):
        t = 0.1 * k
        perception.add_scan(_look(PoseEnu(t, 0.0, 0.0, 0.0), []), PoseEnu(t, 0.0, 0.0, 0.0))
        alive = perception.obstacles(t).obstacles
        assert len(alive) == (1 if t <= 1.0 + 1e-9 else 0), t
    assert perception.obstacles(0.9).obstacles == ()  # forgotten stays forgotten


def test_unknown_sectors_are_not_free() -> None:
    sensor = RangeSensor(RangeSensorConfig(), np.random.default_rng(0))
    perception = Perception(PerceptionConfig(coverage_hold_s=0.25))
    ahead = 0.3  # vehicle heading, ENU
    assert perception.unknown_fraction(ahead, math.radians(20), 0.0) == 1.0  # no data at all
    assert perception.blind_in_direction(ahead, math.radians(20), 0.0)
    clear = sensor.scan(0.0, 0.0, 0.0, ahead, [], [], [])
    perception.add_scan(_wire(clear), PoseEnu(0.0, 0.0, 0.0, ahead))
    assert perception.unknown_fraction(ahead, math.radians(20), 0.0) == 0.0
    assert not perception.blind_in_direction(ahead, math.radians(20), 0.0)
    # The front 5 sectors (bearings -10..+10 deg) drop out from now on.
    d = clear.distances_m.copy()
    d[[70, 71, 0, 1, 2]] = math.nan
    for t in (0.1, 0.2, 0.3, 0.4):
        pose = PoseEnu(t, 0.0, 0.0, ahead)
        blind = RangeScan(
            t, clear.bearings_rad, d, ScanFrame.BODY_FRD, 0.2, 5.0, clear.sector_width_rad
        )
        perception.add_scan(_wire(blind), pose)
    # The hold (0.25 s) bridged the first dropouts; by 0.4 s the clear scan at 0 has expired.
    fraction = perception.unknown_fraction(ahead, math.radians(20), 0.4)
    assert fraction == pytest.approx(25 / 41, abs=0.03)  # 12.5 deg each side of 20 unknown
    assert perception.blind_in_direction(ahead, math.radians(20), 0.4)
    assert not perception.blind_in_direction(ahead + math.pi / 2, math.radians(20), 0.4)
    assert not perception.blind_in_direction(ahead, math.radians(20), 0.4, 0.7)
    directions, ranges = perception.fused_ring(0.4, PoseEnu(0.4, 0.0, 0.0, ahead))
    front = np.abs(np.angle(np.exp(1j * (directions - ahead)))) < math.radians(5)
    assert np.isnan(ranges[front]).all()
    assert np.isinf(ranges[~front & (np.abs(directions - ahead) > 0.5)]).all()
    # Stale data is unknown too: a second later nothing is fresh.
    assert perception.unknown_fraction(ahead, math.radians(20), 1.5) == 1.0


def test_garbage_fields_are_counted_not_raised() -> None:
    perception = Perception()
    pose = PoseEnu(0.0, 0.0, 0.0, 0.0)
    good = [300] + [501] * 71
    cases = [
        ({"distances_cm": [300] * 73}, RejectReason.BAD_LENGTH),
        ({"distances_cm": []}, RejectReason.BAD_LENGTH),
        ({"distances_cm": [300, -1] + [501] * 70}, RejectReason.BAD_DISTANCE),
        ({"distances_cm": [300, float("nan")] + [501] * 70}, RejectReason.BAD_DISTANCE),
        ({"distances_cm": [300, "x"] + [501] * 70}, RejectReason.BAD_DISTANCE),
        ({"increment_f_deg": float("nan")}, RejectReason.BAD_INCREMENT),
        ({"increment_deg": 0, "increment_f_deg": 0.0}, RejectReason.BAD_INCREMENT),
        ({"angle_offset_deg": float("inf")}, RejectReason.BAD_ANGLE_OFFSET),
        ({"min_distance_cm": 600}, RejectReason.BAD_RANGE_LIMITS),
        ({"max_distance_cm": UINT16_MAX}, RejectReason.BAD_RANGE_LIMITS),
        ({"frame": 7}, RejectReason.BAD_FRAME),
        ({"t_s": float("nan")}, RejectReason.BAD_TIME),
    ]
    for bad, reason in cases:
        fields = {
            "distances_cm": good,
            "increment_deg": 5,
            "increment_f_deg": 5.0,
            "angle_offset_deg": 0.0,
            "min_distance_cm": 20,
            "max_distance_cm": 500,
            "frame": 12,
            "t_s": 0.0,
        }
        fields.update(bad)
        assert perception.add_obstacle_distance(pose, **fields) is reason  # type: ignore[arg-type]
    assert perception.add_scan(_look(pose, []), PoseEnu(0.0, math.nan, 0.0, 0.0)) is (
        RejectReason.BAD_POSE
    )
    assert perception.add_distance_sensor(pose, 300, 20, 500, 25, 0.0) is (
        RejectReason.NOT_HORIZONTAL  # downward-facing ROTATION_PITCH_270
    )
    assert perception.add_distance_sensor(pose, 300, 20, 500, 0, 0.0, math.nan) is (
        RejectReason.BAD_FOV
    )
    counts = perception.rejections
    assert counts[RejectReason.BAD_LENGTH] == 2
    assert counts[RejectReason.BAD_DISTANCE] == 3
    assert sum(counts.values()) == len(cases) + 3
    assert perception.accepted_scans == 0
    assert perception.obstacles(0.0).obstacles == ()
    assert perception.add_obstacle_distance(pose, good, 5, 5.0, 0.0, 20, 500, 12, 0.0) is None
    assert len(perception.obstacles(0.0).obstacles) == 1


def test_north_aligned_frame_increment_f_and_angle_offset() -> None:
    # 144 sectors of 2.5 deg would not fit: a half-circle sensor, 72 x 2.5 deg, starting at
    # bearing -90 (west) and running clockwise through north to east, north-aligned.
    cfg = RangeSensorConfig(
        sectors=72, increment_deg=2.5, angle_offset_deg=-90.0, frame=ScanFrame.NORTH_ALIGNED
    )
    sensor = RangeSensor(cfg, np.random.default_rng(0))
    truth = (1.0, 4.5, 1.0)  # north-north-east of the vehicle
    for psi in (0.0, 2.0):  # heading does not matter to a north-aligned scan
        pose = PoseEnu(0.0, 0.0, 0.0, psi)
        scan = _look(pose, [truth], sensor)
        fields = scan.to_obstacle_distance_fields()
        assert fields.frame == MAV_FRAME_LOCAL_NED
        assert (fields.increment_deg, fields.increment_f_deg) == (0, 2.5)
        assert fields.angle_offset_deg == -90.0
        dets = detect(scan, pose, DetectionConfig())
        assert len(dets) == 1
        assert math.hypot(dets[0].x_m - truth[0], dets[0].y_m - truth[1]) < 0.1
    # A negative increment_f runs counter-clockwise: the same readings reversed.
    reversed_scan = RangeScan.from_obstacle_distance_fields(
        list(reversed(fields.distances_cm)), 0, -2.5, 87.5, 20, 500, MAV_FRAME_LOCAL_NED, 0.0
    )
    det = detect(reversed_scan, PoseEnu(0.0, 0.0, 0.0, 0.0), DetectionConfig())[0]
    assert math.hypot(det.x_m - truth[0], det.y_m - truth[1]) < 0.1


def test_distance_sensor_fills_a_lidar_gap_and_fuses_by_nearest() -> None:
    perception = Perception()
    pose = PoseEnu(0.0, 0.0, 0.0, 0.0)  # facing east
    lidar = _look(pose, [(4.0, 0.0, 1.0)])
    d = lidar.distances_m.copy()
    d[[71, 0, 1]] = math.nan  # the lidar is blind dead ahead
    perception.add_scan(
        RangeScan(
            0.0, lidar.bearings_rad, d, ScanFrame.BODY_FRD, 0.2, 5.0, lidar.sector_width_rad, 1
        ),
        pose,
    )
    assert perception.blind_in_direction(0.0, math.radians(7), 0.0)
    # The dropout does not split the obstacle: a free circle through the visible edges.
    (alone,) = perception.obstacles(0.0).obstacles
    assert math.hypot(alone.x_m - 4.0, alone.y_m) < 0.02
    assert alone.radius_m == pytest.approx(1.0, abs=0.02)
    # A forward rangefinder (MAV_SENSOR_ROTATION_NONE, 15 deg FOV) sees the surface at 3 m.
    assert (
        perception.add_distance_sensor(pose, 300, 10, 1200, 0, 0.0, math.radians(15.0), 0, 2)
        is None
    )
    assert not perception.blind_in_direction(0.0, math.radians(7), 0.0)
    directions, ranges = perception.fused_ring(0.0, pose)
    ahead = np.abs(directions) < math.radians(2)
    np.testing.assert_allclose(ranges[ahead], 3.0)
    tracks = perception.obstacles(0.0).obstacles
    assert len(tracks) == 1  # the single beam confirmed the lidar's obstacle
    assert tracks[0].n_hits == 2
    assert math.hypot(tracks[0].x_m - 4.0, tracks[0].y_m) < 0.3
    # A right-facing rangefinder (YAW_90: clockwise from the nose) reads south of an east-facing
    # vehicle; a far reading is free there, a near one a new obstacle.
    perception.add_distance_sensor(pose, 150, 10, 1200, 2, 0.1, 0.0, 0, 3)
    directions, ranges = perception.fused_ring(0.1, pose)
    south = np.abs(directions + math.pi / 2) < math.radians(2)
    np.testing.assert_allclose(ranges[south], 1.5)
    new = [t for t in perception.obstacles(0.1).obstacles if t.id != tracks[0].id]
    assert len(new) == 1
    assert new[0].y_m < -1.5
    assert abs(new[0].x_m) < 0.05


def test_guidance_arrays_nearest_first_padded_invalid() -> None:
    perception = Perception()
    pose = PoseEnu(0.0, 0.0, 0.0, 0.0)
    perception.add_scan(_look(pose, [(4.0, 0.0, 1.0), (-2.0, 1.0, 0.5)]), pose)
    obstacles = perception.obstacles(0.0, pose)
    x, y, r, valid = obstacles.to_arrays(4)
    assert x.shape == y.shape == r.shape == valid.shape == (1, 4)
    assert valid.tolist() == [[True, True, False, False]]
    assert x[0, 0] == pytest.approx(-2.0, abs=0.1)  # the nearer surface first
    assert x[0, 1] == pytest.approx(4.0, abs=0.1)
    assert np.isfinite(x).all()
    assert np.isfinite(r).all()
    assert (r[0, 2:] == 0.0).all()


def test_converts_to_the_guidance_core_obstacles() -> None:
    perception = Perception()
    pose = PoseEnu(0.0, 0.0, 0.0, 0.0)
    perception.add_scan(_look(pose, [(4.0, 0.0, 1.0)]), pose)
    obstacles = perception.obstacles(0.0, pose).to_guidance(3)
    assert isinstance(obstacles, Obstacles)
    assert obstacles.x_m.shape == (1, 3)
    assert obstacles.valid.tolist() == [[True, False, False]]
    assert obstacles.radius_m[0, 0] == pytest.approx(1.0, abs=0.03)
    empty = Perception().obstacles(0.0).to_guidance(2)
    assert not empty.valid.any()
    assert np.isfinite(empty.x_m).all()


def test_guidance_obstacles_equal_the_obstacle_set_arrays() -> None:
    """The array fast path gives the nearest ``max_obstacles`` of obstacles(t, pose), in
    creation (id) order, as to_guidance(M) gives them: moving tracks included, truncated and
    padded, from the scan's pose and from a pose far from it."""
    rng = np.random.default_rng(5)
    truths = [(float(x), float(y), 0.4) for x, y in rng.uniform(-4.5, 4.5, (12, 2))]
    truths = [t for t in truths if math.hypot(t[0], t[1]) > 1.0]
    perceptions = {m: Perception(PerceptionConfig(max_obstacles=m)) for m in (3, 16)}
    checked = 0
    for k in range(25):
        t = 0.1 * k
        pose = PoseEnu(t, 0.05 * k, 0.02 * k, 0.1 * k)
        elsewhere = PoseEnu(t, 4.0, -4.0, 0.0)
        moved = [(x + 0.3 * t, y, r) for x, y, r in truths]  # moving: velocity estimates
        for m, perception in perceptions.items():
            perception.add_scan(_look(pose, moved), pose)
            for when, at in ((t, pose), (t + 0.05, pose), (t + 0.05, elsewhere)):
                fast = perception.guidance_obstacles(when, at)
                ranked = perception.obstacles(when, at)
                kept = tuple(sorted(ranked.obstacles[:m], key=lambda ob: ob.id))
                slow = ObstacleSet(ranked.t_s, kept).to_guidance(m)
                for name in ("x_m", "y_m", "radius_m", "valid"):
                    np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
                checked += int(slow.valid.sum())
    assert checked > 300
    far = PoseEnu(10.0, 0.0, 0.0, 0.0)
    assert perceptions[3].guidance_obstacles(10.0, far).valid.sum() == 0  # all timed out
    assert perceptions[3].guidance_obstacles(10.0, far).x_m.shape == (1, 3)


def test_wide_single_beams_confirm_the_lidar_track_without_phantoms() -> None:
    # The SITL's optional DISTANCE_SENSOR ring: 8 beams of 45 degrees (orientation 0..7), each
    # the nearest return within its width, sent with the lidar scan.
    beams = RangeSensor(RangeSensorConfig(sectors=8, increment_deg=45.0), np.random.default_rng(0))
    perception = Perception()
    truths = [(4.7 * math.cos(-0.38), 4.7 * math.sin(-0.38), 0.3), (-1.0, 3.5, 1.0)]
    ox, oy, r = (list(c) for c in zip(*truths, strict=True))
    for k in range(20):
        t = 0.1 * k
        pose = PoseEnu(t, 0.05 * k, 0.0, 0.0)
        perception.add_scan(_look(pose, truths), pose)
        ring = beams.scan(t, pose.x_m, pose.y_m, pose.psi_rad, ox, oy, r).distances_m
        for orientation, d in enumerate(ring):
            cm = 1201 if math.isinf(d) else round(d * 100.0)
            reason = perception.add_distance_sensor(
                pose, cm, 20, 1200, orientation, t, math.radians(45.0), 0, 100 + orientation
            )
            assert reason is None
    tracks = perception.obstacles(1.9).obstacles
    assert len(tracks) == 2  # every beam was explained by a lidar track
    for ox_i, oy_i, _ in truths:
        assert min(math.hypot(tr.x_m - ox_i, tr.y_m - oy_i) for tr in tracks) < 0.15
    assert all(tr.n_hits > 20 for tr in tracks)


def test_a_lone_wide_beam_is_a_wide_obstacle_not_a_thin_one() -> None:
    perception = Perception()
    pose = PoseEnu(0.0, 0.0, 0.0, 0.0)
    # Forward, 45 degree field of view, something at 3 m: it may be anywhere in the cone.
    assert perception.add_distance_sensor(pose, 300, 20, 1200, 0, 0.0, math.radians(45.0)) is None
    (blob,) = perception.obstacles(0.0).obstacles
    expected_r = 3.0 * math.sin(math.radians(22.5)) / (1.0 - math.sin(math.radians(22.5)))
    assert blob.radius_m == pytest.approx(expected_r, rel=1e-6)  # 1.86 m: fills the cone
    assert blob.x_m == pytest.approx(3.0 + expected_r)
    assert blob.y_m == pytest.approx(0.0, abs=1e-9)


def test_a_moving_obstacle_is_tracked_without_lag_and_a_still_one_stays_still() -> None:
    perception = Perception()
    errors = []
    for k in range(50):  # 5 s at 10 Hz; the bus crosses ahead at 1 m/s northwards
        t = 0.1 * k
        truth = (4.0, -2.0 + 1.0 * t, 0.8)
        pose = PoseEnu(t, 0.0, 0.0, 0.0)
        perception.add_scan(_look(pose, [truth]), pose)
        (seen,) = perception.obstacles(t, pose).obstacles
        errors.append(math.hypot(seen.x_m - truth[0], seen.y_m - truth[1]))
    # Plain smoothing lags v dt (1 - a) / a = 0.23 m behind; the alpha-beta filter does not.
    assert max(errors[10:]) < 0.06  # measured 0.028 m
    assert seen.vy_mps == pytest.approx(1.0, abs=0.05)
    assert abs(seen.vx_mps) < 0.05
    # Between scans the set is moved on to the asked time.
    later = perception.obstacles(4.9 + 0.5, pose).obstacles[0]
    assert later.y_m - seen.y_m == pytest.approx(0.5 * seen.vy_mps, abs=1e-9)

    still = Perception()
    heading = 0.62
    for k in range(60):
        t = 0.1 * k
        pose = PoseEnu(t, 2.0 * t * math.cos(heading), 2.0 * t * math.sin(heading), heading)
        still.add_scan(_look(pose, [(5.0, 6.0, 1.0)]), pose)
    (ob,) = still.obstacles(5.9).obstacles
    assert math.hypot(ob.vx_mps, ob.vy_mps) < 0.05


def test_a_clock_that_goes_back_starts_afresh() -> None:
    perception = Perception()
    for k in range(5):
        t = 500.0 + 0.1 * k
        pose = PoseEnu(t, 0.0, 0.0, 0.0)
        perception.add_scan(_look(pose, [(4.0, 0.0, 1.0)]), pose)
    # Out of order by less than the jump threshold: an ordinary late scan.
    late = PoseEnu(499.9, 0.0, 0.0, 0.0)
    perception.add_scan(_look(late, [(4.0, 0.0, 1.0)]), late)
    assert perception.clock_resets == 0
    # The autopilot rebooted: time starts again near zero, and the old obstacle is gone.
    pose = PoseEnu(0.5, 0.0, 0.0, 0.0)
    perception.add_scan(_look(pose, [(0.0, 4.0, 0.5)]), pose)
    assert perception.clock_resets == 1
    (ob,) = perception.obstacles(0.5).obstacles
    assert math.hypot(ob.x_m, ob.y_m - 4.0) < 0.2
    assert perception.unknown_fraction(0.0, math.radians(20), 0.5) == 0.0
    assert perception.unknown_fraction(0.0, math.radians(20), 1.5) == 1.0


@pytest.mark.parametrize(
    ("radius", "mean_max_m", "max_max_m"),
    [(0.3, 0.057, 0.132), (1.0, 0.004, 0.018), (1.5, 0.004, 0.0115)],
)
def test_fit_centre_error_at_3_m_holds_the_bench_figures(
    radius: float, mean_max_m: float, max_max_m: float
) -> None:
    """bench/bench_perception.py's noise-free FIT figures (docs/perception.md), same draws:
    300 random vehicle yaws and obstacle directions, the near surface 3 m away."""
    rng = np.random.default_rng(42)
    sensor = RangeSensor(RangeSensorConfig(noise_std_m=0.0), rng)
    cfg = DetectionConfig(method=CentreMethod.FIT, range_tolerance_m=0.011)
    errors = []
    for _ in range(300):
        psi, bearing = rng.uniform(-math.pi, math.pi, 2)
        x, y = rng.uniform(-10.0, 10.0, 2)
        ox = x + (3.0 + radius) * math.cos(bearing)
        oy = y + (3.0 + radius) * math.sin(bearing)
        pose = PoseEnu(0.0, float(x), float(y), float(psi))
        dets = detect(_wire(sensor.scan(0.0, x, y, psi, [ox], [oy], [radius])), pose, cfg)
        errors.append(min(math.hypot(d.x_m - ox, d.y_m - oy) for d in dets))
    # Measured: 0.0566 / 0.1316 (R 0.3), 0.0036 / 0.0176 (R 1.0), 0.0035 / 0.0111 (R 1.5).
    assert float(np.mean(errors)) <= mean_max_m
    assert max(errors) <= max_max_m
