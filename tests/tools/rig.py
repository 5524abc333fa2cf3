"""The rig the service's flight, failsafe and operator tests fly with.

Everything is real: ``geoavoid sitl --lockstep`` and ``geoavoid serve`` as subprocesses, UDP on
127.0.0.1 free ports, the mission uploaded with the MAVLink engineer's mission client, the
service's parameters set with PARAM_SET and its start/abort sent as COMMAND_LONG by a ground
tool (a :class:`~geoavoid_mav.mavlink.link.MavlinkLink` as system 255, component 190) whose
messages the SITL routes to component 191. The ``rig_factory`` fixture (tests/conftest.py)
makes rigs and stops whatever a test leaves running.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ProtocolError
from geoavoid_mav.files import load_mission, load_world
from geoavoid_mav.mavlink.commands import PendingCommand, run_command
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.mavlink.mission_client import upload_mission
from geoavoid_mav.mavlink.mission_items import items_from_mission
from sitl.autopilot.truth import Truth, read_truth
from tests.tools.configs import CONFIGS, MISSION1
from tests.tools.net import free_udp_ports
from tests.tools.processes import Process, geoavoid

START_TIMEOUT_S = 40.0  # interpreter start and imports on a loaded 2-core machine
SERVICE = (1, 191)
HOLD_TIMEOUT_S = 20.0
UPLOAD_ATTEMPTS = 4

GA_NAMES = {"k1": "GA_K1", "k2": "GA_K2", "k3": "GA_K3", "k_avoid": "GA_K_AVOID"}

#: For a flight test that is not about timing under load (``Rig(..., **STALL_TOLERANT)``): the
#: SITL waits up to 5 s of wall time for each lockstep answer, not 0.2 s after which it
#: free-runs at 20x (a machine that holds the service for 0.3 s would throw the flight 2
#: simulated seconds ahead without guidance), and the service calls a stream stale after 5 s
#: instead of 0.5 s (1 s for obstacles), which a loaded machine can take between two
#: datagrams. Each limit counts on both clocks, but in lockstep the autopilot's clock waits for
#: the service, so in practice only the wall-clock half is loosened. The failsafe tests keep
#: the shipped limits.
STALL_TOLERANT: dict[str, Any] = {
    "config": {"position_timeout_s": 5.0, "attitude_timeout_s": 5.0, "obstacle_timeout_s": 5.0},
    "sitl_args": ("--lockstep-timeout", "5"),
}


@dataclass
class FlightTruth:
    """The SITL's truth of the span after tracking started (ENU metres, seconds)."""

    truth: Truth
    t_track_s: float

    def column(self, name: str) -> np.ndarray:
        return self.truth.columns[name]

    def after(self, t_s: float) -> np.ndarray:
        return self.column("t_s") >= t_s


