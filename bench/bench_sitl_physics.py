"""Speed of the SITL physics and inner loops; prints one JSON object.

    python bench/bench_sitl_physics.py            # the full measurement (about 10 s)
    python bench/bench_sitl_physics.py --tiny     # a quick run of every part (the test uses it)

Measures: one RK4 step of Eq. (1)-(2) on the scalar path; the same step on the batch path at
N = 1, 100, 10 000 (cost per step and vehicle-steps per second); one control update of the
cascade (scalar); the batch closed loop (physics 1 kHz + cascade 500 Hz) at N = 10 000; and
the real-time factor of ``SimVehicle.advance`` at 1 kHz physics with the cascade at 500 Hz and
at 1 kHz, advanced in the autopilot's 4 ms steps (simulated seconds per wall second).

Each figure is the best of several short runs, timed twice: wall clock
(``time.perf_counter``, the top-level keys) and this process's CPU time
(``time.process_time``, under ``"cpu"``). On a shared machine the CPU-time figures are the
ones that predict an unloaded machine; the wall-clock ones say what this run saw.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable

import numpy as np

from geoavoid_mav.util.ops import NUMPY_OPS, SCALAR_OPS
from sitl.control.batch import BatchVehicles, batch_target
from sitl.control.cascade import Cascade, target_from_setpoint
from sitl.control.setpoints import VelocityYawRate
from sitl.dynamics.model import make_rk4_step
from sitl.dynamics.state import hover_state
from sitl.vehicle import SimVehicle, VehicleParams


def timed(repeats: int, run: Callable[[], object]) -> tuple[float, float]:
    """Best (wall, cpu) seconds of ``repeats`` calls of ``run``."""
    best_wall, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        run()
        best_wall = min(best_wall, time.perf_counter() - w0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    return max(best_wall, 1e-9), max(best_cpu, 1e-9)  # a coarse clock must not divide by 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiny", action="store_true", help="a quick run of every part")
    args = parser.parse_args()
    scale = 0.02 if args.tiny else 1.0
    repeats = 1 if args.tiny else 7
    params = VehicleParams()
    air = params.airframe
    w = air.hover_motor_rad_s
    s0 = hover_state(0.0, 0.0, 50.0, 0.3, w)
    cmd = (w + 1.0, w - 1.0, w + 0.5, w - 0.5)
    still = (0.0, 0.0, 0.0)
    wall: dict[str, object] = {}
    cpu: dict[str, object] = {}

    step = make_rk4_step(air, SCALAR_OPS, 1e-3)
    n_scalar = max(100, int(20_000 * scale))

    def scalar_run() -> None:
        s = s0
        for _ in range(n_scalar):
            s = step(s, cmd, still)

    tw, tc = timed(repeats, scalar_run)
    wall["scalar_rk4_step_us"], cpu["scalar_rk4_step_us"] = tw / n_scalar * 1e6, tc / n_scalar * 1e6

    cascade = Cascade(air, params.control, 2e-3, SCALAR_OPS)
    target = target_from_setpoint(VelocityYawRate(2.0, 0.0, hold_altitude_m=50.0), params.control)

    def control_run() -> None:
        for _ in range(n_scalar):
            cascade.update(s0, target)

    tw, tc = timed(repeats, control_run)
    wall["scalar_control_update_us"] = tw / n_scalar * 1e6
    cpu["scalar_control_update_us"] = tc / n_scalar * 1e6

    batch_step = make_rk4_step(air, NUMPY_OPS, 1e-3)
    for key in ("batch_rk4_step_us", "batch_vehicle_steps_per_s"):
        wall[key], cpu[key] = {}, {}
    for n in (1, 100, 10_000):
        sb = tuple(np.full(n, v) for v in s0)
        cb = tuple(np.full(n, v) for v in cmd)
        wb = tuple(np.zeros(n) for _ in range(3))
        steps = max(3, int((1000 if n < 10_000 else 50) * scale))

        def batch_run(sb: tuple = sb, cb: tuple = cb, wb: tuple = wb, steps: int = steps) -> None:
            s = sb
            for _ in range(steps):
                s = batch_step(s, cb, wb)

        for out, t in zip((wall, cpu), timed(repeats, batch_run), strict=True):
            out["batch_rk4_step_us"][str(n)] = t / steps * 1e6  # type: ignore[index]
            out["batch_vehicle_steps_per_s"][str(n)] = n * steps / t  # type: ignore[index]

    n_closed = 10_000 if not args.tiny else 100
    states = np.tile(np.array(s0), (n_closed, 1))
    setpoints = [VelocityYawRate(2.0, 0.0, hold_altitude_m=50.0)] * n_closed
    closed = BatchVehicles(air, params.control, states, batch_target(setpoints, params.control))
    closed_steps = max(4, int(20 * scale)) * 2
    tw, tc = timed(repeats, lambda: closed.advance(closed_steps * 1e-3))
    key = "batch_closed_loop_vehicle_steps_per_s"
    wall[key] = {str(n_closed): n_closed * closed_steps / tw}
    cpu[key] = {str(n_closed): n_closed * closed_steps / tc}

    sim_s = max(0.2, 2.0 * scale)
    for key, control_rate_hz in (("simvehicle_realtime_factor", 500),
                                 ("simvehicle_realtime_factor_control_1khz", 1000)):
        vehicle = SimVehicle(params, (0.0, 0.0), 0.3, control_rate_hz=control_rate_hz,
                             start_z_m=5.0)
        vehicle.command(VelocityYawRate(2.0, 0.0, hold_altitude_m=5.0, yaw_rate_rad_s=0.2))

        def fly(v: SimVehicle = vehicle) -> None:
            end_s = v.t_s + sim_s
            while v.t_s < end_s - 1e-9:
                v.advance(0.004)  # the autopilot's step
                _ = v.state

        tw, tc = timed(repeats, fly)
        wall[key], cpu[key] = sim_s / tw, sim_s / tc

    print(json.dumps({"bench": "sitl_physics", "tiny": args.tiny, **wall, "cpu": cpu}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
