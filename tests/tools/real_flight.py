"""One real-autopilot flight rig for the tests: the autopilot, the obstacle bridge, the
service, the CLI, and what they report (the service's stats, the bridge's truth)."""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from pathlib import Path

import yaml

from tests.tools.autopilots import RealAutopilot
from tests.tools.processes import REPO_ROOT, Process, geoavoid

CONFIGS = REPO_ROOT / "configs"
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

    def fly_mission(self, hold_after_s: float = 5.0) -> list[tuple[int, float, int]]:
        """Upload and start the rig's mission with the CLI (each must exit 0), wait for the
        service's DONE or STOPPED, and return the track samples of the second that begins
        ``hold_after_s`` later (autopilot clock): the hold the vehicle keeps at the end."""
        for args in (("upload", str(self.mission)), ("start",)):
            code, lines = self.cli(*args)
            assert code == 0, lines
        end_ms = self.wait_text("geoavoid: DONE", "geoavoid: STOPPED")
        return held_at_altitude(self, end_ms + round(hold_after_s * 1000.0))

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
def real_rig(
    example: int, tmp_path: Path, boot: Callable[[float], AbstractContextManager[RealAutopilot]]
) -> Iterator[Rig]:
    """``boot(heading_deg)`` starts the autopilot; then the bridge (the example's world, its
    start moved to home) and ``geoavoid serve``, once the service has its telemetry rates."""
    world, mission, heading_deg = started_at_home(example, tmp_path)
    truth = tmp_path / "truth.json"
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT), PYTHONUNBUFFERED="1")
    with boot(heading_deg) as ap:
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


def held_at_altitude(rig: Rig, from_ms: int) -> list[tuple[int, float, int]]:
    """Track samples in the second from ``from_ms`` (autopilot clock), once it has passed."""
    rig.wait_boot_ms(from_ms + 1000)
    samples = [s for s in rig.ap.monitor.altitude_after(from_ms) if s[0] <= from_ms + 1000]
    assert samples, "no GLOBAL_POSITION_INT in that second"
    return samples
