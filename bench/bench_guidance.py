"""Cost of the full guidance step by obstacle count M and vehicle count N; prints one JSON object.

    python bench/bench_guidance.py            # M = 1, 10, 100, 1000; N = 1, 100, 10 000
    python bench/bench_guidance.py --tiny     # every part, a few repeats (the test uses it)

**One vehicle, M obstacles** (``single_by_obstacles``), what the issue names "the full guidance
step": the perception of one 72-sector OBSTACLE_DISTANCE scan of a world of M cylinders, from
its wire fields (``Perception.add_obstacle_distance``: decode, detection, coverage ring, tracks,
then ``guidance_obstacles(t, pose)``, the guidance core's arrays of the 16 nearest tracks (the
default ``max_obstacles``) the service gives it; the same arrays as
``obstacles(t).to_guidance(16)`` while no more than 16 are tracked, cheaper), plus one
:func:`geoavoid_mav.guidance.guidance_step` (movement strategy, Eq. 31-33, and the laws,
Eq. 7-30) over the M obstacles. ``perception_us``, ``guidance_us`` and their sum ``total_us``
(median of repeats, time.perf_counter: wall), the same as process CPU time (``*_cpu_us``,
time.process_time: on a shared machine the wall figures include waiting for a core, the CPU
figures do not). The world: M cylinders of radius 0.4 m at 2 to 4 + 0.05 M metres from the
vehicle, in all directions, so that about ten are in the 5 m sensor range whatever M.

**Batch** (``batch_m10_by_vehicles``): one ``guidance_step`` call for N vehicles with 10 obstacles
each; cost per call and per vehicle-step (perception has no batch form: the batch simulator
senses by ray-cast).

**Growth** (``growth``): how the cost grows with M and with N -- a least-squares line
``cost = fixed + slope * size`` over the sizes run (``slope_us`` per obstacle or per vehicle,
``r2`` of that line), and ``exponent``, the log-log slope between the two largest sizes (1 is
linear, below 1 sub-linear: fixed costs still dominate).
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
from geoavoid_mav.perception import Perception, PoseEnu
from sitl.sensors.range import RangeSensor, RangeSensorConfig

DT_S = 0.02


def _world(m: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M cylinders around the path, the nearest few within sensor and active range."""
    d = rng.uniform(2.0, 4.0 + 0.05 * m, m)
    bearing = rng.uniform(-math.pi, math.pi, m)
    return 5.0 + d * np.cos(bearing), d * np.sin(bearing), np.full(m, 0.4)


def single(m: int, repeats: int) -> dict[str, float]:
    """The full guidance step of one vehicle among M obstacles (module docstring)."""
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
        fields = sensor.scan(t, pose.x_m, pose.y_m, pose.psi_rad, ox, oy, r)
        wire = fields.to_obstacle_distance_fields()
        scans.append(
            (
                pose,
                (
                    list(wire.distances_cm),
                    wire.increment_deg,
                    wire.increment_f_deg,
                    wire.angle_offset_deg,
                    wire.min_distance_cm,
                    wire.max_distance_cm,
                    wire.frame,
                    t,
                ),
            )
        )
    obstacles = Obstacles.of(ox[None, :], oy[None, :], r[None, :] + 0.15)
    state = GuidanceState.initial(1, s_m=5.0)
    target = np.array([30.0, 0.0])
    p_wall, g_wall, p_cpu, g_cpu = [], [], [], []
    seen = []
    for pose, fields in scans:
        c0, t0 = time.process_time(), time.perf_counter()
        perception.add_obstacle_distance(pose, *fields)
        sensed = perception.guidance_obstacles(pose.t_s, pose)
        c1, t1 = time.process_time(), time.perf_counter()
        vehicle = VehicleState.of(pose.x_m, pose.y_m, pose.psi_rad, 2.0, 0.0)
        guidance_step(state, vehicle, obstacles, path, target, params, DT_S)
        c2, t2 = time.process_time(), time.perf_counter()
        p_wall.append(t1 - t0)
        g_wall.append(t2 - t1)
        p_cpu.append(c1 - c0)
        g_cpu.append(c2 - c1)
        seen.append(int(np.count_nonzero(sensed.valid)))
    out = {
        "perception_us": _median_us(p_wall),
        "guidance_us": _median_us(g_wall),
        "perception_cpu_us": _median_us(p_cpu),
        "guidance_cpu_us": _median_us(g_cpu),
        "tracked_obstacles": round(float(np.mean(seen)), 1),
    }
    out["total_us"] = round(out["perception_us"] + out["guidance_us"], 1)
    out["total_cpu_us"] = round(out["perception_cpu_us"] + out["guidance_cpu_us"], 1)
    return out


