"""The guidance's obstacle slots: the tracks nearest to the vehicle fill them, their number is
``perception.max_obstacles`` of service.yaml, and the service and the batch simulator read it.

Scans are the SITL's ray-cast of true cylinders through the real OBSTACLE_DISTANCE fields and,
for the service's feed, real pymavlink messages.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.perception import Perception, PerceptionConfig, PoseEnu
from geoavoid_mav.service.app import build_service
from geoavoid_mav.service.config import (
    PerceptionSection,
    ServiceConfig,
    default_config_path,
    load_service_config,
)
from geoavoid_mav.service.feeds import PerceptionFeed
from geoavoid_mav.sim.batch import ServiceLoop
from sitl.sensors.range import RangeSensor, RangeSensorConfig
from tests.tools.net import free_udp_port

RADIUS_M = 0.3
# Six cylinders on a line east of the origin, 1.5 m apart; the vehicle sees them all at once.
LINE = [(1.5 * (k + 1), 0.0, RADIUS_M) for k in range(6)]


def _scan(pose: PoseEnu, obstacles: list[tuple[float, float, float]]):
    sensor = RangeSensor(RangeSensorConfig(max_range_m=12.0), np.random.default_rng(0))
    ox, oy, r = (list(c) for c in zip(*obstacles, strict=True))
    return sensor.scan(pose.t_s, pose.x_m, pose.y_m, pose.psi_rad, ox, oy, r)


def _tracked_in_order(perception: Perception, far_first: list[tuple[float, float, float]]):
    """Make one track per cylinder, in the order given (one scan each: a track's id is its
    creation order), all alive at t = 0.3 s."""
    for k, cylinder in enumerate(far_first):
        pose = PoseEnu(0.05 * k, 0.0, 0.0, 0.0)
        perception.add_scan(_scan(pose, [cylinder]), pose)


def _centres(obstacles) -> list[float]:
    return sorted(round(float(x), 1) for x in obstacles.x_m[0, obstacles.valid[0]])


@pytest.mark.unit
def test_the_nearest_tracks_fill_the_slots_not_the_oldest() -> None:
    """Three slots, six tracks made far to near: the three nearest to the vehicle's pose are
    kept (in creation order), and the set follows the vehicle when it moves."""
    perception = Perception(PerceptionConfig(max_obstacles=3))
    _tracked_in_order(perception, list(reversed(LINE)))  # the far ones are the oldest
    assert len(perception.obstacles(0.3).obstacles) == 6
    at_origin = perception.guidance_obstacles(0.3, PoseEnu(0.3, 0.0, 0.0, 0.0))
    assert at_origin.x_m.shape == (1, 3)
    assert at_origin.valid.all()
    assert _centres(at_origin) == pytest.approx([1.5, 3.0, 4.5], abs=0.1)
    # Creation order in the slots: the far-to-near tracks stay far to near.
    xs = at_origin.x_m[0].tolist()
    assert xs == sorted(xs, reverse=True)
    np.testing.assert_allclose(at_origin.radius_m[0], RADIUS_M, atol=0.05)
    # From the far end of the line the other three are the nearest.
    at_far_end = perception.guidance_obstacles(0.3, PoseEnu(0.3, 10.0, 0.0, 0.0))
    assert _centres(at_far_end) == pytest.approx([6.0, 7.5, 9.0], abs=0.1)


@pytest.mark.unit
def test_nearest_is_by_surface_not_by_centre() -> None:
    """One slot: a wide cylinder whose centre is farther but whose surface is nearer wins."""
    perception = Perception(PerceptionConfig(max_obstacles=1))
    wide, thin = (0.0, 4.0, 2.0), (3.0, 0.0, 0.2)  # surfaces at 2.0 m and 2.8 m
    _tracked_in_order(perception, [thin, wide])
    (kept,) = perception.guidance_obstacles(0.2, PoseEnu(0.2, 0.0, 0.0, 0.0)).y_m[0]
    assert kept == pytest.approx(4.0, abs=0.15)


@pytest.mark.unit
def test_fewer_tracks_than_slots_are_all_kept_in_creation_order() -> None:
    perception = Perception(PerceptionConfig(max_obstacles=8))
    _tracked_in_order(perception, LINE)
    got = perception.guidance_obstacles(0.3, PoseEnu(0.3, 9.0, 0.0, 0.0))
    assert got.x_m.shape == (1, 8)
    assert got.valid[0].tolist() == [True] * 6 + [False] * 2
    np.testing.assert_allclose(got.x_m[0, :6], [x for x, _, _ in LINE], atol=0.1)
    assert (got.x_m[0, 6:] == 0.0).all()


@pytest.mark.unit
def test_the_service_feed_cuts_at_the_vehicle_position_from_real_messages() -> None:
    """PerceptionFeed: OBSTACLE_DISTANCE messages in, the slots nearest to where the vehicle
    is now out (the service passes its position with every setpoint)."""
    feed = PerceptionFeed(PerceptionConfig(max_obstacles=2))
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=158)
    for k, cylinder in enumerate(reversed(LINE)):
        f = _scan(PoseEnu(0.05 * k, 0.0, 0.0, 0.0), [cylinder]).to_obstacle_distance_fields()
        msg = mavlink.MAVLink_obstacle_distance_message(
            50_000 * k, mavlink.MAV_DISTANCE_SENSOR_LASER, f.distances_cm, f.increment_deg,
            f.min_distance_cm, f.max_distance_cm, f.increment_f_deg, f.angle_offset_deg,
            f.frame,
        )
        parsed = mavlink.MAVLink(None).parse_buffer(msg.pack(encoder))
        assert parsed is not None
        assert feed.on_scan(parsed[0], 0.05 * k, 0.0, 0.0, 0.0, wall_s=float(k))
    assert _centres(feed.obstacles(0.3, 0.0, 0.0)) == pytest.approx([1.5, 3.0], abs=0.1)
    assert _centres(feed.obstacles(0.3, 8.0, 0.0)) == pytest.approx([7.5, 9.0], abs=0.1)


@pytest.mark.unit
def test_perception_section_reaches_the_tracker(tmp_path: Path) -> None:
    path = tmp_path / "service.yaml"
    path.write_text(
        "perception:\n  max_obstacles: 4\n  timeout_s: 1.5\n  ring_bin_deg: 2.0\n"
        "  velocity_gain: 0.0\n"
    )
    config = load_service_config(path).perception.to_config()
    assert config.max_obstacles == 4
    assert config.timeout_s == 1.5
    assert config.ring_bin_rad == pytest.approx(math.radians(2.0))
    assert config.velocity_gain == 0.0
    assert config.gate_m == PerceptionConfig().gate_m  # the rest at the defaults


@pytest.mark.unit
def test_shipped_and_empty_configs_give_the_tracker_defaults(tmp_path: Path) -> None:
    assert load_service_config(default_config_path()).perception.to_config() == PerceptionConfig()
    path = tmp_path / "service.yaml"
    path.write_text("{}\n")
    assert load_service_config(path).perception.to_config() == PerceptionConfig()


@pytest.mark.unit
def test_perception_problems_name_the_field_and_line(tmp_path: Path) -> None:
    path = tmp_path / "service.yaml"
    path.write_text(
        "perception:\n  max_obstacles: 0\n  smoothing: 1.5\n  gate_m: -1\n"
        "  ring_bin_deg: 20\n  max_speed_mps: -2\n  velocity_gain: 2\n"
    )
    with pytest.raises(ConfigError) as info:
        load_service_config(path)
    text = "\n".join(info.value.problems)
    assert f"{path}:2: perception.max_obstacles: expected 1..64, got 0" in text
    assert f"{path}:3: perception.smoothing: expected (0, 1], got 1.5" in text
    assert f"{path}:4: perception.gate_m: expected a positive number, got -1.0" in text
    assert f"{path}:5: perception.ring_bin_deg: expected 0.1..10 degrees, got 20.0" in text
    assert f"{path}:6: perception.max_speed_mps: expected a number >= 0, got -2.0" in text
    assert f"{path}:7: perception.velocity_gain: expected [0, 1], got 2.0" in text


@pytest.mark.unit
def test_unknown_perception_key_is_an_error_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "service.yaml"
    path.write_text("perception:\n  max_obstacle: 4\n")
    with pytest.raises(ConfigError) as info:
        load_service_config(path)
    assert "max_obstacle" in info.value.problems[0]
    assert ":2:" in info.value.problems[0]


@pytest.mark.unit
def test_the_batch_loop_reads_the_same_section() -> None:
    loop = ServiceLoop.from_service_config()
    shipped = load_service_config(default_config_path()).perception.to_config()
    assert loop.perception == shipped


@pytest.mark.integration  # build_service opens the service's UDP socket
def test_the_built_service_feed_has_the_configured_slots() -> None:
    config = ServiceConfig(perception=PerceptionSection(max_obstacles=5))
    service = build_service(config, url=f"udpin:127.0.0.1:{free_udp_port()}")
    try:
        assert service.feed.obstacles(0.0, 0.0, 0.0).x_m.shape == (1, 5)
    finally:
        service.link.close()
