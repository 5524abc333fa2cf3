"""Flights over links that drop, delay, reorder and cut (issue 13's figures); prints one JSON
object with the counts and the seeds.

    python bench/bench_links.py                  # the whole set: 84 flights (about 40 min, 2 jobs)
    python bench/bench_links.py --runs 3         # 3 seeds per cell instead of 10
    python bench/bench_links.py --tiny           # one burst-loss flight (the suite runs this)

Each flight is ``geoavoid sim MISSION --world WORLD --autopilot A --seed N --no-rrd --link-*``
(SITL, relay and service as subprocesses on loopback; the operator's upload and start cross the
faulty link to the service). ``--seed N`` seeds the world's sensor noise and the relay's fault
draws. Scenarios:

- ``loss20_jitter``: 20 % loss each way, 50 +/- 30 ms delay (the jitter reorders datagrams;
  the SITL runs real-time), both paper examples x both autopilots x seeds 1..runs. Target: all
  reach T, no collision, upload + start succeed at the first try in every flight.
- ``loss30_burst2``: 30 % loss each way in bursts of 2 datagrams on average (Gilbert-Elliott),
  lockstep, the same matrix. Target: >= 95 % reach T, 0 collisions, every other flight ends
  STOPPED with its reason named.
- ``cut2``: the link cut both ways for 2 s of simulated time, 5 s into tracking, example 1,
  both autopilots: held, resumed (GA_RESUME_T 3 s), T reached.
- ``cut6``: the same with 6 s: STOPPED, and the vehicle held within 1.5 m (``held_drift_m``:
  from where it came to rest after the cut to the end, from the SITL's truth; also
  ``stopping_drift_m``, from where its last setpoint reached it: the autopilot's offboard-loss
  timeout of coasting plus its braking).

Per flight: ``success`` (summary.json), ``collided``, ``stop_reason``, ``final_phase``,
``resumes`` (the service's "resumed" events), ``upload_retries`` (whole-upload repeats the sim
had to make: 0 means the upload's own per-request retries sufficed), ``least_clearance_m``
(the least centre distance minus obstacle and vehicle radii), ``wall_s``.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sitl.autopilot.truth import read_truth

REPO = Path(__file__).resolve().parents[1]
PY = [sys.executable, "-m", "geoavoid_mav"]
FLIGHT_TIMEOUT_S = 900.0
AUTOPILOTS = ("px4", "ardupilot")
EXAMPLES = (1, 2)
REACH_TARGET = 0.95  # loss30_burst2: at least this fraction reaches T
HELD_WITHIN_M = 1.5  # cut6: drift after the setpoints stopped
REST_SPEED_MPS = 0.2  # at rest below this
STALE_SETPOINT_MS = 500.0  # a setpoint this old (simulated ms) in the truth: the stream stopped

SCENARIOS: dict[str, tuple[str, ...]] = {
    "loss20_jitter": ("--link-loss", "0.2", "--link-delay-ms", "50", "--link-jitter-ms", "30"),
    "loss30_burst2": ("--link-loss", "0.3", "--link-burst", "2"),
    "cut2": ("--link-cut-at-s", "5", "--link-cut-s", "2"),
    "cut6": ("--link-cut-at-s", "5", "--link-cut-s", "6"),
}


@dataclass(frozen=True)
class Job:
    scenario: str
    example: int
    autopilot: str
    seed: int


def load_average() -> float:
    """The 1-minute load average (NaN where /proc/loadavg is missing)."""
    try:
        return float(Path("/proc/loadavg").read_text(encoding="ascii").split()[0])
    except (OSError, ValueError, IndexError):
        return math.nan


def held_drift_m(truth_path: Path) -> tuple[float, float]:
    """(stopping, resting) drift: how far the vehicle moved from where it was when the last
    setpoint before the cut arrived to the end of the flight (the SITL's truth: the first row
    whose setpoint is over 0.5 s old marks the cut; the setpoint it holds marks where the
    stream stopped), and from where it first came to rest after that (< 0.2 m/s) to the end."""
    truth = read_truth(truth_path)
    t_ms = np.asarray(truth.columns["t_s"]) * 1e3
    sp_ms = np.asarray(truth.columns["sp_time_ms"])
    stamped = np.isfinite(sp_ms) & (sp_ms >= 0.0)  # -1: no setpoint yet
    stale = np.flatnonzero(stamped & (t_ms - sp_ms > STALE_SETPOINT_MS))
    if stale.size == 0:
        return math.nan, math.nan
    start = int(np.flatnonzero(sp_ms == sp_ms[stale[0]])[0])
    x, y = truth.columns["x_m"], truth.columns["y_m"]
    speed = np.hypot(truth.columns["vx_mps"], truth.columns["vy_mps"])
    resting = np.flatnonzero(speed[start:] < REST_SPEED_MPS)
    rest = start + int(resting[0]) if resting.size else len(x) - 1
    stop_m = math.hypot(float(x[-1] - x[start]), float(y[-1] - y[start]))
    rest_m = math.hypot(float(x[-1] - x[rest]), float(y[-1] - y[rest]))
    return round(stop_m, 3), round(rest_m, 3)


def fly(job: Job, root: Path) -> dict[str, object]:
    out = root / f"{job.scenario}-ex{job.example}-{job.autopilot}-s{job.seed}"
    mission = REPO / "configs" / "missions" / f"paper_example{job.example}.yaml"
    world = REPO / "configs" / "worlds" / f"paper_example{job.example}.yaml"
    t0 = time.monotonic()
    proc = subprocess.run(
        [*PY, "sim", str(mission), "--world", str(world), "--autopilot", job.autopilot,
         "--seed", str(job.seed), "--no-rrd", "--out", str(out), *SCENARIOS[job.scenario]],
        capture_output=True, text=True, timeout=FLIGHT_TIMEOUT_S, check=False,
        env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=REPO,
    )
    record: dict[str, object] = {
        "scenario": job.scenario, "example": job.example, "autopilot": job.autopilot,
        "seed": job.seed, "rc": proc.returncode, "wall_s": round(time.monotonic() - t0, 1),
        "upload_retries": proc.stderr.count("upload failed over the faulty link"),
    }
    summary_path = out / "summary.json"
    if not summary_path.is_file():
        record.update(success=False, collided=None, stop_reason="no summary",
                      error=proc.stderr.strip().splitlines()[-1:] or [""])
        return record
    summary = json.loads(summary_path.read_text(encoding="utf-8"))
    radius = float(summary["vehicle_radius_m"])
    clearances = [float(o["min_distance_m"]) - float(o["radius_m"]) - radius
                  for o in summary["obstacles"]]
    record.update(
        success=bool(summary["success"]),
        collided=bool(summary["collided"]),
        reached_target=bool(summary["reached_target"]),
        stop_reason=summary.get("stop_reason", ""),
        final_phase=summary.get("final_phase", ""),
        resumes=sum(1 for e in summary.get("events", []) if str(e["event"]).startswith("resumed")),
        least_clearance_m=round(min(clearances), 3) if clearances else None,
        flight_time_s=summary.get("flight_time_s"),
    )
    if job.scenario == "cut6" and (out / "truth.csv").is_file():
        record["stopping_drift_m"], record["held_drift_m"] = held_drift_m(out / "truth.csv")
    return record


def judge(scenario: str, flights: list[dict[str, object]]) -> dict[str, object]:
    """The scenario's counts, with the seeds of every flight that missed, and its verdict."""
    n = len(flights)
    reached = [f for f in flights if f.get("success")]
    collided = [f for f in flights if f.get("collided")]
    missed = [f for f in flights if not f.get("success")]
    stopped = [f for f in missed if f.get("final_phase") == "STOPPED" and f.get("stop_reason")]
    reasons: dict[str, int] = {}
    for f in missed:
        key = f"{f.get('final_phase')}: {f.get('stop_reason')}"
        reasons[key] = reasons.get(key, 0) + 1
    first_try = [f for f in flights
                 if f.get("upload_retries") == 0 and f.get("stop_reason") != "no summary"]
    out: dict[str, object] = {
        "flights": n,
        "reached_T": len(reached),
        "collisions": len(collided),
        "upload_start_first_try": len(first_try),
        "resumed_flights": sum(1 for f in flights if (f.get("resumes") or 0) > 0),
        "not_reached": reasons,
        "missed": [
            {k: f.get(k) for k in ("example", "autopilot", "seed", "final_phase", "stop_reason")}
            for f in missed
        ],
        "least_clearance_m": min(
            (float(f["least_clearance_m"]) for f in flights
             if f.get("least_clearance_m") is not None), default=None),
    }
    if scenario == "loss20_jitter":
        ok = len(reached) == n and not collided and len(first_try) == n
    elif scenario == "loss30_burst2":
        ok = len(reached) >= REACH_TARGET * n and not collided and len(stopped) == len(missed)
    elif scenario == "cut2":
        ok = len(reached) == n and all((f.get("resumes") or 0) > 0 for f in flights)
    else:
        drifts = [f.get("held_drift_m") for f in flights]
        out["held_drift_m"] = drifts
        out["stopping_drift_m"] = [f.get("stopping_drift_m") for f in flights]
        ok = (not reached and not collided and len(stopped) == n
              and all(d is not None and d <= HELD_WITHIN_M for d in drifts))
    out["target_met"] = bool(ok)
    return out


