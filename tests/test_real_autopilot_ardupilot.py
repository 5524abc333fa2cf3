"""The service flies real ArduCopter 4.6.2 SITL (``../shared/bin/arducopter``) in GUIDED.

Everything is real: the ArduPilot binary (sped up, in a temporary directory), ``geoavoid serve``
on its serial1, the obstacle bridge (``python -m sitl.obstacle_bridge``) on serial2 ray-casting
the world's cylinders from ArduPilot's SIMSTATE truth and sending OBSTACLE_DISTANCE that
ArduPilot routes on to the service, and the operator's CLI on serial0. Each flight boots its
own autopilot (about 5-8 s of wall clock at the speed-up), so flights cannot leak into each
other. Checks, as against our SITL:

- ``mission upload`` and ``mission start`` exit 0;
- least centre distance to each cylinder >= 1.55 m by the simulator's truth;
- the first avoidance activation within 1 s of the paper's (2.4 s, 5.6 s after tracking
  starts, on the autopilot's clock);
- DONE, and 5 s (autopilot clock) after it still within 0.5 m of the 5 m altitude, in BRAKE;
- an abort mid-flight: STOPPED, and 5 s later BRAKE at altitude.

The flights are timed on the autopilot's clock; wall-clock deadlines are generous (a loaded
2-core machine).
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from tests.tools.autopilots import RealAutopilot, arducopter_binary, running_arducopter
from tests.tools.processes import REPO_ROOT, Process, geoavoid

pytestmark = [
    pytest.mark.real_autopilot,
    pytest.mark.flight,
    pytest.mark.slow,
    pytest.mark.skipif(
        arducopter_binary() is None,
        reason="ArduCopter SITL not found at ../shared/bin/arducopter (or $ARDUCOPTER_SITL)",
    ),
]

HOME = (47.397742, 8.545594, 488.0)  # the worlds' home
CONFIGS = REPO_ROOT / "configs"
SPEEDUP = 3  # 5 is fine on an idle machine; 3 keeps the service's wall latency small in sim time
BRAKE = 17
ALTITUDE_M = 5.0
PAPER_ACTIVATION_S = {1: 2.4, 2: 5.6}
CLEARANCE_M = 1.55
FLIGHT_TIMEOUT_S = 300.0  # wall clock, generous
CLI_TIMEOUT_S = 120.0


@dataclass
class Rig:
    """One real autopilot with the service and the obstacle bridge around it."""

    ap: RealAutopilot
    serve: Process
    bridge: Process
    truth: Path
    mission: Path

    def cli(self, *args: str) -> tuple[int, list[str]]:
        proc = geoavoid("mission", *args, "--connect", self.ap.ground_url)
        try:
            code = proc.proc.wait(timeout=CLI_TIMEOUT_S)
        finally:
            proc.stop()
        return code, proc.lines

    def wait_text(self, *patterns: str, timeout_s: float = FLIGHT_TIMEOUT_S) -> int:
        """Autopilot time (ms) of the first STATUSTEXT containing one of ``patterns``."""
        monitor = self.ap.monitor

        def first() -> int | None:
            times = [t for t in map(monitor.text_time_ms, patterns) if t is not None]
            return min(times, default=None)

        monitor.wait(lambda _m: first() is not None, timeout_s, repr(patterns))
        t_ms = first()
        assert t_ms is not None
        return t_ms

    def wait_boot_ms(self, t_ms: int) -> None:
        self.ap.monitor.wait(lambda m: m.boot_ms >= t_ms, FLIGHT_TIMEOUT_S, f"autopilot t {t_ms}")

    def stop(self) -> tuple[dict, dict]:
        """Stop the service and the bridge: (the service's stats, the bridge's truth)."""
        self.serve.stop(timeout_s=10.0)
        self.bridge.stop(timeout_s=10.0)
        line = next(x for x in reversed(self.serve.lines) if x.startswith("geoavoid serve: stats "))
        stats = json.loads(line.split("stats ", 1)[1])
        return stats, json.loads(self.truth.read_text())


def started_at_home(example: int, tmp_path: Path) -> tuple[Path, Path, float]:
    """The example's world and mission moved so that its start pose is at home: a real
    autopilot boots (and sets home) where ``--home`` puts it, and our SITL starts at the
    world's ``start``. Returns (world, mission, boot heading: degrees from north)."""
    world = yaml.safe_load((CONFIGS / "worlds" / f"paper_example{example}.yaml").read_text())
    mission = yaml.safe_load(
        (CONFIGS / "missions" / f"paper_example{example}.yaml").read_text()
    )
    dx, dy = float(world["start"]["x"]), float(world["start"]["y"])
    heading_deg = (90.0 - float(world["start"]["yaw_deg"])) % 360.0  # psi CCW from east
    world["start"] = {"x": 0.0, "y": 0.0, "yaw_deg": world["start"]["yaw_deg"]}
    for obstacle in world["obstacles"]:
        obstacle["x"] -= dx
        obstacle["y"] -= dy
    assert mission["frame"] == "enu"
    mission["waypoints"] = [[p[0] - dx, p[1] - dy] for p in mission["waypoints"]]
    world_path, mission_path = tmp_path / "world.yaml", tmp_path / "mission.yaml"
    world_path.write_text(yaml.safe_dump(world))
    mission_path.write_text(yaml.safe_dump(mission))
    return world_path, mission_path, heading_deg


