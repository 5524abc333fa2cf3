"""The service's latency rings: bounded whatever the flight's length, percentiles of the window."""

from __future__ import annotations

import math
import tracemalloc

import pytest

from geoavoid_mav.service.health import LATENCY_WINDOW, Counters

pytestmark = [pytest.mark.unit]


def test_latency_rings_stay_bounded_after_many_setpoints() -> None:
    """Three windows of setpoints (about an hour at 50 Hz) hold one window; the memory of the
    third window's samples is not added to what the first two left."""
    counters = Counters()
    tracemalloc.start()
    try:
        for i in range(2 * LATENCY_WINDOW):
            counters.add_latency(1e-3 + i * 1e-9, 5e-4)
        after_two, _ = tracemalloc.get_traced_memory()
        for i in range(LATENCY_WINDOW):
            counters.add_latency(2e-3 + i * 1e-9, 6e-4)
        after_three, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(counters.latency_s) == LATENCY_WINDOW
    assert len(counters.latency_cpu_s) == LATENCY_WINDOW
    assert counters.latency_measured == 3 * LATENCY_WINDOW
    # A list would have grown by 65 536 floats (> 2 MB with their slots): the ring by ~0.
    assert after_three - after_two < 64 * 1024


def test_latency_percentiles_are_those_of_the_newest_window() -> None:
    counters = Counters()
    assert math.isnan(counters.latency_ms().median_ms)
    assert math.isnan(counters.latency_ms(cpu=True).p99_ms)
    for _ in range(LATENCY_WINDOW):
        counters.add_latency(0.500, 0.400)  # an old slow stretch, pushed out below
    for i in range(LATENCY_WINDOW):
        counters.add_latency(0.001 * (1 + i % 100), 0.0005)  # 1..100 ms, evenly
    wall = counters.latency_ms()
    # Counted with the old stretch the median would be 100 ms and the p99 500 ms.
    assert 50.0 <= wall.median_ms <= 51.0
    assert 99.0 <= wall.p99_ms <= 100.0
    assert counters.latency_ms(cpu=True).median_ms == pytest.approx(0.5)


def test_a_short_flight_keeps_every_sample_as_before() -> None:
    counters = Counters()
    for ms in (3.0, 1.0, 2.0):
        counters.add_latency(ms * 1e-3, ms * 1e-4)
    assert list(counters.latency_s) == [3e-3, 1e-3, 2e-3]
    assert counters.latency_ms().median_ms == pytest.approx(2.0)
    assert counters.latency_ms().p99_ms == pytest.approx(3.0)
