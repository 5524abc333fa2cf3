"""The client layer against the real ``geoavoid sitl`` subprocess, both personalities.

One SITL per personality (module scope, ``--lockstep``) on a free loopback port; the client
listens with ``udpin`` as the service does. Lockstep keeps the flight independent of the load
on the machine: while setpoints stream the SITL waits for each one, otherwise it free-runs at
its fixed speed-up (20x), which the timing checks below only bound loosely. Tests run in file
order: the mission tests on the ground, then the flight (arm, take off, offboard/guided,
velocity setpoints echoing each LOCAL_POSITION_NED's time_boot_ms, hold).
"""

from __future__ import annotations

import itertools
import math
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ProtocolError
from geoavoid_mav.files import Home, load_mission, load_mission_text
from geoavoid_mav.mavlink.commands import CommandResult, CommandSender, message_interval_command
from geoavoid_mav.mavlink.dispatcher import Clock, Dispatcher
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.mavlink.mission_client import download_mission, upload_mission
from geoavoid_mav.mavlink.mission_items import (
    home_from_message,
    items_from_mission,
    mission_from_items,
)
from geoavoid_mav.mavlink.modes import FlightMode
from geoavoid_mav.mavlink.profiles import ArduPilotProfile, AutopilotProfile, Px4Profile
from geoavoid_mav.mavlink.setpoints import SetpointLimits, SetpointWriter
from tests.tools.net import free_udp_port
from tests.tools.processes import Process, geoavoid

Message = mavlink.MAVLink_message
CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "missions"
LOCKSTEP_FREE_RUN_SPEEDUP = 20.0  # the SITL's default pace when no setpoint stream is active
STARTUP_TIMEOUT_S = 30.0  # interpreter start and imports on a loaded 2-core machine


class Vehicle:
    """The client side as the service wires it: link, dispatcher, command sender, setpoints."""

    def __init__(self, link: MavlinkLink, proc: Process) -> None:
        self.link = link
        self.proc = proc
        self.dispatcher = Dispatcher()
        self.commands = CommandSender(link)
        self.setpoints = SetpointWriter(link, limits=SetpointLimits(v_max_mps=2.0))
        self.info = link.wait_heartbeat(STARTUP_TIMEOUT_S)
        self.profile: AutopilotProfile = self.info.profile
        self.command: Callable[[float, float, float], tuple[float, float, float]] | None = None

    def pump(self, wall_s: float, until: Callable[[], bool] | None = None) -> bool:
        """Run the loop for up to ``wall_s``; with ``command`` set, answer every
        LOCAL_POSITION_NED with one setpoint (vx, vy, omega ENU) stamped with its time."""
        deadline = time.monotonic() + wall_s
        while time.monotonic() < deadline:
            now = time.monotonic()
            for msg in self.link.recv(0.02):
                if self.commands.on_message(msg) is not None:
                    continue
                if not self.dispatcher.handle(msg, now):
                    continue
                if msg.get_type() == "LOCAL_POSITION_NED" and self.command is not None:
                    vx, vy, omega = self.command(msg.x, msg.y, msg.z)
                    # vz 0: both autopilots hold the altitude a zero climb rate starts at.
                    self.setpoints.send(vx, vy, omega, time_boot_ms=msg.time_boot_ms)
            self.commands.tick(now)
            if self.link.heartbeat_due(now):
                self.link.send_heartbeat(now)
            if until is not None and until():
                return True
        return until is None

    def run(self, specs: tuple, wall_s: float = 5.0) -> CommandResult:
        """Send a profile's command sequence, keep the loop running, return the last result."""
        result = CommandResult.TIMEOUT
        for spec in specs:
            pending = self.commands.start(spec)
            self.pump(wall_s, until=lambda p=pending: p.done)
            assert pending.result is not None, f"{spec.name} still pending"
            result = pending.result
            if result is not CommandResult.ACCEPTED:
                return result
        return result

    def heartbeat_shows(self, test: Callable[[Message], bool], wall_s: float = 5.0) -> bool:
        def shown() -> bool:
            hb = self.dispatcher.latest("HEARTBEAT")
            return hb is not None and test(hb)

        return self.pump(wall_s, until=shown)

    @property
    def position(self) -> Message:
        msg = self.dispatcher.latest("LOCAL_POSITION_NED")
        assert msg is not None
        return msg

    @property
    def home(self) -> Home:
        msg = self.dispatcher.latest("HOME_POSITION")
        assert msg is not None
        return home_from_message(msg)


@pytest.fixture(scope="module", params=["px4", "ardupilot"])
def vehicle(request: pytest.FixtureRequest) -> Iterator[Vehicle]:
    port = free_udp_port()
    link = MavlinkLink.open(f"udpin:127.0.0.1:{port}")
    proc = geoavoid(
        "sitl", "--autopilot", request.param, "--out", f"udpout:127.0.0.1:{port}",
        "--lockstep",
    )
    try:
        v = Vehicle(link, proc)
        v.pump(1.0, until=lambda: v.dispatcher.latest("HOME_POSITION") is not None)
        yield v
    finally:
        proc.stop()
        link.close()


