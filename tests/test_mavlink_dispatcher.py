"""Dispatcher: source filter, validity, two clocks, ages, rates, subscriptions.

Messages are real MAVLink 2 bytes: packed by the sender's pymavlink encoder (its own system
and component ids) and parsed back, exactly what a link hands the dispatcher.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.dispatcher import ALL, Clock, Dispatcher

Message = mavlink.MAVLink_message


class Sender:
    """One MAVLink node: encode a message as it would put it on the wire, parse it back."""

    def __init__(self, system: int = 1, component: int = 1) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self._parser = mavlink.MAVLink(None)

    def wire(self, msg: Message) -> Message:
        parsed = self._parser.parse_buffer(msg.pack(self.mav))
        assert parsed is not None
        assert len(parsed) == 1
        return parsed[0]

    def position(self, t_ms: int, x: float = 1.0, vx: float = 0.5) -> Message:
        return self.wire(self.mav.local_position_ned_encode(t_ms, x, 2.0, -5.0, vx, 0.0, 0.0))

    def attitude(self, t_ms: int, yaw: float = 0.3) -> Message:
        return self.wire(self.mav.attitude_encode(t_ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.1))


@pytest.fixture
def autopilot() -> Sender:
    return Sender(1, 1)


def test_autopilot_clock_is_the_newest_position_or_attitude(autopilot: Sender) -> None:
    d = Dispatcher()
    assert math.isnan(d.autopilot_time_s)
    d.handle(autopilot.position(1000), now_wall_s=50.0)
    d.handle(autopilot.attitude(1020), now_wall_s=50.001)
    d.handle(autopilot.position(1010), now_wall_s=50.002)  # another stream: the clock stays
    d.handle(autopilot.position(1005), now_wall_s=50.0025)  # reordered: dropped and counted
    assert d.out_of_order_counts == {"LOCAL_POSITION_NED": 1}
    assert d.autopilot_time_s == pytest.approx(1.020)
    # HEARTBEAT carries no time: it is stamped with the clock when it came.
    d.handle(autopilot.wire(autopilot.mav.heartbeat_encode(2, 12, 1, 0, 3)), now_wall_s=50.003)
    assert d.received("HEARTBEAT").autopilot_s == pytest.approx(1.020)
    d.handle(autopilot.attitude(1500), now_wall_s=50.5)
    assert d.autopilot_age_s("LOCAL_POSITION_NED") == pytest.approx(0.49)
    assert d.autopilot_age_s("HEARTBEAT") == pytest.approx(0.48)
    assert d.age_s("LOCAL_POSITION_NED", now_wall_s=51.0) == pytest.approx(0.998)
    assert d.age_s("OBSTACLE_DISTANCE", 51.0) == math.inf
    assert d.autopilot_age_s("OBSTACLE_DISTANCE") == math.inf
    assert d.latest("LOCAL_POSITION_NED").time_boot_ms == 1010


def test_autopilot_reboot_restarts_the_clock(autopilot: Sender) -> None:
    d = Dispatcher()
    d.handle(autopilot.position(600_000), 1.0)
    d.handle(autopilot.attitude(600_000), 1.0)
    # Far behind: a reboot candidate, taken once three positions continue the new clock.
    assert not d.handle(autopilot.position(500), 2.0)
    assert not d.handle(autopilot.attitude(500), 2.0)  # its own stream: a candidate too
    assert not d.handle(autopilot.position(520), 2.02)
    assert d.autopilot_time_s == pytest.approx(600.0)
    assert d.handle(autopilot.position(540), 2.04)
    assert d.autopilot_time_s == pytest.approx(0.54)
    assert d.clock_resets == 1
    assert d.handle(autopilot.attitude(540), 2.04)  # every stream starts again from the reboot


def test_rates_on_both_clocks(autopilot: Sender) -> None:
    d = Dispatcher(rate_window_s=1.0)
    # 50 Hz of simulated time arriving at 10x real time (lockstep running fast): 5 ms apart.
    for i in range(200):
        d.handle(autopilot.position(20 * i), now_wall_s=100.0 + 0.002 * i)
    assert d.rate_hz("LOCAL_POSITION_NED", Clock.AUTOPILOT) == pytest.approx(50.0)
    assert d.rate_hz("LOCAL_POSITION_NED", Clock.WALL) == pytest.approx(500.0)
    assert d.rate_hz("ATTITUDE") == 0.0
    assert d.rate_problems({"LOCAL_POSITION_NED": 50.0}) == ()
    problems = d.rate_problems({"LOCAL_POSITION_NED": 100.0, "ATTITUDE": 50.0})
    assert problems == (
        "LOCAL_POSITION_NED: 50.0 Hz, expected 100 Hz",
        "ATTITUDE: 0.0 Hz, expected 50 Hz",
    )


@pytest.mark.parametrize(
    ("field", "value", "reason"),
    [
        ("x", math.nan, "x not finite"),
        ("vz", math.inf, "vz not finite"),
        ("y", 3.0e6, "y out of range"),
        ("vx", 500.0, "vx out of range"),
    ],
)
def test_invalid_positions_are_dropped_and_counted(
    autopilot: Sender, field: str, value: float, reason: str
) -> None:
    d = Dispatcher()
    seen: list[Message] = []
    d.subscribe("LOCAL_POSITION_NED", seen.append)
    fields = {"x": 1.0, "y": 2.0, "z": -5.0, "vx": 0.0, "vy": 0.0, "vz": 0.0, field: value}
    msg = autopilot.wire(autopilot.mav.local_position_ned_encode(10, **fields))
    assert not d.handle(msg, 1.0)
    assert d.invalid_counts == {("LOCAL_POSITION_NED", reason): 1}
    assert seen == []
    assert d.latest("LOCAL_POSITION_NED") is None
    assert math.isnan(d.autopilot_time_s)  # a bad stamp-bearer does not move the clock


def test_invalid_attitudes_are_dropped(autopilot: Sender) -> None:
    d = Dispatcher()
    assert not d.handle(autopilot.attitude(10, yaw=math.nan), 1.0)
    assert not d.handle(autopilot.attitude(10, yaw=7.0), 1.0)
    assert d.handle(autopilot.attitude(10, yaw=-3.1), 1.0)
    assert d.invalid_counts == {
        ("ATTITUDE", "yaw not finite"): 1,
        ("ATTITUDE", "yaw out of range"): 1,
    }
    assert d.invalid_total == 2


def test_telemetry_only_from_the_vehicle(autopilot: Sender) -> None:
    d = Dispatcher()
    other_vehicle = Sender(2, 1)
    companion = Sender(1, 197)  # another component on our vehicle, e.g. an obstacle sensor
    assert not d.handle(other_vehicle.position(10), 1.0)
    assert not d.handle(companion.position(10), 1.0)  # position only from the autopilot
    scan = companion.wire(
        companion.mav.obstacle_distance_encode(
            5, 0, [100] * 72, 5, 20, 500, increment_f=5.0, angle_offset=0.0, frame=12
        )
    )
    assert d.handle(scan, 1.0)  # sensor messages from any component of the vehicle
    assert d.handle(autopilot.position(10), 1.0)
    assert d.foreign_counts == {"LOCAL_POSITION_NED": 2}
    assert d.count("LOCAL_POSITION_NED") == 1


def test_messages_addressed_to_us_come_from_anyone() -> None:
    d = Dispatcher()
    ground = Sender(255, 190)
    got: list[Message] = []
    d.subscribe("COMMAND_LONG", got.append)
    to_us = ground.wire(ground.mav.command_long_encode(1, 191, 300, 0, 0, 0, 0, 0, 0, 0, 0))
    to_autopilot = ground.wire(ground.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    broadcast = ground.wire(ground.mav.command_long_encode(0, 0, 193, 0, 0, 0, 0, 0, 0, 0, 0))
    assert d.handle(to_us, 1.0)
    assert not d.handle(to_autopilot, 1.0)
    assert d.handle(broadcast, 1.0)
    assert [m.command for m in got] == [300, 193]


def test_subscribers_see_accepted_messages_in_order(autopilot: Sender) -> None:
    d = Dispatcher()
    calls: list[str] = []
    d.subscribe("ATTITUDE", lambda m: calls.append(f"att {m.time_boot_ms}"))
    d.subscribe(ALL, lambda m: calls.append(f"all {m.get_type()}"))
    batch = [autopilot.attitude(1), autopilot.position(2), autopilot.attitude(3, math.nan)]
    n = d.handle_all(batch, 0.0)
    assert n == 2
    assert calls == ["att 1", "all ATTITUDE", "all LOCAL_POSITION_NED"]


def test_bad_obstacle_scan_geometry_is_invalid(autopilot: Sender) -> None:
    d = Dispatcher()
    scan = autopilot.wire(
        autopilot.mav.obstacle_distance_encode(
            5, 0, [100] * 72, 0, 20, 500, increment_f=0.0, angle_offset=0.0, frame=12
        )
    )
    assert not d.handle(scan, 1.0)
    assert d.invalid_counts == {("OBSTACLE_DISTANCE", "increment not positive"): 1}