class Rig:
    """SITL + service + a ground tool; ``close()`` stops both processes (SIGTERM)."""

    def __init__(
        self,
        tmp_path: Path,
        autopilot: str,
        world: Path,
        *,
        config: dict[str, Any] | None = None,
        extra_ground: bool = False,
        sitl_args: Sequence[str] = (),
    ) -> None:
        self.tmp_path = tmp_path
        self.autopilot = autopilot
        self.world_path = world
        ports = free_udp_ports(3)
        self.service_port, self.ground_port, self.cli_port = ports
        self.truth_path = tmp_path / "truth.csv"
        base = yaml.safe_load((CONFIGS / "service.yaml").read_text())
        base.update(config or {})
        self.config_path = tmp_path / "service.yaml"
        self.config_path.write_text(yaml.safe_dump(base))
        self.ground = MavlinkLink.open(
            f"udpin:127.0.0.1:{self.ground_port}", source_system=255, source_component=190
        )
        self.texts: list[tuple[float, str]] = []  # (wall, text) of the service's STATUSTEXTs
        self.named: list[Any] = []
        self.service: Process = geoavoid(
            "serve",
            "--config",
            str(self.config_path),
            "--connect",
            f"udpin:127.0.0.1:{self.service_port}",
        )
        outs = ["--out", f"udpout:127.0.0.1:{self.ground_port}"]
        outs += ["--out", f"udpout:127.0.0.1:{self.service_port}"]
        if extra_ground:
            outs += ["--out", f"udpout:127.0.0.1:{self.cli_port}"]
        self.sitl: Process = geoavoid(
            "sitl",
            "--lockstep",
            "--autopilot",
            autopilot,
            "--world",
            str(world),
            *outs,
            "--truth",
            str(self.truth_path),
            *sitl_args,
        )
        self.stats: dict[str, Any] = {}
        self.service_rc: int | None = None

    # -- the ground tool

    def _record(self, msg: Any) -> None:
        if msg.get_srcComponent() != SERVICE[1]:
            return
        kind = msg.get_type()
        if kind == "STATUSTEXT":
            self.texts.append((time.monotonic(), msg.text))
        elif kind == "NAMED_VALUE_FLOAT":
            self.named.append(msg)

    def pump(self, timeout_s: float) -> list[Any]:
        msgs = self.ground.recv(timeout_s)
        for msg in msgs:
            self._record(msg)
        now = time.monotonic()
        if self.ground.heartbeat_due(now):
            self.ground.send_heartbeat(now)
        return msgs

    def wait_text(self, pattern: str, timeout_s: float) -> str:
        """The first service STATUSTEXT (new or already seen) matching ``pattern``."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        seen = 0
        while True:
            for _, text in self.texts[seen:]:
                if regex.search(text):
                    return text
            seen = len(self.texts)
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"no service STATUSTEXT matching {pattern!r} in {timeout_s} s; got "
                    f"{[t for _, t in self.texts][-15:]}\nservice:\n"
                    + "\n".join(self.service.drain()[-20:])
                )
            self.pump(0.1)

    def start_up(self) -> None:
        """Wait for the autopilot and the service (IDLE) to be heard on the ground."""
        self.ground.wait_heartbeat(START_TIMEOUT_S)
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if any(
                m.get_type() == "HEARTBEAT" and m.get_srcComponent() == SERVICE[1]
                for m in self.pump(0.2)
            ):
                break
        else:
            raise AssertionError(
                "no HEARTBEAT from component 191:\n" + "\n".join(self.service.drain()[-20:])
            )
        # The service's first STATUSTEXTs may leave before the SITL has heard this ground
        # tool (and so before it routes to it); ``start`` retries until the service is ready.

    def upload(self, mission_path: Path) -> None:
        mission = load_mission(mission_path)
        world = load_world(self.world_path)
        items = items_from_mission(
            mission, world.home, with_home_item=self.autopilot == "ardupilot"
        )
        # The SITL times a mission transfer out on its own clock, which lockstep runs several
        # times faster than real time: a ground tool held up by a loaded machine can see the
        # upload cancelled (MAV_MISSION_OPERATION_CANCELLED). An operator uploads again.
        for attempt in range(1, UPLOAD_ATTEMPTS + 1):
            try:
                upload_mission(self.ground, items, on_message=self._record)
                break
            except ProtocolError as error:
                if "OPERATION_CANCELLED" not in str(error) or attempt == UPLOAD_ATTEMPTS:
                    raise
        for field, value in (mission.guidance.as_dict() if mission.guidance else {}).items():
            if field in GA_NAMES:
                self.set_param(GA_NAMES[field], value)

    def set_param(self, name: str, value: float) -> float:
        """PARAM_SET to component 191; returns the value its PARAM_VALUE reports."""
        msg = mavlink.MAVLink_param_set_message(
            *SERVICE, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32
        )
        for _attempt in range(3):
            self.ground.send(msg)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                for reply in self.pump(0.1):
                    if (
                        reply.get_type() == "PARAM_VALUE"
                        and reply.get_srcComponent() == SERVICE[1]
                        and reply.param_id == name
                    ):
                        return float(reply.param_value)
        raise AssertionError(f"no PARAM_VALUE for {name} from component 191")

    def command(self, command_id: int, params: tuple[float, ...] = ()) -> PendingCommand:
        return run_command(
            self.ground, command_id, params, target=SERVICE, check=False, on_message=self._record
        )

    def start(self) -> None:
        """MISSION_START, retried while the service has not yet seen the autopilot."""
        deadline = time.monotonic() + 10.0
        while True:
            pending = self.command(mavlink.MAV_CMD_MISSION_START)
            if pending.accepted or time.monotonic() > deadline:
                break
            self.pump(0.2)
        assert pending.accepted, pending

    def autopilot_command(self, command_id: int, params: tuple[float, ...]) -> PendingCommand:
        return run_command(
            self.ground, command_id, params, target=(1, 1), check=False, on_message=self._record
        )

    def mode_heartbeat(self, timeout_s: float = 5.0) -> Any:
        """The autopilot's next HEARTBEAT."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for msg in self.pump(0.1):
                if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    return msg
        raise AssertionError("no autopilot HEARTBEAT")

    def wait_at_rest(self, speed_mps: float = 0.1, timeout_s: float = 10.0) -> None:
        """Keep the ground link running until LOCAL_POSITION_NED shows the vehicle slower than
        ``speed_mps``: DONE is said on arrival, while the autopilot's hold is still braking."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for msg in self.pump(0.1):
                if msg.get_type() == "LOCAL_POSITION_NED" and math.hypot(msg.vx, msg.vy) < (
                        speed_mps):
                    return
        raise AssertionError(f"the vehicle did not come below {speed_mps} m/s")

    # -- the end

    def stop_service(self, timeout_s: float = 10.0) -> dict[str, Any]:
        """SIGTERM the service and read its final stats line."""
        self.service_rc = self.service.stop(timeout_s)
        for line in self.service.lines:
            if line.startswith("geoavoid serve: stats "):
                self.stats = json.loads(line[len("geoavoid serve: stats ") :])
        assert self.stats, "service printed no stats:\n" + "\n".join(self.service.lines[-30:])
        return self.stats

    def close(self) -> FlightTruth:
        if self.service_rc is None:
            self.stop_service()
        self.sitl.stop()
        self.ground.close()
        truth = read_truth(self.truth_path)
        t_track = float(self.stats.get("tracking_start_t_s") or math.nan)
        return FlightTruth(truth, t_track)

    def event_time(self, name: str) -> float:
        """Autopilot time of the service's first event ``name`` (phase or guidance mode)."""
        for t_s, event in self.stats["events"]:
            if event == name:
                return float(t_s)
        raise AssertionError(f"no event {name!r} in {self.stats['events']}")


def fly_until_tracking(rig: Rig, mission: Path = MISSION1) -> None:
    rig.start_up()
    rig.upload(mission)
    rig.start()
    rig.wait_text(r"geoavoid: FLYING", 60.0)
    # Let it track for a moment (lockstep runs a few times faster than real time).
    deadline = time.monotonic() + 0.3
    while time.monotonic() < deadline:
        rig.pump(0.05)


def is_hold(autopilot: str, heartbeat: mavlink.MAVLink_heartbeat_message) -> bool:
    mode = int(heartbeat.custom_mode)
    if autopilot == "px4":
        return (mode >> 16) & 0xFF == 4 and mode >> 24 == 3  # AUTO.LOITER
    return mode in (5, 17)  # LOITER, BRAKE


def wait_hold(rig: Rig) -> mavlink.MAVLink_heartbeat_message:
    deadline = time.monotonic() + HOLD_TIMEOUT_S
    while time.monotonic() < deadline:
        heartbeat = rig.mode_heartbeat()
        if is_hold(rig.autopilot, heartbeat):
            return heartbeat
    raise AssertionError("the autopilot never showed its hold mode")
