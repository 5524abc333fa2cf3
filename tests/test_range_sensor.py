"""The SITL's 2-D range sensor: nearest return per sector against true cylinders."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.perception.scan import (
    MAV_FRAME_BODY_FRD,
    MAV_FRAME_LOCAL_NED,
    UINT16_MAX,
    RangeScan,
    ScanFrame,
)
from sitl.sensors.range import (
    RangeSensor,
    RangeSensorConfig,
    apply_sensor_effects,
    cast_nearest_ranges,
)

W = math.radians(5.0)


def _sensor(**kwargs: object) -> RangeSensor:
    return RangeSensor(RangeSensorConfig(**kwargs), np.random.default_rng(7))  # type: ignore[arg-type]


def _beam_reference(
    x: float,
    y: float,
    psi: float,
    ox: float,
    oy: float,
    radius: float,
    bearing: float,
    half_width: float,
    beams: int = 2001,
) -> float:
    """Brute force: many thin beams across the sector, nearest intersection (ENU, psi)."""
    best = math.inf
    for b in np.linspace(bearing - half_width, bearing + half_width, beams):
        a = psi - b  # a bearing clockwise from the nose is ENU angle psi - b
        ux, uy = math.cos(a), math.sin(a)
        fx, fy = ox - x, oy - y
        along = fx * ux + fy * uy
        disc = radius**2 - (fx * fx + fy * fy - along**2)
        if along > 0 and disc >= 0:
            best = min(best, along - math.sqrt(disc))
    return best


def test_sector_reads_the_nearest_return_within_its_width() -> None:
    # Facing east, a cylinder of radius 1 whose centre is 4 m dead ahead.
    scan = _sensor().scan(0.0, 0.0, 0.0, 0.0, [4.0], [0.0], [1.0])
    d = scan.distances_m
    assert d[0] == pytest.approx(3.0, abs=1e-12)
    # Sector 2 (bearing 10 deg) spans 7.5..12.5 deg: its nearest return is on the 7.5 deg edge.
    edge = math.radians(7.5)
    expected = 4.0 * math.cos(edge) - math.sqrt(1.0 - (4.0 * math.sin(edge)) ** 2)
    assert d[2] == pytest.approx(expected, abs=1e-12)
    # asin(1/4) = 14.48 deg: sector 3 (12.5..17.5) touches the circle, sector 4 does not.
    assert np.isfinite(d[3])
    assert np.isinf(d[4])
    assert np.isinf(d[68])
    assert d[69] == pytest.approx(d[3], abs=1e-12)  # symmetric about the nose
    assert np.count_nonzero(np.isfinite(d)) == 7


def test_matches_a_dense_beam_fan_for_random_geometry() -> None:
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(20):
        x, y, psi = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi)
        ox, oy = x + rng.uniform(-4, 4), y + rng.uniform(-4, 4)
        radius = rng.uniform(0.2, 1.5)
        if math.hypot(ox - x, oy - y) <= radius + 0.05:
            continue
        bearings = RangeSensorConfig().bearings_rad()
        got = cast_nearest_ranges(x, y, psi, [ox], [oy], [radius], bearings, W / 2, 50.0)[0]
        for i in range(0, 72, 3):
            ref = _beam_reference(x, y, psi, ox, oy, radius, bearings[i], W / 2)
            if math.isinf(ref):
                # A grazing hit the fan can miss between beams: the closed form may be finite
                # only within the last beam gap of the tangent.
                assert math.isinf(got[i]) or got[i] >= math.hypot(ox - x, oy - y) * 0.5
            else:
                worst = max(worst, abs(got[i] - ref))
    assert worst < 2e-3


def test_bearings_are_clockwise_from_the_nose_and_follow_yaw() -> None:
    sensor = _sensor()
    north = ([0.0], [4.0], [1.0])  # a cylinder 4 m north of the vehicle
    facing_north = sensor.scan(0.0, 0.0, 0.0, math.pi / 2, *north).distances_m
    facing_east = sensor.scan(0.0, 0.0, 0.0, 0.0, *north).distances_m
    facing_west = sensor.scan(0.0, 0.0, 0.0, math.pi, *north).distances_m
    assert facing_north[0] == pytest.approx(3.0)
    assert facing_east[54] == pytest.approx(3.0)  # 270 deg clockwise = on the left
    assert facing_west[18] == pytest.approx(3.0)  # 90 deg clockwise = on the right


def test_north_aligned_frame_ignores_heading() -> None:
    sensor = _sensor(frame=ScanFrame.NORTH_ALIGNED)
    for psi in (0.0, 1.0, -2.5):
        d = sensor.scan(0.0, 0.0, 0.0, psi, [4.0], [0.0], [1.0]).distances_m  # east
        assert d[18] == pytest.approx(3.0)
        assert np.argmin(d) == 18


def test_batch_broadcast_equals_one_vehicle_at_a_time() -> None:
    rng = np.random.default_rng(11)
    n, m = 64, 5
    x, y, psi = rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(-3, 3, n)
    ox, oy, r = rng.uniform(-6, 6, (n, m)), rng.uniform(-6, 6, (n, m)), rng.uniform(0.2, 1, (n, m))
    valid = rng.random((n, m)) > 0.2
    bearings = RangeSensorConfig().bearings_rad()
    batch = cast_nearest_ranges(x, y, psi, ox, oy, r, bearings, W / 2, 5.0, obstacles_valid=valid)
    assert batch.shape == (n, 72)
    for k in range(0, n, 7):
        keep = valid[k]
        one = cast_nearest_ranges(
            x[k], y[k], psi[k], ox[k][keep], oy[k][keep], r[k][keep], bearings, W / 2, 5.0
        )[0]
        np.testing.assert_array_equal(batch[k], one)


def test_range_limits_inside_and_no_obstacles() -> None:
    sensor = _sensor(min_range_m=0.2, max_range_m=5.0)
    far = sensor.scan(0.0, 0.0, 0.0, 0.0, [7.0], [0.0], [1.0]).distances_m  # nearest at 6 m
    assert np.isinf(far).all()
    inside = sensor.scan(0.0, 0.0, 0.0, 0.0, [0.3], [0.0], [1.0]).distances_m
    np.testing.assert_array_equal(inside, np.full(72, 0.2))  # touching reads the minimum
    empty = sensor.scan(0.0, 0.0, 0.0, 0.0, [], [], []).distances_m
    assert empty.shape == (72,)
    assert np.isinf(empty).all()


def test_noise_and_dropout_follow_the_configured_statistics() -> None:
    true = np.full((200, 72), 3.0)
    rng = np.random.default_rng(5)
    noisy = apply_sensor_effects(true, rng, 0.05, 0.1, 0.2, 5.0)
    dropped = np.isnan(noisy)
    assert abs(dropped.mean() - 0.1) < 0.01
    err = noisy[~dropped] - 3.0
    assert abs(err.std() - 0.05) < 0.003
    assert abs(err.mean()) < 0.003
    # The same seed gives the same scan; free sectors stay free under noise.
    again = apply_sensor_effects(true, np.random.default_rng(5), 0.05, 0.1, 0.2, 5.0)
    np.testing.assert_array_equal(np.isnan(again), dropped)
    free = apply_sensor_effects(np.full(72, math.inf), rng, 0.05, 0.0, 0.2, 5.0)
    assert np.isinf(free).all()


def test_scan_round_trips_through_obstacle_distance_fields() -> None:
    sensor = _sensor(dropout_prob=0.2)
    scan = sensor.scan(1.5, 0.0, 0.0, 0.3, [4.0, -1.0], [0.5, 3.0], [1.0, 0.5])
    fields = scan.to_obstacle_distance_fields()
    assert fields.frame == MAV_FRAME_BODY_FRD
    assert fields.increment_deg == 5
    assert fields.increment_f_deg == 5.0
    assert fields.angle_offset_deg == 0.0
    assert (fields.min_distance_cm, fields.max_distance_cm) == (20, 500)
    assert fields.time_usec == 1_500_000
    cm = np.array(fields.distances_cm)
    assert np.array_equal(cm == UINT16_MAX, np.isnan(scan.distances_m))
    assert np.array_equal(cm == 501, np.isinf(scan.distances_m))
    back = RangeScan.from_obstacle_distance_fields(
        fields.distances_cm,
        fields.increment_deg,
        fields.increment_f_deg,
        fields.angle_offset_deg,
        fields.min_distance_cm,
        fields.max_distance_cm,
        fields.frame,
        1.5,
    )
    hit = np.isfinite(scan.distances_m)
    assert hit.sum() > 5
    assert np.max(np.abs(back.distances_m[hit] - scan.distances_m[hit])) <= 0.005 + 1e-12
    np.testing.assert_allclose(back.bearings_rad, scan.bearings_rad, atol=1e-12)
    north = _sensor(frame=ScanFrame.NORTH_ALIGNED).scan(0.0, 0.0, 0.0, 0.0, [], [], [])
    assert north.to_obstacle_distance_fields().frame == MAV_FRAME_LOCAL_NED


def test_world_sensor_section_is_validated_by_field() -> None:
    cfg = RangeSensorConfig.from_mapping(
        {"sectors": 36, "max_range_m": 8.0, "rate_hz": 20.0, "noise_std_m": 0.01}
    )
    assert cfg.increment_deg == 10.0
    assert cfg.bearings_rad().shape == (36,)
    with pytest.raises(ConfigError) as info:
        RangeSensorConfig.from_mapping({"sectors": 100, "max_range_m": "far", "colour": 1})
    text = "\n".join(info.value.problems)
    assert "sensor.max_range_m" in text
    assert "sensor.colour" in text
    with pytest.raises(ConfigError, match=r"world\.sensor\.sectors"):
        RangeSensorConfig.from_mapping({"sectors": 100}, path="world.sensor")
    with pytest.raises(ConfigError, match="dropout_prob"):
        RangeSensorConfig(dropout_prob=1.5)