def test_heartbeat_picks_the_personality(vehicle: Vehicle) -> None:
    expected = Px4Profile if vehicle.proc.argv[vehicle.proc.argv.index("--autopilot") + 1] == (
        "px4") else ArduPilotProfile
    assert isinstance(vehicle.profile, expected)
    assert (vehicle.info.system_id, vehicle.info.component_id) == (1, 1)
    assert vehicle.info.vehicle_type == mavlink.MAV_TYPE_QUADROTOR
    hb = vehicle.dispatcher.latest("HEARTBEAT")
    assert not vehicle.profile.is_armed(hb)
    assert vehicle.link.stats.bad_data == 0
    assert vehicle.dispatcher.invalid_total == 0


def test_message_interval_and_measured_rates(vehicle: Vehicle) -> None:
    d = vehicle.dispatcher
    vehicle.pump(0.5)
    # The default 50 Hz, measured on the autopilot clock whatever the speed-up.
    assert d.rate_hz("LOCAL_POSITION_NED", Clock.AUTOPILOT) == pytest.approx(50.0, rel=0.05)
    # On the wall clock it arrives faster (simulated time runs ahead), whatever the load.
    assert d.rate_hz("LOCAL_POSITION_NED", Clock.WALL) > 50.0 * 1.5
    assert vehicle.run((message_interval_command(mavlink.MAVLINK_MSG_ID_ATTITUDE, 25.0),)) is (
        CommandResult.ACCEPTED)
    vehicle.pump(0.6)
    assert d.rate_hz("ATTITUDE", Clock.AUTOPILOT) == pytest.approx(25.0, rel=0.1)
    assert d.rate_problems({"ATTITUDE": 50.0}) == ("ATTITUDE: 25.0 Hz, expected 50 Hz",)
    assert vehicle.run((message_interval_command(mavlink.MAVLINK_MSG_ID_ATTITUDE, 50.0),)) is (
        CommandResult.ACCEPTED)
    vehicle.pump(0.6)
    assert d.rate_problems({"ATTITUDE": 50.0, "LOCAL_POSITION_NED": 50.0}) == ()
    # The autopilot clock is the SITL's simulated time, not ours: it runs ahead of the wall
    # clock (up to the free-run speed-up).
    t0_sim, t0_wall = d.autopilot_time_s, time.monotonic()
    vehicle.pump(0.5)
    ratio = (d.autopilot_time_s - t0_sim) / (time.monotonic() - t0_wall)
    assert 1.5 < ratio < LOCKSTEP_FREE_RUN_SPEEDUP * 1.3


def test_stranger_heartbeat_does_not_take_the_link(vehicle: Vehicle) -> None:
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    stranger.settimeout(0.3)
    try:
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)  # claims to be the autopilot
        hb = mav.heartbeat_encode(2, 12, 1, 0, 3)
        stranger.sendto(hb.pack(mav), vehicle.link.local_address)
        vehicle.pump(0.2)
        assert vehicle.link.stats.foreign_packets >= 1
        result = vehicle.run((message_interval_command(mavlink.MAVLINK_MSG_ID_ATTITUDE, 50.0),))
        assert result is CommandResult.ACCEPTED  # the command went to the SITL and back
        with pytest.raises(TimeoutError):
            stranger.recvfrom(65535)
    finally:
        stranger.close()


def test_mission_round_trip(vehicle: Vehicle) -> None:
    home_item = vehicle.profile.home_item_at_seq0
    mission = load_mission(CONFIGS / "paper_example2.yaml")
    items = items_from_mission(mission, vehicle.home, with_home_item=home_item)
    upload_mission(vehicle.link, items)
    downloaded = download_mission(vehicle.link)
    assert len(downloaded) == len(items)
    back = mission_from_items(downloaded, vehicle.home, mission.name, with_home_item=home_item)
    for got, want in zip(back.waypoints_enu_m(), mission.waypoints_enu_m(), strict=True):
        assert got == pytest.approx(want, abs=0.006)  # the 1e-7 degree grid
    assert (back.speed_mps, back.altitude_m, back.on_arrival) == (
        mission.speed_mps, mission.altitude_m, mission.on_arrival)
    assert back.turn_radii_m()[1:-1] == mission.turn_radii_m()[1:-1]


class CutLink:
    """The link, with a switch that kills it both ways (for the upload cut off midway)."""

    def __init__(self, link: MavlinkLink, cut_when: Callable[[Message], bool]) -> None:
        self._link = link
        self._cut_when = cut_when
        self.cut = False
        self.mav = link.mav
        self.source_system = link.source_system
        self.source_component = link.source_component

    def send(self, msg: Message) -> None:
        self.cut = self.cut or self._cut_when(msg)
        if not self.cut:
            self._link.send(msg)

    def recv(self, timeout_s: float) -> list[Message]:
        msgs = self._link.recv(timeout_s)
        return [] if self.cut else msgs

    def heartbeat_due(self, now_s: float) -> bool:
        return self._link.heartbeat_due(now_s)

    def send_heartbeat(self, now_s: float | None = None) -> None:
        self._link.send_heartbeat(now_s)