def jobs_for(args: argparse.Namespace) -> list[Job]:
    if args.tiny:
        return [Job("loss30_burst2", 1, "px4", 1)]
    seeds = range(1, args.runs + 1)
    out: list[Job] = []
    for scenario in args.scenarios:
        if scenario in ("cut2", "cut6"):
            out += [Job(scenario, 1, autopilot, 1) for autopilot in AUTOPILOTS]
            continue
        out += [Job(scenario, example, autopilot, seed)
                for example in EXAMPLES for autopilot in AUTOPILOTS for seed in seeds]
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10, help="seeds per cell (default 10)")
    parser.add_argument("--jobs", type=int, default=2, help="flights at once (default 2)")
    parser.add_argument("--scenarios", nargs="+", choices=tuple(SCENARIOS),
                        default=list(SCENARIOS), help="which scenarios (default all)")
    parser.add_argument("--tiny", action="store_true", help="one burst-loss flight")
    parser.add_argument("--out", type=Path, default=None,
                        help="keep each flight's directory here (default: a temporary one)")
    args = parser.parse_args()
    jobs = jobs_for(args)
    load_before = load_average()
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="bench-links-") as tmp:
        root = args.out if args.out is not None else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            flights = list(pool.map(lambda job: fly(job, root), jobs))
    by_scenario: dict[str, list[dict[str, object]]] = {}
    for flight in flights:
        by_scenario.setdefault(str(flight["scenario"]), []).append(flight)
    result = {
        "bench": "links",
        "runs_per_cell": 1 if args.tiny else args.runs,
        "jobs": args.jobs,
        "load_before": load_before,
        "load_after": load_average(),
        "wall_s": round(time.monotonic() - t0, 1),
        "scenarios": {name: {"flags": " ".join(SCENARIOS[name]), **judge(name, group)}
                      for name, group in by_scenario.items()},
        "flights": flights,
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
