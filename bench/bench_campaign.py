"""Speed and outcome of the safety campaign (geoavoid campaign); prints one JSON object.

    python bench/bench_campaign.py                   # the 1000-scenario campaign, seed 1
    python bench/bench_campaign.py --n 40 --jobs 2   # a smaller one
    python bench/bench_campaign.py --n 1000 --jobs 2 --executor dask   # a Dask LocalCluster

The same code path as ``geoavoid campaign --n N --seed S``: scenarios flown on the batch
simulator in chunks over ``--jobs`` worker processes (``--executor dask``: a LocalCluster of
``--jobs`` workers, or the scheduler at ``--address``), the report written to ``--out``.
``scenarios_per_s`` is per wall second; ``scenarios_per_cpu_s`` per CPU second of this process
and its workers (the machine is shared, so the wall figure also counts waiting for a core).
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

from geoavoid_mav.campaign.report import build_report, write_report
from geoavoid_mav.campaign.runner import (
    Executor,
    Progress,
    default_chunk,
    default_jobs,
    run_scenarios,
)


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--chunk", type=int, default=None)
    parser.add_argument("--out", default="geoavoid-campaign/bench-report.json")
    parser.add_argument("--executor", choices=[e.value for e in Executor], default="local")
    parser.add_argument("--address", default=None, help="Dask scheduler (--executor dask)")
    args = parser.parse_args()
    jobs = args.jobs or default_jobs()
    chunk = args.chunk or default_chunk(args.n, jobs)
    cpu0 = _cpu_s()
    t0 = time.monotonic()
    results = run_scenarios(args.seed, args.n, jobs=jobs, chunk=chunk,
                            on_progress=Progress(args.n).update,  # on stderr
                            executor=Executor(args.executor), address=args.address)
    wall = time.monotonic() - t0
    cpu = _cpu_s() - cpu0
    report = build_report(results, n=args.n, seed=args.seed, jobs=jobs, chunk=chunk,
                          wall_time_s=wall, failure_files={})
    out = write_report(report, Path(args.out))
    counts = report["counts"]
    print(json.dumps({
        "bench": "campaign",
        "n": args.n,
        "seed": args.seed,
        "executor": args.executor,
        "jobs": jobs,
        "chunk": chunk,
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "scenarios_per_s": round(args.n / wall, 3),
        "scenarios_per_cpu_s": round(args.n / cpu, 3) if cpu > 0 else None,
        "passed": report["passed"],
        "counts": {k: v for k, v in counts.items() if k != "by_class"},
        "by_class": counts["by_class"],
        "feasible_success_rate": report["feasible_success_rate"],
        "clearance_percentiles_m": report["clearance_m"]["all"]["percentiles_m"],
        "failure_mechanisms": report["failure_mechanisms"],
        "failures": [
            {**{k: f[k] for k in ("index", "class", "reason", "min_clearance_m",
                                  "arrival_error_m", "replay")},
             "mechanism": f["diagnosis"]["mechanism"]}
            for f in report["failures"]
        ],
        "report": str(out),
    }))


if __name__ == "__main__":
    main()