def test_upload_cut_off_midway_keeps_the_old_mission(vehicle: Vehicle) -> None:
    home_item = vehicle.profile.home_item_at_seq0
    old = items_from_mission(load_mission(CONFIGS / "paper_example1.yaml"), vehicle.home,
                             with_home_item=home_item)
    upload_mission(vehicle.link, old)
    new_mission = load_mission_text(
        "name: long\nframe: enu\naltitude_m: 4.0\nspeed_mps: 1.0\non_arrival: land\n"
        "waypoints: [[0, 0], [5, 0], [5, 5], [0, 5], [0, 10], [5, 10]]\n"
    )
    new = items_from_mission(new_mission, vehicle.home, with_home_item=home_item)
    cut = CutLink(vehicle.link,
                  lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq >= 3)
    progress: list[int] = []
    with pytest.raises(ProtocolError, match=rf"stalled after seq 3 of {len(new)}"):
        upload_mission(cut, new, timeout_s=0.2, retries=2,
                       progress=lambda done, _total: progress.append(done))
    assert progress == [1, 2, 3, 4]  # items 0-2 arrived; item 3 was lost with the link
    # The client told the SITL it gave up (MISSION_ACK OPERATION_CANCELLED), so the SITL has
    # dropped the half-received list: a download right away answers, with the old mission.
    downloaded = download_mission(vehicle.link)
    start = 1 if home_item else 0
    assert [(i.command, i.x, i.y, i.z) for i in downloaded[start:]] == [
        (i.command, i.x, i.y, i.z) for i in old[start:]
    ]


def test_flight_arm_takeoff_offboard_setpoints_hold(vehicle: Vehicle) -> None:
    profile = vehicle.profile
    altitude_m = 3.0
    if profile.mode_before_arm:
        assert vehicle.run(profile.enter_offboard()) is CommandResult.ACCEPTED
        assert vehicle.heartbeat_shows(profile.is_offboard)
    assert vehicle.run(profile.arm()) is CommandResult.ACCEPTED
    assert vehicle.heartbeat_shows(profile.is_armed)
    result = vehicle.run(profile.takeoff(altitude_m, home_alt_amsl_m=vehicle.home.alt_m))
    assert result is CommandResult.ACCEPTED
    assert vehicle.pump(10.0, until=lambda: -vehicle.position.z > altitude_m - 0.3)

    # Stream setpoints (1 m/s east, paper frame) answering each LOCAL_POSITION_NED.
    vehicle.command = lambda _x, _y, _z: (1.0, 0.0, 0.0)
    t_start = vehicle.dispatcher.autopilot_time_s
    vehicle.pump(10.0, until=lambda: vehicle.dispatcher.autopilot_time_s
                 > t_start + profile.stream_before_offboard_s)
    if not profile.mode_before_arm:
        assert vehicle.run(profile.enter_offboard()) is CommandResult.ACCEPTED
    assert vehicle.heartbeat_shows(profile.is_offboard)
    east_start = vehicle.position.y
    t_start = vehicle.dispatcher.autopilot_time_s
    answered: list[int] = []
    vehicle.dispatcher.subscribe("LOCAL_POSITION_NED", lambda m: answered.append(m.time_boot_ms))
    wall_start = time.monotonic()
    vehicle.pump(10.0, until=lambda: vehicle.dispatcher.autopilot_time_s > t_start + 3.0)
    sim_per_wall = (vehicle.dispatcher.autopilot_time_s - t_start) / (time.monotonic() - wall_start)
    # Lockstep: one 20 ms control period per LOCAL_POSITION_NED, each answered by a setpoint
    # stamped with its time_boot_ms, and faster than the SITL's 0.2 s wall-clock wait would
    # allow (0.1 simulated s per wall s): every step was released by our echo, not the timeout.
    assert {b - a for a, b in itertools.pairwise(answered)} == {20}
    assert vehicle.setpoints.last is not None
    assert vehicle.setpoints.last.time_boot_ms == answered[-1]
    assert sim_per_wall > 0.3
    print(f"lockstep with setpoints echoed: {sim_per_wall:.1f} simulated s per wall s")
    assert vehicle.position.vy == pytest.approx(1.0, abs=0.15)  # east on the wire is y
    assert abs(vehicle.position.vx) < 0.15
    assert vehicle.position.y - east_start == pytest.approx(3.0, abs=0.8)
    assert -vehicle.position.z == pytest.approx(altitude_m, abs=0.4)
    stats = vehicle.setpoints.stats
    assert stats.sent > 100
    assert stats.nan_replaced == 0

    # Hold: stop streaming, ask for the hold mode; it counts once the heartbeat shows it.
    vehicle.command = None
    assert vehicle.run(profile.hold()) is CommandResult.ACCEPTED
    assert vehicle.heartbeat_shows(profile.is_hold)
    assert profile.flight_mode(vehicle.dispatcher.latest("HEARTBEAT")) in (
        FlightMode.HOLD, FlightMode.BRAKE)
    vehicle.pump(1.0)
    speed = math.hypot(vehicle.position.vx, vehicle.position.vy)
    assert speed < 0.5

