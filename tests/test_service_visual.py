"""The rerun recording of a flight: save:FILE writes an .rrd that rerun reads back."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.service.visual import FrameLog, RerunSink
from tests.tools.rrd import entity_rows


def frame(t_s: float, governed: bool) -> FrameLog:
    nan = math.nan
    return FrameLog(
        t_s=t_s,
        x_m=2.0 * t_s * 0.81,
        y_m=2.0 * t_s * 0.58,
        psi_rad=0.62,
        ref_x_m=2.0 * t_s * 0.81 + 0.1,
        ref_y_m=2.0 * t_s * 0.58,
        obstacles=((6.5, 4.0, 1.0),) if governed else (),
        r_safe_m=0.55,
        D_t_m=3.0 if governed else nan,
        R_m=1.55 if governed else nan,
        alpha_rad=0.1 if governed else nan,
        beta_rad=0.54 if governed else nan,
        e_rad=0.44 if governed else nan,
        psi_mo_rad=0.5 if governed else nan,
        e1_m=0.01,
        e2_m=-0.02,
        e3_rad=0.003,
    )


def test_save_file_is_read_back_with_every_series(tmp_path: Path) -> None:
    out = tmp_path / "flight.rrd"
    sink = RerunSink(f"save:{out}")
    sink.log_mission([(0.0, 0.0), (21.0, 15.0)], (21.0, 15.0), 0.35)
    n = 50
    for i in range(n):
        sink.log(frame(0.02 * i, governed=i >= 20))
    sink.close()
    assert out.stat().st_size > 1000
    rows = entity_rows(out)
    assert rows["/world/vehicle"] == n
    assert rows["/series/e1"] == n
    # Avoidance quantities exist only while an obstacle governs (30 of the 50 ticks).
    assert rows["/series/alpha"] == 30
    assert rows["/series/D_t"] == 30
    assert "/world/cone" in rows
    assert "/world/path" in rows
    assert "/world/risk" in rows


def test_bad_target_names_the_flag() -> None:
    with pytest.raises(ConfigError, match="--rerun"):
        RerunSink("save:")
    with pytest.raises(ConfigError, match="--rerun"):
        RerunSink("nowhere")
