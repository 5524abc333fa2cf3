"""Cost of the service's guidance step; prints one JSON object.

    python bench/bench_guidance.py            # M = 1, 10, 100, 1000; N = 1, 100, 10 000
    python bench/bench_guidance.py --tiny     # every part, a few repeats (the test uses it)

One vehicle, M obstacles: what the service does per LOCAL_POSITION_NED once a scan arrived --
the perception tracker takes one 72-sector OBSTACLE_DISTANCE scan (decoded from its wire
fields) of a world of M cylinders and gives its obstacle set, then the guidance core's
:func:`geoavoid_mav.guidance.guidance_step` (movement strategy, Eq. 31-33, and the laws,
Eq. 7-30) runs with M obstacles. ``perception_us``, ``guidance_us`` and their sum
``total_us`` per call (median of repeats; time.perf_counter), and the same as process CPU
time (``*_cpu_us``, time.process_time: on a shared machine the wall figures include waiting
for a core, the CPU figures do not). Perception runs once per scan (10 Hz), guidance once per
LOCAL_POSITION_NED (50 Hz).

Batch mode: ``guidance_step`` for N vehicles with 10 obstacles each, cost per call and per
vehicle-step. Perception has no batch form (the batch simulator senses by ray-cast).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import numpy as np

from geoavoid_mav.guidance import (
    GuidanceParams,
    GuidanceState,
    Obstacles,
    VehicleState,
    guidance_step,
)
from geoavoid_mav.path import ReferencePath
from geoavoid_mav.perception import Perception, PoseEnu, RangeScan
from sitl.sensors.range import RangeSensor, RangeSensorConfig

DT_S = 0.02


def _wire(scan: RangeScan) -> RangeScan:
    f = scan.to_obstacle_distance_fields()
    return RangeScan.from_obstacle_distance_fields(
        f.distances_cm, f.increment_deg, f.increment_f_deg, f.angle_offset_deg,
        f.min_distance_cm, f.max_distance_cm, f.frame, scan.t_s,
    )


def _world(m: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M cylinders around the path, the nearest few within sensor and active range."""
    d = rng.uniform(2.0, 4.0 + 0.05 * m, m)
    bearing = rng.uniform(-math.pi, math.pi, m)
    return 5.0 + d * np.cos(bearing), d * np.sin(bearing), np.full(m, 0.4)


def single(m: int, repeats: int) -> dict[str, float]:
    rng = np.random.default_rng(m)
    ox, oy, r = _world(m, rng)
    sensor = RangeSensor(RangeSensorConfig(), rng)
    path = ReferencePath.from_waypoints([(0.0, 0.0), (30.0, 0.0)], [0.0, 0.0])
    params = GuidanceParams.defaults()
    perception = Perception()
    scans = []
    for k in range(repeats):
        t = 0.1 * k
        pose = PoseEnu(t, 5.0 + 0.01 * k, 0.0, 0.0)
        scans.append((_wire(sensor.scan(t, pose.x_m, pose.y_m, pose.psi_rad, ox, oy, r)), pose))
    obstacles = Obstacles.of(ox[None, :], oy[None, :], r[None, :] + 0.15)
    state = GuidanceState.initial(1, s_m=5.0)
    target = np.array([30.0, 0.0])
    p_times, g_times, p_cpu, g_cpu = [], [], [], []
    for scan, pose in scans:
        c0, t0 = time.process_time(), time.perf_counter()
        perception.add_scan(scan, pose)
        perception.obstacles(scan.t_s, pose).to_guidance(16)
        c1, t1 = time.process_time(), time.perf_counter()
        vehicle = VehicleState.of(pose.x_m, pose.y_m, pose.psi_rad, 2.0, 0.0)
        guidance_step(state, vehicle, obstacles, path, target, params, DT_S)
        c2, t2 = time.process_time(), time.perf_counter()
        p_times.append(t1 - t0)
        g_times.append(t2 - t1)
        p_cpu.append(c1 - c0)
        g_cpu.append(c2 - c1)
    p_us = float(np.median(p_times)) * 1e6
    g_us = float(np.median(g_times)) * 1e6
    pc_us = float(np.median(p_cpu)) * 1e6
    gc_us = float(np.median(g_cpu)) * 1e6
    return {"perception_us": round(p_us, 1), "guidance_us": round(g_us, 1),
            "total_us": round(p_us + g_us, 1), "perception_cpu_us": round(pc_us, 1),
            "guidance_cpu_us": round(gc_us, 1)}


def batch(n: int, m: int, repeats: int) -> dict[str, float]:
    rng = np.random.default_rng(n)
    path = ReferencePath.from_waypoints([(0.0, 0.0), (30.0, 0.0)], [0.0, 0.0])
    params = GuidanceParams.defaults()
    x = rng.uniform(0.0, 25.0, n)
    y = rng.uniform(-1.0, 1.0, n)
    psi = rng.uniform(-0.5, 0.5, n)
    vehicle = VehicleState.of(x, y, psi, 2.0 * np.cos(psi), 2.0 * np.sin(psi))
    ox = x[:, None] + rng.uniform(-4.0, 4.0, (n, m))
    oy = y[:, None] + rng.uniform(-4.0, 4.0, (n, m))
    obstacles = Obstacles.of(ox, oy, np.full((n, m), 0.55))
    state = GuidanceState.initial(n)
    state = dataclasses.replace(state, s_m=x.copy())
    target = np.array([30.0, 0.0])
    times, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        guidance_step(state, vehicle, obstacles, path, target, params, DT_S)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    call = float(np.median(times))
    call_cpu = float(np.median(cpu))
    return {"call_us": round(call * 1e6, 1), "per_vehicle_step_us": round(call / n * 1e6, 3),
            "vehicle_steps_per_s": round(n / call), "call_cpu_us": round(call_cpu * 1e6, 1)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiny", action="store_true", help="a quick run of every part")
    args = parser.parse_args()
    reps = 5 if args.tiny else 200
    out: dict[str, object] = {"bench": "guidance", "tiny": args.tiny}
    out["single_by_obstacles"] = {
        str(m): single(m, reps) for m in ((1, 10, 100) if args.tiny else (1, 10, 100, 1000))
    }
    sizes = (1, 100, 1000) if args.tiny else (1, 100, 10_000)
    out["batch_m10_by_vehicles"] = {
        str(n): batch(n, 10, max(3, reps // (1 if n < 10_000 else 10))) for n in sizes
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
