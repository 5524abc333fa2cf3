"""configs/service.yaml: the schema, its defaults, and errors that name the field and line."""

from __future__ import annotations

from pathlib import Path

import pytest

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.service.config import default_config_path, load_service_config
from geoavoid_mav.service.params import PARAM_SPECS, ParamStore


def test_shipped_config_loads_and_matches_param_defaults() -> None:
    config = load_service_config(default_config_path())
    assert config.connect == "udpin:0.0.0.0:14540"
    assert config.guidance_rate_hz == 50.0
    assert config.guidance["r_safe_margin_m"] == pytest.approx(0.2)
    # The file lists every GA_* parameter, at the table's default.
    assert set(config.guidance) == {spec.field for spec in PARAM_SPECS}
    store = ParamStore(config.guidance)
    for spec in PARAM_SPECS:
        assert store.value(spec.name) == pytest.approx(spec.default), spec.name


def test_empty_mapping_takes_every_default(tmp_path: Path) -> None:
    path = tmp_path / "service.yaml"
    path.write_text("{}\n")
    config = load_service_config(path)
    assert config.position_timeout_s == 0.5
    assert config.guidance == {}


def test_problems_name_field_and_line(tmp_path: Path) -> None:
    path = tmp_path / "service.yaml"
    path.write_text(
        "guidance_rate_hz: 50\nposition_timeout_s: -1\nrerun: sideways\nguidance:\n  k1: 0.0\n"
    )
    with pytest.raises(ConfigError) as info:
        load_service_config(path)
    text = "\n".join(info.value.problems)
    assert f"{path}:2: position_timeout_s: expected a positive number, got -1.0" in text
    assert f"{path}:3: rerun: expected spawn, connect or save:FILE, got 'sideways'" in text
    assert f"{path}:5: guidance.k1: 0 1/s outside [0.01, 20]" in text


def test_unknown_key_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "service.yaml"
    path.write_text("positon_timeout_s: 0.5\n")
    with pytest.raises(ConfigError) as info:
        load_service_config(path)
    assert "positon_timeout_s" in str(info.value.problems)
    assert ":1:" in info.value.problems[0]


def test_start_align_ms_is_checked_and_defaults_to_no_delay(tmp_path: Path) -> None:
    path = tmp_path / "service.yaml"
    path.write_text("{}\n")
    assert load_service_config(path).start_align_ms == 0  # a real vehicle arms at once
    path.write_text("start_align_ms: 1000\n")
    assert load_service_config(path).start_align_ms == 1000
    for line, bad in ((1, "-20"), (1, "70000")):
        path.write_text(f"start_align_ms: {bad}\n")
        with pytest.raises(ConfigError) as info:
            load_service_config(path)
        assert f"{path}:{line}: start_align_ms: expected 0..60000 ms, got {bad}" in "\n".join(
            info.value.problems
        )
    path.write_text("start_align_ms: 0.5\n")
    with pytest.raises(ConfigError) as info:
        load_service_config(path)
    assert "start_align_ms" in str(info.value.problems)