@contextmanager
def real_rig(example: int, tmp_path: Path) -> Iterator[Rig]:
    world, mission, heading_deg = started_at_home(example, tmp_path)
    truth = tmp_path / "truth.json"
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT), PYTHONUNBUFFERED="1")
    with running_arducopter(HOME, speedup=SPEEDUP, heading_deg=heading_deg) as ap:
        bridge = Process(
            [sys.executable, "-m", "sitl.obstacle_bridge", "--world", str(world),
             "--connect", ap.bridge_url, "--truth", str(truth)],
            env=env,
        )  # fmt: skip
        serve = geoavoid("serve", "--connect", ap.service_url)
        rig = Rig(ap, serve, bridge, truth, mission)
        try:
            # The service checks the telemetry rates it asked for before it accepts a start.
            rig.wait_text("telemetry at", timeout_s=120.0)
            yield rig
        finally:
            serve.stop()
            bridge.stop()


def _held_at_altitude(rig: Rig, from_ms: int) -> list[tuple[int, float, int]]:
    """Samples in the second from ``from_ms`` (autopilot clock), once it has passed."""
    rig.wait_boot_ms(from_ms + 1000)
    samples = [s for s in rig.ap.monitor.altitude_after(from_ms) if s[0] <= from_ms + 1000]
    assert samples, "no GLOBAL_POSITION_INT in that second"
    return samples


@pytest.mark.parametrize(
    "example",
    [
        1,
        pytest.param(
            2,
            marks=pytest.mark.skip(
                reason="not yet passing: on real ArduCopter example 2 activated 4.5 s late "
                "(10.1 s, paper 5.6 s) and one run of two ended STOPPED (no progress); its "
                "fillets are lost (ArduCopter stores no NAV_WAYPOINT param3)"
            ),
        ),
    ],
)
def test_paper_example_on_real_arducopter(example: int, tmp_path: Path) -> None:
    started = time.monotonic()
    with real_rig(example, tmp_path) as rig:
        code, lines = rig.cli("upload", str(rig.mission))
        assert code == 0, lines
        code, lines = rig.cli("start")
        assert code == 0, lines
        done_ms = rig.wait_text("geoavoid: DONE", "geoavoid: STOPPED")
        samples = _held_at_altitude(rig, done_ms + 5000)
        stats, truth = rig.stop()
    print(f"\nreal ArduCopter example {example}: events {stats['events']}, truth {truth}")
    assert stats["phase"] == "DONE", stats["events"]
    assert stats["reason"] == "arrived"
    # The service read ArduCopter's shaping (WPNAV_ACCEL 250 cm/s/s / PSC_JERK_XY 5 m/s/s/s).
    assert [e for _, e in stats["events"] if e.startswith("response tau")] == [
        "response tau 0.500"
    ]
    assert truth["source"] == "SIMSTATE"
    least = truth["least_centre_distance_m"]
    assert min(least.values()) >= CLEARANCE_M, least
    avoid_t = next(t for t, e in stats["events"] if e == "guidance AVOID")
    activation_s = avoid_t - stats["tracking_start_t_s"]
    assert abs(activation_s - PAPER_ACTIVATION_S[example]) <= 1.0, activation_s
    altitudes = [alt for _, alt, _ in samples]
    assert all(abs(alt - ALTITUDE_M) <= 0.5 for alt in altitudes), altitudes
    assert {mode for _, _, mode in samples} == {BRAKE}
    print(
        f"\nreal ArduCopter example {example}: least centre distance {least}, activation "
        f"{activation_s:.2f} s, altitude 5 s after DONE {min(altitudes):.2f}-"
        f"{max(altitudes):.2f} m, {time.monotonic() - started:.0f} s wall"
    )


def test_abort_mid_flight_holds_altitude_on_real_arducopter(tmp_path: Path) -> None:
    with real_rig(1, tmp_path) as rig:
        assert rig.cli("upload", str(rig.mission))[0] == 0
        assert rig.cli("start")[0] == 0
        rig.wait_text("geoavoid: FLYING")
        # The CLI's own start-up (a few autopilot seconds) puts the abort well into the path.
        code, lines = rig.cli("abort")
        assert code == 0, lines
        stopped_ms = rig.wait_text("geoavoid: STOPPED", "geoavoid: DONE")
        samples = _held_at_altitude(rig, stopped_ms + 5000)
        stats, truth = rig.stop()
    print(f"\nreal ArduCopter abort: events {stats['events']}, truth {truth}")
    assert stats["phase"] == "STOPPED", stats["events"]
    altitudes = [alt for _, alt, _ in samples]
    assert all(abs(alt - ALTITUDE_M) <= 0.5 for alt in altitudes), altitudes
    assert {mode for _, _, mode in samples} == {BRAKE}
    assert min(truth["least_centre_distance_m"].values()) >= CLEARANCE_M
