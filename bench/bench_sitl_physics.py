"""Speed of the SITL physics and inner loops; prints one JSON object.

    python bench/bench_sitl_physics.py            # the full measurement (about 20 s)
    python bench/bench_sitl_physics.py --tiny     # a quick run of every part (the test uses it)

Measures: one RK4 step of Eq. (1)-(2) on the scalar path; the same step on the batch path at
N = 1, 100, 10 000 (cost per step and vehicle-steps per second); one control update of the
cascade (scalar); and the real-time factor of ``SimVehicle.advance`` at 1 kHz physics with the
cascade at 500 Hz and at 1 kHz (simulated seconds per wall second). Wall time is
``time.perf_counter``; each figure is the best of a few repeats, since the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable

import numpy as np

from sitl.control.batch import BatchVehicles, batch_target
from sitl.control.cascade import Cascade, target_from_setpoint
from sitl.control.setpoints import VelocityYawRate
from sitl.dynamics.model import make_rk4_step
from sitl.dynamics.ops import NUMPY_OPS, SCALAR_OPS
from sitl.dynamics.state import hover_state
from sitl.vehicle import SimVehicle, VehicleParams


def best_of(repeats: int, run: Callable[[], float]) -> float:
    return min(run() for _ in range(repeats))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiny", action="store_true", help="a quick run of every part")
    args = parser.parse_args()
    scale = 0.02 if args.tiny else 1.0
    repeats = 1 if args.tiny else 3
    params = VehicleParams()
    air = params.airframe
    w = air.hover_motor_rad_s
    s0 = hover_state(0.0, 0.0, 50.0, 0.3, w)
    cmd = (w + 1.0, w - 1.0, w + 0.5, w - 0.5)
    still = (0.0, 0.0, 0.0)

    step = make_rk4_step(air, SCALAR_OPS, 1e-3)
    n_scalar = max(100, int(20_000 * scale))

    def scalar_run() -> float:
        s = s0
        t0 = time.perf_counter()
        for _ in range(n_scalar):
            s = step(s, cmd, still)
        return (time.perf_counter() - t0) / n_scalar

    scalar_step_s = best_of(repeats, scalar_run)

    cascade = Cascade(air, params.control, 2e-3, SCALAR_OPS)
    target = target_from_setpoint(VelocityYawRate(2.0, 0.0, hold_altitude_m=50.0), params.control)

    def control_run() -> float:
        t0 = time.perf_counter()
        for _ in range(n_scalar):
            cascade.update(s0, target)
        return (time.perf_counter() - t0) / n_scalar

    control_s = best_of(repeats, control_run)

    batch_step_us: dict[str, float] = {}
    batch_rate: dict[str, float] = {}
    batch_step = make_rk4_step(air, NUMPY_OPS, 1e-3)
    for n in (1, 100, 10_000):
        sb = tuple(np.full(n, v) for v in s0)
        cb = tuple(np.full(n, v) for v in cmd)
        wb = tuple(np.zeros(n) for _ in range(3))
        steps = max(3, int((2000 if n < 10_000 else 100) * scale))

        def batch_run(sb: tuple = sb, cb: tuple = cb, wb: tuple = wb, steps: int = steps) -> float:
            s = sb
            t0 = time.perf_counter()
            for _ in range(steps):
                s = batch_step(s, cb, wb)
            return (time.perf_counter() - t0) / steps

        per_step = best_of(repeats, batch_run)
        batch_step_us[str(n)] = per_step * 1e6
        batch_rate[str(n)] = n / per_step

    n_closed = 10_000 if not args.tiny else 100
    states = np.tile(np.array(s0), (n_closed, 1))
    setpoints = [VelocityYawRate(2.0, 0.0, hold_altitude_m=50.0)] * n_closed
    closed = BatchVehicles(air, params.control, states, batch_target(setpoints, params.control))
    closed_steps = max(4, int(50 * scale)) * 2
    t0 = time.perf_counter()
    closed.advance(closed_steps * 1e-3)
    closed_rate = n_closed * closed_steps / (time.perf_counter() - t0)

    def realtime(control_rate_hz: int) -> float:
        sim_s = max(0.2, 20.0 * scale)
        v = SimVehicle(params, (0.0, 0.0), 0.3, control_rate_hz=control_rate_hz, start_z_m=5.0)
        v.command(VelocityYawRate(2.0, 0.0, hold_altitude_m=5.0, yaw_rate_rad_s=0.2))
        t0 = time.perf_counter()
        while v.t_s < sim_s - 1e-9:
            v.advance(0.004)  # the autopilot's 250 Hz step
            _ = v.state
        return sim_s / (time.perf_counter() - t0)

    result = {
        "bench": "sitl_physics",
        "tiny": args.tiny,
        "scalar_rk4_step_us": scalar_step_s * 1e6,
        "scalar_control_update_us": control_s * 1e6,
        "batch_rk4_step_us": batch_step_us,
        "batch_vehicle_steps_per_s": batch_rate,
        "batch_closed_loop_vehicle_steps_per_s": {str(n_closed): closed_rate},
        "simvehicle_realtime_factor": best_of(repeats, lambda: realtime(500)),
        "simvehicle_realtime_factor_control_1khz": best_of(repeats, lambda: realtime(1000)),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
