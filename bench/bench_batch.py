"""Speed of the batch simulator (geoavoid_mav/sim/batch.py); prints one JSON object.

    python bench/bench_batch.py                     # N = 1, 100, 10 000 for 2 s of flight
    python bench/bench_batch.py --campaign 10000    # + 10 000 whole paper-example flights
    python bench/bench_batch.py --tiny              # N = 1, 10, 100 for 0.2 s (the test)

Scenarios: paper example 1 (configs/), each vehicle's obstacles moved by up to +/- 0.5 m and
its target rotated by up to +/- 0.2 rad about S (so the paths differ), a mean wind of up to
1 m/s from a random direction, each its own seed; ``--noise-std-m`` / ``--gust-std-mps`` add
range noise and gusts (default none, as the paper's world). ``vehicle_steps_per_s`` =
vehicle-steps of 1 kHz physics (the issue's unit: N x simulated seconds x 1000, whatever rate
the batch integrates at, ``physics_rate_hz``) per wall second of the flight loop (scoring
excluded, reported apart as ``score_s``), and per CPU second of this process
(``vehicle_steps_per_cpu_s``: the machine is shared). ``--campaign N`` flies N whole flights
(to arrival plus 3 s of hold, or the time limit), in chunks of ``--chunk`` vehicles over
``--jobs`` processes (default 1; chunk N / jobs), and reports the wall
time, the CPU time of every process and the successes; its ``vehicle_steps_per_s`` is per
wall second of the whole run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import sys
import time
from pathlib import Path

import numpy as np

from geoavoid_mav.files import load_mission, load_world
from geoavoid_mav.path import ReferencePath
from geoavoid_mav.sim.batch import BatchScenarios, run_batch
from geoavoid_mav.sim.fullstack import service_params
from geoavoid_mav.sim.kinematic import KinematicScenario, WorldObstacle
from geoavoid_mav.sim.run import scenario_from_files

REPO = Path(__file__).resolve().parents[1]


def scenarios(n: int, seed: int) -> tuple[list[KinematicScenario], list[tuple[float, float]]]:
    configs = REPO / "configs"
    mission = load_mission(configs / "missions" / "paper_example1.yaml")
    world = load_world(configs / "worlds" / "paper_example1.yaml")
    base = scenario_from_files(mission, world, service_params())
    rng = np.random.default_rng(seed)
    out: list[KinematicScenario] = []
    winds: list[tuple[float, float]] = []
    sx, sy = base.start_xy_m
    tx, ty = base.target_xy_m
    for _ in range(n):
        turn = rng.uniform(-0.2, 0.2)
        c, s = math.cos(turn), math.sin(turn)
        target = (sx + c * (tx - sx) - s * (ty - sy), sy + s * (tx - sx) + c * (ty - sy))
        path = ReferencePath.from_waypoints([base.start_xy_m, target], [0.0, 0.0])
        obstacles = tuple(
            WorldObstacle(o.id, o.x + rng.uniform(-0.5, 0.5), o.y + rng.uniform(-0.5, 0.5),
                          o.radius_m)
            for o in base.obstacles
        )
        out.append(dataclasses.replace(base, reference=path, target_xy_m=target,
                                       obstacles=obstacles,
                                       start_psi_rad=path.start_heading_rad))
        speed, towards = rng.uniform(0.0, 1.0), rng.uniform(-math.pi, math.pi)
        winds.append((speed * math.cos(towards), speed * math.sin(towards)))
    return out, winds


def build(sc: list[KinematicScenario], winds: list[tuple[float, float]], first: int,
          noise_m: float, gust_mps: float) -> BatchScenarios:
    n = len(sc)
    return BatchScenarios.build(sc, [5.0] * n, winds, gust_std_mps=gust_mps,
                                noise_std_m=noise_m, seeds=list(range(first, first + n)))


def speed(n: int, sim_s: float, noise_m: float, gust_mps: float) -> dict[str, float]:
    sc, winds = scenarios(n, seed=n)
    batch = build(sc, winds, 0, noise_m, gust_mps)
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    result = run_batch(batch, t_max_s=sim_s)
    total = time.perf_counter() - t0
    return {
        "sim_s": result.sim_time_s,
        "physics_rate_hz": result.physics_rate_hz,
        "flight_loop_s": round(result.wall_time_s, 3),
        "score_s": round(total - result.wall_time_s, 3),
        "score_cpu_s": round(time.process_time() - cpu0 - result.cpu_time_s, 3),
        "vehicle_steps_per_s": round(result.vehicle_steps_per_s),
        "flight_loop_cpu_s": round(result.cpu_time_s, 3),
        "vehicle_steps_per_cpu_s": round(result.vehicle_steps / result.cpu_time_s),
    }


def _fly_chunk(job: tuple[int, int, int, float, float]) -> tuple[int, float, float, float, int]:
    """One chunk of the campaign: (vehicle-steps, loop wall s, loop CPU s, process CPU s,
    successes)."""
    n, start, stop, noise_m, gust_mps = job
    cpu0 = time.process_time()
    sc, winds = scenarios(n, seed=1)
    result = run_batch(build(sc[start:stop], winds[start:stop], start, noise_m, gust_mps))
    return (result.vehicle_steps, result.wall_time_s, result.cpu_time_s,
            time.process_time() - cpu0, sum(s.success for s in result.summaries))


def campaign(n: int, chunk: int, jobs: int, noise_m: float, gust_mps: float
             ) -> dict[str, float | int]:
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    work = [(n, start, min(n, start + chunk), noise_m, gust_mps)
            for start in range(0, n, chunk)]
    if jobs > 1 and len(work) > 1:
        with multiprocessing.get_context("fork").Pool(min(jobs, len(work))) as pool:
            parts = pool.map(_fly_chunk, work)
    else:
        parts = [_fly_chunk(job) for job in work]
    steps = sum(p[0] for p in parts)
    loop_s = sum(p[1] for p in parts)
    cpu_s = sum(p[2] for p in parts)
    successes = sum(p[4] for p in parts)
    wall = time.perf_counter() - t0
    own_cpu = time.process_time() - cpu0
    return {
        "scenarios": n,
        "chunk": chunk,
        "jobs": jobs,
        "noise_std_m": noise_m,
        "gust_std_mps": gust_mps,
        "wall_s": round(wall, 1),
        # Every process's CPU: the workers' and, in one process, this one's.
        "cpu_s": round(sum(p[3] for p in parts) if jobs > 1 and len(work) > 1 else own_cpu,
                       1),
        "flight_loop_s": round(loop_s, 1),  # summed over the chunks (in parallel with jobs)
        "vehicle_steps_per_s": round(steps / wall),
        "flight_loop_cpu_s": round(cpu_s, 1),
        "vehicle_steps_per_cpu_s": round(steps / cpu_s),
        "successes": successes,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiny", action="store_true", help="small batches, 0.2 s of flight")
    parser.add_argument("--sim-s", type=float, default=None, help="simulated seconds per size")
    parser.add_argument("--sizes", type=int, nargs="+", default=None, help="batch sizes N")
    parser.add_argument("--campaign", type=int, default=0, metavar="N",
                        help="also fly N whole paper-example flights")
    parser.add_argument("--chunk", type=int, default=0,
                        help="vehicles per batch (default: N / jobs)")
    parser.add_argument("--jobs", type=int, default=1, help="processes for --campaign")
    parser.add_argument("--noise-std-m", type=float, default=0.0, help="range noise std [m]")
    parser.add_argument("--gust-std-mps", type=float, default=0.0, help="gust std [m/s]")
    args = parser.parse_args()
    sizes = args.sizes or ([1, 10, 100] if args.tiny else [1, 100, 10_000])
    sim_s = args.sim_s if args.sim_s is not None else (0.2 if args.tiny else 2.0)
    out: dict[str, object] = {"bench": "batch", "tiny": args.tiny}
    out["by_vehicles"] = {str(n): speed(n, sim_s, args.noise_std_m, args.gust_std_mps)
                          for n in sizes}
    if args.campaign > 0:
        chunk = args.chunk or -(-args.campaign // max(1, args.jobs))
        out["campaign"] = campaign(args.campaign, chunk, max(1, args.jobs), args.noise_std_m,
                                   args.gust_std_mps)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
