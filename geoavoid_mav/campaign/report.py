"""The campaign's JSON report: counts, success rate, clearance distribution, failing seeds.

Everything but the ``timing`` block is a function of (n, seed) alone, so two runs of the same
campaign give the same report minus ``timing`` (tests/test_campaign.py checks it).

Clearance of a scenario = least over its obstacles of (min centre distance D_t) - (R_ob + R_mc),
metres: negative is a collision, 0 is contact, the guidance's design margin is
r_safe_margin_m + lag_margin_m (0.35 m with the service defaults).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from geoavoid_mav.campaign import scenarios as dist
from geoavoid_mav.campaign.runner import Outcome, ScenarioResult
from geoavoid_mav.campaign.scenarios import ScenarioClass
from geoavoid_mav.sim.batch_sensing import SENSOR_NOISE_MODELLED, SENSOR_NOISE_NOTE

PERCENTILES = (0, 1, 5, 10, 25, 50, 75, 90, 95, 99, 100)
# Histogram bin edges [m]: 5 cm bins over the interesting range, open-ended outer bins.
HISTOGRAM_EDGES_M = tuple(round(-0.5 + 0.05 * k, 2) for k in range(61))  # -0.5 .. 2.5

SIMULATOR = {
    "name": "geoavoid_mav.sim.batch.run_batch",
    "what": ("Eq. (1)-(2) physics at 1 kHz, the SITL's inner cascade at 500 Hz, the ray-cast "
             "range sensor, the service's 50 Hz guidance tick (guidance_step, Eq. 7-33), "
             "scored by geoavoid_mav.sim.summary.score_flight; no MAVLink"),
    "sensor_noise_modelled": SENSOR_NOISE_MODELLED,
    "sensor_noise_note": SENSOR_NOISE_NOTE,
    "wind": "steady mean wind per scenario; no gusts (gust_mps 0)",
    "takeoff_flown": False,
}


def distribution() -> dict[str, Any]:
    """The scenario distribution (geoavoid_mav.campaign.scenarios), as numbers."""
    return {
        "classes": {
            "feasible": round(1.0 - dist.P_TARGET_BLOCKED - dist.P_GAP_TOO_NARROW, 6),
            "target_blocked": dist.P_TARGET_BLOCKED,
            "gap_too_narrow": dist.P_GAP_TOO_NARROW,
        },
        "path": {"length_m": list(dist.PATH_LENGTH_M), "p_filleted": dist.P_FILLETED,
                 "interior_waypoints": [1, 2], "turn_deg": list(dist.TURN_DEG),
                 "fillet_radius_m": list(dist.FILLET_RADIUS_M)},
        "obstacles": {"count": list(dist.OBSTACLE_COUNT),
                      "radius_m": list(dist.OBSTACLE_RADIUS_M),
                      "lateral_offset_m": dist.LATERAL_OFFSET_M,
                      "start_keepout_m": dist.START_KEEPOUT_M,
                      "target_keepout_m": dist.TARGET_KEEPOUT_M,
                      "ring_count": list(dist.RING_COUNT),
                      "ring_radius_m": list(dist.RING_RADIUS_M),
                      "ring_gap_m": list(dist.GAP_M)},
        "wind_speed_mps": [0.0, dist.WIND_MAX_MPS],
        "sensor_noise_std_m": [0.0, dist.NOISE_STD_MAX_M],
        "speed_mps": dist.SPEED_MPS,
        "altitude_m": dist.ALTITUDE_M,
    }


def replay_command(seed: int, index: int) -> str:
    """The command line that flies scenario ``index`` of campaign ``seed`` alone."""
    return f"geoavoid campaign --seed {seed} --replay {index}"


def sim_command(mission_path: Path, world_path: Path, scenario_seed: int) -> str:
    """The full-stack ``geoavoid sim`` line for a scenario's written files."""
    return f"geoavoid sim {mission_path} --world {world_path} --seed {scenario_seed}"


def _reason(result: ScenarioResult) -> str:
    if result.outcome is Outcome.SUCCESS:
        return "reached"  # an infeasible scenario reported reached: impossible without contact
    return result.outcome.value


def _counts(results: Sequence[ScenarioResult]) -> dict[str, int]:
    counts = {o.value: 0 for o in Outcome}
    for r in results:
        counts[r.outcome.value] += 1
    counts["total"] = len(results)
    counts["as_expected"] = sum(r.as_expected for r in results)
    return counts