def batch(n: int, m: int, repeats: int) -> dict[str, float]:
    """One guidance_step for N vehicles with M obstacles each."""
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
    wall, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        guidance_step(state, vehicle, obstacles, path, target, params, DT_S)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    call = float(np.median(wall))
    call_cpu = float(np.median(cpu))
    return {
        "call_us": round(call * 1e6, 1),
        "per_vehicle_step_us": round(call / n * 1e6, 3),
        "vehicle_steps_per_s": round(n / call),
        "call_cpu_us": round(call_cpu * 1e6, 1),
        "per_vehicle_step_cpu_us": round(call_cpu / n * 1e6, 3),
        "vehicle_steps_per_cpu_s": round(n / call_cpu) if call_cpu > 0 else None,
    }


def _median_us(seconds: list[float]) -> float:
    return round(float(np.median(seconds)) * 1e6, 1)


def growth(sizes: list[int], cost_us: list[float]) -> dict[str, float]:
    """Least-squares ``cost = fixed + slope * size``, its R^2, and the log-log exponent between
    the two largest sizes."""
    x = np.asarray(sizes, dtype=float)
    y = np.asarray(cost_us, dtype=float)
    slope, fixed = np.polyfit(x, y, 1)
    residual = y - (fixed + slope * x)
    spread = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(residual**2)) / spread if spread > 0 else 1.0
    exponent = math.log(y[-1] / y[-2]) / math.log(x[-1] / x[-2])
    return {
        "fixed_us": round(float(fixed), 1),
        "slope_us": round(float(slope), 4),
        "r2": round(r2, 4),
        "exponent": round(exponent, 3),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiny", action="store_true", help="a quick run of every part")
    args = parser.parse_args()
    reps = 5 if args.tiny else 200
    out: dict[str, object] = {"bench": "guidance", "tiny": args.tiny}
    m_sizes = [1, 10, 100] if args.tiny else [1, 10, 100, 1000]
    by_m = {str(m): single(m, reps) for m in m_sizes}
    out["single_by_obstacles"] = by_m
    n_sizes = [1, 100, 1000] if args.tiny else [1, 100, 10_000]
    by_n = {str(n): batch(n, 10, max(3, reps // (1 if n < 10_000 else 10))) for n in n_sizes}
    out["batch_m10_by_vehicles"] = by_n
    out["growth"] = {
        "total_cpu_by_obstacles": growth(m_sizes, [by_m[str(m)]["total_cpu_us"] for m in m_sizes]),
        "perception_cpu_by_obstacles": growth(
            m_sizes, [by_m[str(m)]["perception_cpu_us"] for m in m_sizes]
        ),
        "guidance_cpu_by_obstacles": growth(
            m_sizes, [by_m[str(m)]["guidance_cpu_us"] for m in m_sizes]
        ),
        "batch_call_cpu_by_vehicles": growth(
            n_sizes, [by_n[str(n)]["call_cpu_us"] for n in n_sizes]
        ),
        "batch_call_wall_by_vehicles": growth(n_sizes, [by_n[str(n)]["call_us"] for n in n_sizes]),
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
