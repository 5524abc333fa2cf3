"""The per-scan float paths of perception against their numpy forms: the same numbers."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from geoavoid_mav.guidance.laws import SCALAR_OPS
from geoavoid_mav.perception import (
    DetectionConfig,
    Perception,
    PoseEnu,
    RangeScan,
    RejectReason,
    ScanFrame,
    ScanRejectedError,
)
from geoavoid_mav.perception import detect as detect_module
from geoavoid_mav.perception.detect import _unwrap, world_directions_rad
from geoavoid_mav.perception.geometry import nearest_return_m
from sitl.sensors.range import RangeSensor, RangeSensorConfig


def _decode(distances: object) -> RangeScan:
    return RangeScan.from_obstacle_distance_fields(
        distances, 0, 5.0, -177.5, 20, 500, 12, 1.25  # type: ignore[arg-type]
    )


def test_decode_fast_path_equals_the_per_element_check() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        cm = rng.choice([0, 5, 19, 20, 21, 250, 499, 500, 501, 65534, 65535], 72)
        cm = np.where(rng.random(72) < 0.5, rng.integers(0, 65536, 72), cm)
        fast = _decode(tuple(int(v) for v in cm))  # plain ints: the fast path
        slow = _decode(cm.astype(np.int64))  # numpy ints: element by element
        np.testing.assert_array_equal(fast.distances_m, slow.distances_m)
        np.testing.assert_array_equal(fast.bearings_rad, slow.bearings_rad)
        assert np.isnan(fast.distances_m).sum() == (cm == 65535).sum()
        assert np.isposinf(fast.distances_m).sum() == ((cm > 500) & (cm != 65535)).sum()


@pytest.mark.parametrize("bad", [65536, -1, 1.5, math.nan, None])
def test_decode_names_the_bad_element_among_plain_ints(bad: object) -> None:
    distances: list[object] = [300] * 72
    distances[41] = bad
    with pytest.raises(ScanRejectedError) as info:
        _decode(distances)
    assert info.value.reason is RejectReason.BAD_DISTANCE
    assert "distances[41]" in str(info.value)


def test_unwrap_equals_numpy() -> None:
    rng = np.random.default_rng(4)
    for _ in range(2000):
        n = int(rng.integers(1, 12))
        steps = rng.choice([0.087, -0.087, math.pi, -math.pi, 2 * math.pi, 7.0, -4.0], n)
        angles = np.cumsum(steps * rng.choice([1.0, 0.0, 0.3], n)) + rng.uniform(-3, 3)
        ours = _unwrap(angles.tolist())
        np.testing.assert_allclose(ours, np.unwrap(angles), rtol=0.0, atol=1e-12)
        assert all(abs(b - a) <= math.pi + 1e-12 for a, b in itertools.pairwise(ours))


def test_nearest_return_scalar_equals_numpy() -> None:
    rng = np.random.default_rng(5)
    n = 5000
    d = rng.uniform(0.0, 6.0, n)
    r = rng.uniform(0.05, 2.0, n)
    delta_c = rng.uniform(-math.pi, math.pi, n)
    hw = rng.choice([0.0, 0.0436, 0.3, math.pi / 2], n)
    # At the tangent and inside the circle too.
    d[:500] = r[:500] * rng.uniform(0.0, 1.0, 500)
    delta_c[500:1000] = np.arcsin(np.minimum(r[500:1000] / np.maximum(d[500:1000], r[500:1000]),
                                             1.0)) + hw[500:1000]
    batch = nearest_return_m(d, delta_c, r, hw)
    one = [nearest_return_m(float(a), float(b), float(c), float(e), ops=SCALAR_OPS)
           for a, b, c, e in zip(d, delta_c, r, hw, strict=True)]
    assert all(type(v) is float for v in one)
    np.testing.assert_allclose(one, batch, rtol=0.0, atol=1e-12)
    assert np.isinf(batch).sum() > 100
    assert (batch == 0.0).sum() >= 500


def _reference_known_free(
    directions: np.ndarray, ranges: np.ndarray, reach: float, n_bins: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per bin, from the geometry: a bin is covered by a sector when its centre lies within
    ``reach`` of the sector's direction (1e-9 rad tolerance); known by a hit or free one."""
    bins = np.arange(n_bins) * (2.0 * math.pi / n_bins)
    inside = np.abs(np.angle(np.exp(1j * (bins[None, :] - directions[:, None])))) <= reach + 1e-9
    seen = ~np.isnan(ranges)
    return (inside & seen[:, None]).any(0), (inside & np.isposinf(ranges)[:, None]).any(0)