def clearance_distribution(values_m: Sequence[float]) -> dict[str, Any]:
    """Percentiles and a histogram of per-scenario clearances [m] (NaNs left out)."""
    v = np.array([x for x in values_m if math.isfinite(x)], dtype=np.float64)
    edges = np.array(HISTOGRAM_EDGES_M)
    if v.size == 0:
        return {"count": 0, "percentiles_m": {}, "histogram": None}
    inner, _ = np.histogram(np.clip(v, edges[0], edges[-1]), bins=edges)
    return {
        "definition": "min over obstacles of min_distance_m - (radius_m + vehicle_radius_m)",
        "count": int(v.size),
        "mean_m": round(float(v.mean()), 4),
        "percentiles_m": {f"p{p}": round(float(np.percentile(v, p)), 4) for p in PERCENTILES},
        "histogram": {
            "edges_m": list(HISTOGRAM_EDGES_M),
            "counts": [int(c) for c in inner],
            "note": "values outside the edges are counted in the first / last bin",
        },
    }


def build_report(
    results: Sequence[ScenarioResult],
    *,
    n: int,
    seed: int,
    jobs: int,
    chunk: int,
    wall_time_s: float,
    failure_files: dict[int, tuple[Path, Path]],
) -> dict[str, Any]:
    """The report's JSON object (see docs/campaign.md for every field)."""
    by_class: dict[str, Any] = {}
    for klass in ScenarioClass:
        part = [r for r in results if r.scenario_class is klass]
        by_class[klass.value] = {
            "expected": ("success" if klass.feasible else "safe_stop"),
            **_counts(part),
        }
    feasible = [r for r in results if r.scenario_class.feasible]
    failures = []
    for r in results:
        if r.as_expected:
            continue
        entry: dict[str, Any] = {
            "index": r.index,
            "seed": r.seed,
            "class": r.scenario_class.value,
            "shape": r.shape,
            "expected": r.expected.value,
            "outcome": r.outcome.value,
            "reason": _reason(r),
            "stop_cause": r.stop_cause,
            "min_clearance_m": r.min_clearance_m,
            "arrival_error_m": r.summary["arrival_error_m"],
            "flight_time_s": r.summary["flight_time_s"],
            "diagnosis": r.diagnosis,
            "replay": replay_command(seed, r.index),
        }
        if r.index in failure_files:
            mission_path, world_path = failure_files[r.index]
            entry["sim"] = sim_command(mission_path, world_path, r.seed)
        failures.append(entry)
    collisions = sum(r.outcome is Outcome.COLLISION for r in results)
    feasible_ok = all(r.outcome is Outcome.SUCCESS for r in feasible)
    success = sum(r.outcome is Outcome.SUCCESS for r in results)
    return {
        "campaign": {"n": n, "seed": seed, "distribution": distribution()},
        "simulator": SIMULATOR,
        "passed": bool(collisions == 0 and feasible_ok),
        "counts": {**_counts(results), "by_class": by_class},
        "success_rate": round(success / len(results), 6) if results else 0.0,
        "feasible_success_rate": (
            round(sum(r.outcome is Outcome.SUCCESS for r in feasible) / len(feasible), 6)
            if feasible else None),
        "clearance_m": {
            "all": clearance_distribution([r.min_clearance_m for r in results]),
            **{klass.value: clearance_distribution(
                [r.min_clearance_m for r in results if r.scenario_class is klass])
               for klass in ScenarioClass},
        },
        "failures": failures,
        "failure_mechanisms": _mechanisms(failures),
        "scenarios": [
            {"index": r.index, "seed": r.seed, "class": r.scenario_class.value,
             "shape": r.shape, "outcome": r.outcome.value, "stop_cause": r.stop_cause,
             "min_clearance_m": r.min_clearance_m, "summary": r.summary}
            for r in results
        ],
        "timing": {
            "jobs": jobs,
            "chunk": chunk,
            "wall_time_s": round(wall_time_s, 3),
            "scenarios_per_s": round(len(results) / wall_time_s, 4) if wall_time_s > 0 else None,
        },
    }


def _mechanisms(failures: Sequence[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """Failures counted by class and diagnosed mechanism."""
    out: dict[str, dict[str, int]] = {}
    for f in failures:
        per_class = out.setdefault(f["class"], {})
        mechanism = f["diagnosis"]["mechanism"]
        per_class[mechanism] = per_class.get(mechanism, 0) + 1
    return {k: dict(sorted(v.items())) for k, v in sorted(out.items())}


def write_report(report: dict[str, Any], path: Path) -> Path:
    """Write the report as JSON (NaN written as null, so strict parsers read it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_finite(report), indent=1) + "\n", encoding="utf-8")
    return path


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
