"""The paper's two examples flown end to end by ``geoavoid serve`` against ``geoavoid sitl``.

Both autopilot personalities, lockstep, the service's default safety margin (R_safe = R_mc +
0.2 m), the mission uploaded over MAVLink and the Table 2 / Table 3 gains set as GA_*
parameters. Judged on the SITL's truth:

- left of O1, right of O2 (the sides of Figure 7 / the paper's example 2);
- no vehicle centre closer to an obstacle centre than R_ob + R_mc + 0.2 m = 1.55 m;
- the first avoidance activation within 1 s of the paper's time (2.4 s, 5.6 s) from the start
  of tracking;
- stopped within 0.2 m of T, and the service ends DONE (arrived) with the vehicle in hold.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tests.tools.configs import CONFIGS
from tests.tools.processes import geoavoid
from tests.tools.rig import FlightTruth
from tests.tools.rrd import entity_rows

EXAMPLES = {
    1: {"target": (21.0, 15.0), "activation_s": 2.4},
    2: {"target": (17.6, 14.6), "activation_s": 5.6},
}
R_OB_M = 1.0
R_MC_M = 0.35
MARGIN_M = 0.2
FLIGHT_TIMEOUT_S = 120.0
LATENCIES: list[tuple[str, float, float]] = []


def side_of(flight: FlightTruth, ox: float, oy: float) -> tuple[str, float]:
    """(side the vehicle passed the obstacle on, least centre distance), from the truth."""
    after = flight.after(flight.t_track_s)
    x = flight.column("x_m")[after]
    y = flight.column("y_m")[after]
    vx = flight.column("vx_mps")[after]
    vy = flight.column("vy_mps")[after]
    d = np.hypot(x - ox, y - oy)
    k = int(np.argmin(d))
    # The obstacle on the right of the velocity means the vehicle passed on its left.
    cross = vx[k] * (oy - y[k]) - vy[k] * (ox - x[k])
    return ("left" if cross < 0.0 else "right"), float(d[k])


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
@pytest.mark.parametrize("example", [1, 2])
def test_paper_example_flown_by_the_service(
    rig_factory,
    tmp_path: Path,
    autopilot: str,
    example: int,
) -> None:
    world = CONFIGS / "worlds" / f"paper_example{example}.yaml"
    mission = CONFIGS / "missions" / f"paper_example{example}.yaml"
    # One of the four flights also records itself with rerun (--rerun save:FILE in the config).
    recording = tmp_path / "flight.rrd" if (autopilot, example) == ("px4", 1) else None
    config = {"rerun": f"save:{recording}"} if recording else {}
    rig = rig_factory(autopilot, world, config=config)
    rig.start_up()
    rig.upload(mission)
    rig.start()
    rig.wait_text(r"geoavoid: (DONE|STOPPED|STOOD_DOWN)", FLIGHT_TIMEOUT_S)
    rig.wait_at_rest(0.1)
    final = rig.mode_heartbeat()
    stats = rig.stop_service()
    flight = rig.close()

    assert stats["phase"] == "DONE"
    assert stats["reason"] == "arrived"
    assert stats["setpoints_link_down"] == 0
    # The hold is the autopilot's: PX4 AUTO.LOITER (4, 3) / ArduPilot BRAKE (17), which holds
    # with no RC transmitter (LOITER follows the throttle stick, at its minimum without RC).
    if autopilot == "px4":
        assert (final.custom_mode >> 16) & 0xFF == 4
        assert final.custom_mode >> 24 == 3
    else:
        assert final.custom_mode == 17

    paper = EXAMPLES[example]
    activation = rig.event_time("guidance AVOID") - flight.t_track_s
    assert abs(activation - paper["activation_s"]) <= 1.0, activation

    side1, d1 = side_of(flight, *obstacle_xy(flight, "O1"))
    side2, d2 = side_of(flight, *obstacle_xy(flight, "O2"))
    assert (side1, side2) == ("left", "right")
    clearance = R_OB_M + R_MC_M + MARGIN_M
    assert min(d1, d2) >= clearance, (d1, d2)

    x_end = float(flight.column("x_m")[-1])
    y_end = float(flight.column("y_m")[-1])
    tx, ty = paper["target"]
    assert math.hypot(x_end - tx, y_end - ty) <= 0.2
    speed_end = math.hypot(flight.column("vx_mps")[-1], flight.column("vy_mps")[-1])
    assert speed_end < 0.1
    # The paper's quantities reached the ground as NAMED_VALUE_FLOAT (names <= 10 chars).
    names = {m.name for m in rig.named}
    assert {"D_t", "alpha", "beta", "e", "e1", "e2", "e3"} <= names
    d_t = [m.value for m in rig.named if m.name == "D_t" and m.value > 0.0]
    assert min(d_t) >= clearance - 0.35  # the sensed D_t (perception) near the true one
    if recording is not None:
        rows = entity_rows(recording)
        frames = stats["frames_logged"]
        # 25 frames per second of flight (guidance runs at 50 Hz; drawing every other step).
        assert frames == pytest.approx(stats["guidance_steps"] / 2, abs=3)
        assert rows["/world/vehicle"] == frames
        assert rows["/series/e1"] == frames
        assert 0 < rows["/series/alpha"] < frames  # only while an obstacle governs
        for entity in ("/world/path", "/world/reference", "/world/risk", "/world/cone"):
            assert entity in rows, entity
    LATENCIES.append(
        (f"{autopilot} ex{example}", stats["latency_median_ms"], stats["latency_p99_ms"])
    )
    print(
        f"\n{autopilot} example {example}: activation {activation:.2f} s, d(O1) {d1:.3f} m "
        f"{side1}, d(O2) {d2:.3f} m {side2}, arrival "
        f"{math.hypot(x_end - tx, y_end - ty):.3f} m, latency LOCAL_POSITION_NED -> setpoint "
        f"median {stats['latency_median_ms']:.2f} ms p99 {stats['latency_p99_ms']:.2f} ms "
        f"({stats['latency_samples']} samples)"
    )


def obstacle_xy(flight: FlightTruth, obstacle_id: str) -> tuple[float, float]:
    xy = flight.truth.obstacle_xy(obstacle_id)
    return float(xy[0, 0]), float(xy[0, 1])


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_short_mission_ending_in_land(rig_factory, tmp_path: Path, autopilot: str) -> None:
    """on_arrival: land -> the autopilot's land mode at T, DONE once it has disarmed."""
    mission = tmp_path / "hop.yaml"
    mission.write_text(
        "name: hop\nframe: enu\naltitude_m: 3.0\nspeed_mps: 2.0\nfinal_approach_m: 2.0\n"
        "on_arrival: land\nwaypoints:\n  - [0.0, 0.0]\n  - [4.0, 3.0]\n"
    )
    world = tmp_path / "open.yaml"
    world.write_text(
        "home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}\n"
        "start: {x: 0.0, y: 0.0, yaw_deg: 36.87}\nobstacles: []\n"
    )
    rig = rig_factory(autopilot, world, extra_ground=True)
    rig.start_up()
    rig.upload(mission)
    # Started from the command line this time, as an operator would.
    cli = geoavoid("mission", "start", "--connect", f"udpin:127.0.0.1:{rig.cli_port}")
    rc = cli.proc.wait(timeout=60.0)
    cli.stop()
    assert rc == 0, "\n".join(cli.lines)
    assert "mission start accepted" in "\n".join(cli.lines)
    text = rig.wait_text(r"geoavoid: (DONE|STOPPED|STOOD_DOWN)", FLIGHT_TIMEOUT_S)
    stats = rig.stop_service()
    flight = rig.close()
    assert text == "geoavoid: DONE (arrived)"
    phases = [e for _, e in stats["events"] if not e.startswith(("guidance", "link"))]
    assert phases[-2:] == ["LANDING", "DONE"]
    x_end = float(flight.column("x_m")[-1])
    y_end = float(flight.column("y_m")[-1])
    assert math.hypot(x_end - 4.0, y_end - 3.0) <= 0.3
    assert float(flight.column("z_m")[-1]) < 0.1  # on the ground
    assert flight.column("armed")[-1] == 0
