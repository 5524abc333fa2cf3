"""``geoavoid sim --guidance paper|default``: the parameter set, kinematic and full model."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from geoavoid_mav.cli import main
from geoavoid_mav.guidance import GuidanceParams
from geoavoid_mav.service.config import default_config_path, load_service_config
from geoavoid_mav.service.params import ParamStore
from geoavoid_mav.sim.fullstack import _service_config_for, service_params
from geoavoid_mav.sim.run import example_files


@pytest.mark.unit
def test_the_full_models_service_config_carries_the_papers_ga_values(tmp_path: Path) -> None:
    """The service, built from the service.yaml sim writes (GuidanceParams.defaults(**GA_*)
    as the service does), flies paper() except the lead no GA_* parameter carries."""
    flags = _service_config_for(tmp_path, "paper")
    config = load_service_config(flags[1])
    flown = GuidanceParams.defaults(**ParamStore(config.guidance).guidance_fields())
    paper = GuidanceParams.paper()
    differing = {
        f.name for f in dataclasses.fields(GuidanceParams)
        if getattr(flown, f.name) != getattr(paper, f.name)
    }
    assert differing == {"lead_max_m"}  # no GA_* parameter: the service keeps its bounded lead
    assert flown.r_safe_margin_m == 0.0
    assert flown.barrier_rate_per_s == 0.0
    assert service_params("paper") == flown  # what the sim scores the flight with
    # The default set writes none of them: the shipped config's values stand (margin 0.2 m).
    default = load_service_config(_service_config_for(tmp_path / "d", "default")[1])
    shipped = load_service_config(default_config_path()).guidance
    assert {k: v for k, v in default.guidance.items() if k != "tlm_hz"} == {
        k: v for k, v in shipped.items() if k != "tlm_hz"
    }
    assert service_params("default").r_safe_margin_m == pytest.approx(0.2)


@pytest.mark.flight
def test_kinematic_sim_flies_the_papers_setting(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Example 1: the paper's setting rides the contact circle R_ob + R_mc = 1.35 m; the
    # service's default keeps its 0.2 m margin outside it (1.5844 m, docs/guidance.md).
    mission, world = example_files(1)
    argv = ["sim", str(mission), "--world", str(world), "--model", "kinematic",
            "--guidance", "paper", "--out", str(tmp_path)]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert not summary["collided"]
    assert [o["min_distance_m"] for o in summary["obstacles"]] == [1.35, 1.35]
