"""The one integer-ratio rule for loop rates (geoavoid_mav.util.rates), and a loop using it."""

from __future__ import annotations

import pytest

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.util.rates import positive_rate_hz, steps_per
from sitl.vehicle import SimVehicle, VehicleParams


def test_steps_per_gives_the_whole_ratio() -> None:
    assert steps_per("physics_rate_hz", 1000, "control_rate_hz", 500) == 2
    assert steps_per("the SITL's step", 500, "guidance_rate_hz", 50.0) == 10
    assert steps_per("guidance_rate_hz", 50.0, "sensor rate_hz", 10.0) == 5
    assert steps_per("a", 200, "b", 200) == 1


@pytest.mark.parametrize(
    ("fast", "slow"), [(1000, 300), (500, 1000), (50.0, 20.0), (500, 0), (500, float("nan"))]
)
def test_steps_per_names_the_slow_rate(fast: float, slow: float) -> None:
    with pytest.raises(ConfigError, match="slow_hz_name"):
        steps_per("fast_hz_name", fast, "slow_hz_name", slow)


@pytest.mark.parametrize("bad", [0, -5, 2.5, True, "500", None])
def test_positive_rate_hz_refuses(bad: object) -> None:
    with pytest.raises(ConfigError, match="control_rate_hz"):
        positive_rate_hz("control_rate_hz", bad)


def test_the_vehicle_refuses_a_control_rate_that_does_not_divide() -> None:
    with pytest.raises(ConfigError, match="control_rate_hz: 300 Hz does not divide"):
        SimVehicle(VehicleParams(), (0.0, 0.0), 0.0, physics_rate_hz=1000, control_rate_hz=300)
    SimVehicle(VehicleParams(), (0.0, 0.0), 0.0, physics_rate_hz=1000, control_rate_hz=250)
