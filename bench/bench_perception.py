"""Perception and range-sensor figures: centre error against true cylinders, and timings.

Prints one JSON object (timings: wall, time.perf_counter; the tracker's also as process CPU
time, which waiting for a core on a shared machine does not inflate). Centre errors go
through the real OBSTACLE_DISTANCE fields (centimetres); 72 sectors of 5 degrees, 5 m range,
the nearest surface 3 m away, the vehicle and obstacle directions drawn at random (a yawed
vehicle sees the obstacle in any sector).
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from geoavoid_mav.perception import CentreMethod, DetectionConfig, Perception, PoseEnu, RangeScan
from geoavoid_mav.perception.detect import detect
from sitl.sensors.range import RangeSensor, RangeSensorConfig, cast_nearest_ranges


def _wire(scan: RangeScan) -> RangeScan:
    f = scan.to_obstacle_distance_fields()
    return RangeScan.from_obstacle_distance_fields(
        f.distances_cm,
        f.increment_deg,
        f.increment_f_deg,
        f.angle_offset_deg,
        f.min_distance_cm,
        f.max_distance_cm,
        f.frame,
        scan.t_s,
    )


def centre_errors(
    method: CentreMethod, radius_m: float, range_m: float, noise_std_m: float, trials: int
) -> dict[str, float]:
    rng = np.random.default_rng(42)
    sensor = RangeSensor(RangeSensorConfig(noise_std_m=noise_std_m), rng)
    cfg = DetectionConfig(method=method, range_tolerance_m=0.011 + 2.0 * noise_std_m)
    errors = []
    radius_errors = []
    for _ in range(trials):
        psi, bearing = rng.uniform(-math.pi, math.pi, 2)
        x, y = rng.uniform(-10.0, 10.0, 2)
        ox = x + (range_m + radius_m) * math.cos(bearing)
        oy = y + (range_m + radius_m) * math.sin(bearing)
        pose = PoseEnu(0.0, float(x), float(y), float(psi))
        dets = detect(_wire(sensor.scan(0.0, x, y, psi, [ox], [oy], [radius_m])), pose, cfg)
        best = min(dets, key=lambda d: math.hypot(d.x_m - ox, d.y_m - oy))
        errors.append(math.hypot(best.x_m - ox, best.y_m - oy))
        radius_errors.append(abs(best.radius_m - radius_m))
    e = np.array(errors)
    return {
        "centre_err_mean_m": round(float(e.mean()), 4),
        "centre_err_p95_m": round(float(np.percentile(e, 95)), 4),
        "centre_err_max_m": round(float(e.max()), 4),
        "radius_err_max_m": round(float(max(radius_errors)), 4),
    }


def timings() -> dict[str, float]:
    rng = np.random.default_rng(1)
    sensor = RangeSensor(RangeSensorConfig(), rng)
    obstacles = ([6.5, 11.0], [4.0, 8.5], [1.0, 1.0])
    n = 2000
    t0 = time.perf_counter()
    for k in range(n):
        sensor.scan(0.0, 0.01 * k, 0.0, 0.6, *obstacles)
    scan_us = (time.perf_counter() - t0) / n * 1e6

    b, m = 1000, 10
    x, y, psi = rng.uniform(-5, 5, b), rng.uniform(-5, 5, b), rng.uniform(-3, 3, b)
    ox, oy, r = rng.uniform(-8, 8, (b, m)), rng.uniform(-8, 8, (b, m)), np.full((b, m), 0.5)
    bearings = RangeSensorConfig().bearings_rad()
    reps = 20
    t0 = time.perf_counter()
    for _ in range(reps):
        cast_nearest_ranges(x, y, psi, ox, oy, r, bearings, math.radians(2.5), 5.0)
    batch_s = (time.perf_counter() - t0) / reps

    perception = Perception()
    scans = []
    for k in range(200):
        t = 0.1 * k
        pose = PoseEnu(t, 0.2 * k, 0.1 * k, 0.46)
        scans.append((_wire(sensor.scan(t, pose.x_m, pose.y_m, pose.psi_rad, *obstacles)), pose))
    t0, c0 = time.perf_counter(), time.process_time()
    for scan, pose in scans:
        perception.add_scan(scan, pose)
        perception.obstacles(scan.t_s, pose)
        perception.blind_in_direction(pose.psi_rad, math.radians(20.0), scan.t_s)
    per_scan_us = (time.perf_counter() - t0) / len(scans) * 1e6
    per_scan_cpu_us = (time.process_time() - c0) / len(scans) * 1e6
    return {
        "sensor_scan_us": round(scan_us, 1),
        "batch_1000x10_scan_ms": round(batch_s * 1e3, 2),
        "batch_vehicle_scans_per_s": round(b / batch_s),
        "perception_per_scan_us": round(per_scan_us, 1),
        "perception_per_scan_cpu_us": round(per_scan_cpu_us, 1),
    }


def main() -> None:
    out: dict[str, object] = {"bench": "perception"}
    for noise in (0.0, 0.02):
        for method in CentreMethod:
            for radius in (0.3, 1.0, 1.5):
                key = f"{method.value}_R{radius}_at3m_noise{noise}"
                out[key] = centre_errors(method, radius, 3.0, noise, 300)
    out.update(timings())
    print(json.dumps(out))


if __name__ == "__main__":
    main()