@pytest.mark.parametrize("layout", ["full", "partial", "reversed", "irregular", "wide"])
def test_coverage_bit_masks_equal_the_per_bin_geometry(layout: str) -> None:
    """The integer-bin coverage ring (runs of sectors as arcs of bits) against a direct per-bin
    computation, on scans with hits, free sectors and dropouts; unknown is never free."""
    rng = np.random.default_rng(11)
    n_bins = 360
    for trial in range(60):
        if layout == "full":
            n, step, offset = 72, 5.0, float(rng.uniform(-180, 180))
        elif layout == "partial":
            n, step, offset = 36, 5.0, float(rng.uniform(-180, 180))
        elif layout == "reversed":
            n, step, offset = 72, -5.0, float(rng.uniform(-180, 180))
        elif layout == "wide":
            n, step, offset = 8, 45.0, float(rng.uniform(-180, 180))
        else:
            n, step, offset = 20, 7.0, float(rng.uniform(-180, 180))
        cm = rng.choice([150, 320, 499, 501, 65535], n, p=[0.2, 0.2, 0.1, 0.35, 0.15])
        scan = RangeScan.from_obstacle_distance_fields(
            [int(v) for v in cm], 0, step, offset, 20, 500, 12, 0.0
        )
        if layout == "irregular":  # not evenly spaced: the per-sector path
            jitter = rng.uniform(-0.02, 0.02, n)
            scan = RangeScan(
                0.0, scan.bearings_rad + jitter, scan.distances_m, ScanFrame.BODY_FRD, 0.2, 5.0,
                math.radians(abs(step)),
            )
        pose = PoseEnu(0.0, 0.3, -0.2, float(rng.uniform(-math.pi, math.pi)))
        perception = Perception()
        perception.add_scan(scan, pose)
        directions = np.asarray(world_directions_rad(scan, pose))
        reach = max(scan.sector_width_rad / 2.0, math.pi / n_bins)
        known, free = _reference_known_free(directions, scan.distances_m, reach, n_bins)
        _, ring = perception.fused_ring(0.0, pose)
        np.testing.assert_array_equal(~np.isnan(ring), known, err_msg=f"trial {trial}")
        np.testing.assert_array_equal(np.isposinf(ring), free & ~np.isfinite(ring))
        for _ in range(5):
            direction = float(rng.uniform(-4.0, 4.0))
            half = float(rng.choice([0.0, 0.05, 0.35, 1.0, 4.0]))
            bins = np.arange(n_bins) * (2.0 * math.pi / n_bins)
            cone = np.abs(np.angle(np.exp(1j * (bins - direction)))) <= max(
                half, math.pi / n_bins
            ) + 1e-9
            expected = np.count_nonzero(cone & ~known) / np.count_nonzero(cone)
            assert perception.unknown_fraction(direction, half, 0.0) == pytest.approx(
                expected, abs=1e-12
            )


def test_a_cluster_that_holds_no_gap_skips_the_hidden_nearest_search_safely(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """detect_raw tells the estimate when a cluster cannot hold a gap (no bridged dropout,
    touching sectors); the full search for a gap hiding the nearest point must find none in
    those clusters, so both give the same detections, while clusters that bridge a dropout
    are still searched (and some hide their nearest)."""
    rng = np.random.default_rng(17)
    sensor = RangeSensor(RangeSensorConfig(noise_std_m=0.01, dropout_prob=0.08), rng)
    cfg = DetectionConfig()
    cases = []
    for _ in range(40):
        x, y, psi = (float(v) for v in rng.uniform(-3.0, 3.0, 3))
        ox, oy = x + rng.uniform(-4.0, 4.0, 6), y + rng.uniform(-4.0, 4.0, 6)
        scan = sensor.scan(0.0, x, y, psi, ox, oy, rng.uniform(0.2, 1.5, 6))
        cases.append((scan, PoseEnu(0.0, x, y, psi)))
    original = detect_module._estimate
    skipped: list[bool] = []

    def counting(*args: object) -> object:
        skipped.append(not args[6])
        return original(*args)  # type: ignore[arg-type]

    monkeypatch.setattr(detect_module, "_estimate", counting)
    fast = [detect_module.detect(scan, pose, cfg) for scan, pose in cases]

    def searching(*args: object) -> object:
        return original(*args[:6], True)  # type: ignore[arg-type]

    monkeypatch.setattr(detect_module, "_estimate", searching)
    hidden_original = detect_module._hidden_nearest
    hidden: list[object] = []

    def hiding(*args: object) -> object:
        found = hidden_original(*args)  # type: ignore[arg-type]
        hidden.append(found)
        return found

    monkeypatch.setattr(detect_module, "_hidden_nearest", hiding)
    full = [detect_module.detect(scan, pose, cfg) for scan, pose in cases]
    assert fast == full
    assert sum(skipped) >= 40  # clusters without a gap skip the search
    assert len(skipped) - sum(skipped) >= 40  # the others are still searched
    assert any(found is not None for found in hidden)  # and some gaps hide the nearest
