"""The batch study behind the guidance defaults (docs/guidance.md, "Measurements").

``python -m geoavoid_mav.sim.study [--n 200] [--seed 1] [--lag-s 0.1] [name=value ...]`` flies N
vehicles at once on the unicycle of Eq. (5) (1 ms step) along a straight 30 m path, each with
two obstacles of random radius U(0.5, 1.5) m, at x ~ U(8, 10) and U(17, 20) m and lateral offset
U(-1.3, 1.3) m, and prints one JSON object: arrival rate, least clearance ||D_t|| - R, the
share of runs crossing R by more than 1 mm, episodes per obstacle (max, mean, share > 1), peak
speed, mean and worst time to ARRIVED. ``--lag-s`` puts a first-order lag on omega (a stand-in
for the inner loop, docs/guidance.md). ``name=value`` pairs override GuidanceParams fields;
``--paper`` starts from GuidanceParams.paper() instead of the service defaults.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

from geoavoid_mav.guidance import (
    GuidanceParams,
    GuidanceState,
    Mode,
    Obstacles,
    VehicleState,
    guidance_step,
)
from geoavoid_mav.path import ReferencePath
from geoavoid_mav.sim.kinematic import unicycle_step

PATH_LENGTH_M = 30.0


def run_study(
    params: GuidanceParams, n: int = 200, seed: int = 1, lag_s: float = 0.0,
    dt_s: float = 1e-3, t_max_s: float = 45.0,
) -> dict[str, Any]:
    """Fly the random batch once; see the module docstring for what is measured."""
    rng = np.random.default_rng(seed)
    reference = ReferencePath.from_waypoints([(0.0, 0.0), (PATH_LENGTH_M, 0.0)], [0.0, 0.0])
    ox = np.stack([rng.uniform(8.0, 10.0, n), rng.uniform(17.0, 20.0, n)], axis=1)
    oy = rng.uniform(-1.3, 1.3, (n, 2))
    radius = rng.uniform(0.5, 1.5, (n, 2))
    obstacles = Obstacles(ox, oy, radius, np.ones((n, 2), dtype=bool))
    target = np.array([PATH_LENGTH_M, 0.0])
    x, y, psi = np.zeros(n), np.zeros(n), np.zeros(n)
    vx, vy = np.zeros(n), np.zeros(n)
    omega_applied = np.zeros(n)
    state = GuidanceState.initial(n)
    min_d = np.full((n, 2), np.inf)
    episodes = np.zeros((n, 2), dtype=np.int64)
    prev_governing = np.full(n, -1)
    t_done = np.full(n, np.nan)
    v_peak = 0.0
    rows = np.arange(n)
    t = 0.0
    for k in range(math.ceil(t_max_s / dt_s)):
        t = k * dt_s
        state, cmd, _ = guidance_step(
            state, VehicleState(x, y, psi, vx, vy), obstacles, reference, target, params, dt_s
        )
        new = (state.governing >= 0) & (state.governing != prev_governing)
        np.add.at(episodes, (rows[new], state.governing[new]), 1)
        prev_governing = state.governing.copy()
        if lag_s > 0.0:
            omega_applied += (cmd.omega_rad_s - omega_applied) * (dt_s / lag_s)
        else:
            omega_applied = cmd.omega_rad_s
        unicycle = cmd.mode <= Mode.AVOID
        xu, yu, pu = unicycle_step(x, y, psi, cmd.speed_mps, omega_applied, dt_s)
        vx = np.where(unicycle, cmd.speed_mps * np.cos(psi), cmd.vx_mps)
        vy = np.where(unicycle, cmd.speed_mps * np.sin(psi), cmd.vy_mps)
        x = np.where(unicycle, xu, x + cmd.vx_mps * dt_s)
        y = np.where(unicycle, yu, y + cmd.vy_mps * dt_s)
        psi = np.where(unicycle, pu, psi + omega_applied * dt_s)
        min_d = np.minimum(min_d, np.hypot(ox - x[:, None], oy - y[:, None]))
        v_peak = max(v_peak, float(np.hypot(vx, vy).max()))
        t_done = np.where(np.isnan(t_done) & (state.mode == Mode.ARRIVED), t + dt_s, t_done)
        if np.all(state.mode >= Mode.ARRIVED):
            break
    clearance = min_d - (radius + params.r_safe_m)
    arrived = ~np.isnan(t_done)
    return {
        "n": n,
        "lag_s": lag_s,
        "arrived": float(arrived.mean()),
        "min_clearance_m": float(clearance.min()),
        "share_crossing_1mm": float((clearance < -1e-3).any(axis=1).mean()),
        "episodes_max": int(episodes.max()),
        "episodes_mean": float(episodes.mean()),
        "share_obstacles_multi_episode": float((episodes > 1).mean()),
        "v_peak_mps": round(v_peak, 3),
        "t_arrive_mean_s": round(float(np.nanmean(t_done)), 3) if arrived.any() else None,
        "t_arrive_max_s": round(float(np.nanmax(t_done)), 3) if arrived.any() else None,
        "t_simulated_s": round(t + dt_s, 3),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--lag-s", type=float, default=0.0)
    parser.add_argument("--paper", action="store_true")
    parser.add_argument("overrides", nargs="*", metavar="name=value")
    args = parser.parse_args(argv)
    changes = {}
    for item in args.overrides:
        name, _, value = item.partition("=")
        changes[name] = float(value)
    params = GuidanceParams.paper(**changes) if args.paper else GuidanceParams.defaults(**changes)
    result = run_study(params, n=args.n, seed=args.seed, lag_s=args.lag_s)
    result["params"] = {"paper": args.paper, **changes}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
