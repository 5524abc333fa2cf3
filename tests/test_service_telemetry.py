"""Telemetry messages and the altitude hold of the service's setpoints."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.guidance import Diagnostics
from geoavoid_mav.service.telemetry import named_values, statustext


def roundtrip(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    (decoded,) = mavlink.MAVLink(None).parse_buffer(msg.pack(encoder))
    return decoded


def diagnostics(**values: float) -> Diagnostics:
    fields = {name: np.zeros(1) for name in Diagnostics.__dataclass_fields__}
    for name in ("obstacle_valid", "avoid_law", "saturated"):
        fields[name] = np.zeros(1, dtype=bool)
    for name, value in values.items():
        fields[name] = np.array([value])
    return Diagnostics(**fields)


def test_named_values_carry_the_paper_quantities() -> None:
    diag = diagnostics(
        d_m=2.9, alpha_rad=0.12, beta_rad=0.56, e_rad=0.44, e1_m=0.05, e2_m=-0.3, e3_rad=math.nan,
        obstacle_valid=True,
    )
    msgs = [roundtrip(m) for m in named_values(123456, diag)]
    got = {m.name: m.value for m in msgs}
    assert list(got) == ["D_t", "alpha", "beta", "e", "e1", "e2", "e3"]
    assert got["D_t"] == pytest.approx(2.9)
    assert got["e"] == pytest.approx(0.44)
    assert got["e2"] == pytest.approx(-0.3)
    assert got["e3"] == 0.0  # a NaN never goes on the wire
    assert {m.time_boot_ms for m in msgs} == {123456}


def test_named_values_leave_out_the_obstacle_quantities_when_none_governs() -> None:
    # The telemetry budget: D_t, alpha, beta and e mean nothing without a governing obstacle.
    diag = diagnostics(d_m=0.0, alpha_rad=0.0, beta_rad=0.0, e_rad=0.0, e1_m=0.05, e2_m=-0.3)
    names = [roundtrip(m).name for m in named_values(5, diag)]
    assert names == ["e1", "e2", "e3"]
    # Right after an episode: D_t = 0 once, so a tool holding the last value sees it end.
    ended = [roundtrip(m) for m in named_values(5, diag, governed_before=True)]
    assert [(m.name, m.value) for m in ended][:1] == [("D_t", 0.0)]
    assert [m.name for m in ended][1:] == ["e1", "e2", "e3"]


def test_statustext_is_cut_to_fifty_characters() -> None:
    msg = roundtrip(statustext("geoavoid: " + "x" * 80, mavlink.MAV_SEVERITY_WARNING))
    assert len(msg.text) == 50
    assert msg.text.startswith("geoavoid: xxx")
    assert msg.severity == mavlink.MAV_SEVERITY_WARNING
