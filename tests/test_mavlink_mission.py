"""Mission items (the encoding) and the mission client over real UDP.

The vehicle side is the SITL's own mission protocol server (sitl.autopilot.mission_server),
run in-process behind a real UDP socket with its own MAVLink encoder (system 1, component 1):
the real protocol implementation the ``geoavoid sitl`` subprocess uses, without its physics.
Switches in the harness lose chosen messages or cut the link mid-upload.
"""

from __future__ import annotations

import dataclasses
import math
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError, ProtocolError
from geoavoid_mav.files import Frame, Home, Mission, OnArrival, dump_mission_yaml, load_mission
from geoavoid_mav.files import load_mission_text as parse_mission
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.mavlink.mission_client import (
    MissionDownload,
    MissionUpload,
    clear_mission,
    download_mission,
    upload_mission,
)
from geoavoid_mav.mavlink.mission_items import (
    FRAME_GLOBAL_RELATIVE_ALT_INT,
    MissionItem,
    f32_decimal,
    home_from_message,
    items_from_mission,
    mission_from_items,
    stored_alike,
)
from sitl.autopilot.mission_server import MissionServer

Message = mavlink.MAVLink_message
HOME = Home(lat=47.397742, lon=8.545594, alt_m=488.0)
CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "missions"

MISSION_TEXT = """
name: fillets
frame: enu
altitude_m: 5.0
speed_mps: 1.3
turn_radius_m: 1.5
final_approach_m: 2.0
on_arrival: land
waypoints: [[-5, 1], [1.6, 1], {x: 8.2, y: 16, turn_radius_m: 1.0}, [13.5, 16], [17.6, 14.6]]
"""


class MissionVehicle:
    """The SITL mission server on a UDP socket, served from a thread (simulated time = wall)."""

    def __init__(self, *, home_item: bool) -> None:
        self.server = MissionServer(home_item=home_item, item_timeout_s=0.3, max_retries=3)
        self.server.set_home(round(HOME.lat * 1e7), round(HOME.lon * 1e7), HOME.alt_m)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.01)
        self.address = self.sock.getsockname()
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.client: tuple[str, int] | None = None
        # ``lose``: drop the messages it matches. ``cut_when``: the first message it matches
        # takes the link down, nothing passes either way until ``restore``.
        self.lose: Callable[[Message], bool] = lambda _msg: False
        self.cut_when: Callable[[Message], bool] = lambda _msg: False
        self.lose_out: Callable[[Message], bool] = lambda _msg: False  # vehicle -> client
        self.dropped_out = 0
        self.received: list[Message] = []
        self.link_down = False  # set by the first cut message: then nothing passes either way
        self.dropped = 0
        self._t0 = time.monotonic()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def restore(self) -> None:
        """The link comes back; nothing is cut any more."""
        self.lose = lambda _msg: False
        self.cut_when = lambda _msg: False
        self.link_down = False

    def _send(self, msg: Message) -> None:
        if self.lose_out(msg):
            self.dropped_out += 1
            return
        if self.client is not None and not self.link_down:
            with self._lock:
                self.sock.sendto(msg.pack(self.mav), self.client)

    def _loop(self) -> None:
        while not self._stop.is_set():
            now_s = time.monotonic() - self._t0
            try:
                data, address = self.sock.recvfrom(65535)
            except TimeoutError:
                data = b""
            for msg in self.parser.parse_buffer(data) or [] if data else []:
                if msg.get_type() == "BAD_DATA":
                    continue
                if not self.link_down and self.cut_when(msg):
                    self.link_down = True
                if self.link_down or self.lose(msg):
                    self.dropped += 1
                    continue
                self.client = address
                self.received.append(msg)
                self.server.handle(msg, self._send, now_s)
            self.server.tick(now_s, self._send)

    def heartbeat(self) -> None:
        with self._lock:
            msg = self.mav.heartbeat_encode(2, 3, 1, 0, 3)
            self.sock.sendto(msg.pack(self.mav), self.client)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()


@pytest.fixture(params=[False, True], ids=["px4", "ardupilot"])
def vehicle(request: pytest.FixtureRequest) -> MissionVehicle:
    v = MissionVehicle(home_item=request.param)
    yield v
    v.close()


@pytest.fixture
def link(vehicle: MissionVehicle) -> MavlinkLink:
    opened = MavlinkLink.open("udpin:127.0.0.1:0")
    vehicle.client = opened.local_address
    vehicle.heartbeat()
    opened.wait_heartbeat(2.0)
    yield opened
    opened.close()


def _mission() -> Mission:
    return parse_mission(MISSION_TEXT, "fillets.yaml")


# ------------------------------------------------------------------------- the encoding


def test_items_carry_the_mission_as_documented() -> None:
    items = items_from_mission(_mission(), HOME, with_home_item=True)
    commands = [item.command for item in items]
    assert commands == [16, 178, 16, 16, 16, 16, 16, 21]
    home, speed, s, *interior, t, land = items
    assert [item.seq for item in items] == list(range(8))
    assert (home.frame, home.x, home.y, home.z) == (0, 473977420, 85455940, 488.0)
    assert (speed.param1, speed.param2, speed.param3) == (1.0, pytest.approx(1.3), -1.0)
    for wp in (s, *interior, t):
        assert wp.frame == FRAME_GLOBAL_RELATIVE_ALT_INT
        assert wp.z == 5.0
        assert math.isnan(wp.param4)
    assert [wp.param3 for wp in interior] == [1.5, 1.0, 1.5]  # fillet radii
    assert (s.param3, t.param3) == (1.5, 1.5)  # the default radius rides on S and T
    assert (s.param2, t.param2) == (0.0, 2.0)  # final approach on T
    assert (land.x, land.y, land.z) == (t.x, t.y, 0.0)
    # S at (-5, 1) m enu: 1 m north, 5 m west of home. WGS-84 at 47.3977 deg N gives
    # 111 180 m per degree of latitude and 75 508 m per degree of longitude.
    assert s.x - home.x == round(1.0 / 111_180 * 1e7)
    assert home.y - s.y == round(5.0 / 75_508 * 1e7)


def test_px4_missions_have_no_home_item_and_hold_at_the_end() -> None:
    mission = load_mission(CONFIGS / "paper_example1.yaml")
    items = items_from_mission(mission, HOME)
    assert items[0].command == mavlink.MAV_CMD_DO_CHANGE_SPEED
    last = items[-1]
    expected_arrival = {OnArrival.HOLD: 17, OnArrival.LAND: 21}[mission.on_arrival]
    assert last.command == expected_arrival


def test_items_to_mission_to_items_is_exact() -> None:
    for with_home in (False, True):
        items = items_from_mission(_mission(), HOME, with_home_item=with_home)
        for frame in (Frame.ENU, Frame.NED, Frame.GLOBAL):
            back = mission_from_items(items, HOME, "fillets", frame=frame, with_home_item=with_home)
            assert back.frame is frame
            assert items_from_mission(back, HOME, with_home_item=with_home) == items


def test_mission_to_items_to_mission() -> None:
    mission = _mission()
    items = items_from_mission(mission, HOME)
    back = mission_from_items(items, HOME, "fillets")
    assert (back.name, back.frame, back.on_arrival) == ("fillets", Frame.ENU, OnArrival.LAND)
    assert (back.altitude_m, back.speed_mps, back.final_approach_m) == (5.0, 1.3, 2.0)
    assert back.turn_radius_m == 1.5
    assert [wp.turn_radius_m for wp in back.waypoints] == [None, None, 1.0, None, None]
    for wp, original in zip(back.waypoints, mission.waypoints, strict=True):
        # The 1e-7 degree grid: 1.1 cm north, 0.75 cm east at this latitude.
        assert wp.x == pytest.approx(original.x, abs=0.006)
        assert wp.y == pytest.approx(original.y, abs=0.006)
    # In the global frame the grid is the file's own resolution: exact.
    global_mission = mission_from_items(items, HOME, "fillets", frame=Frame.GLOBAL)
    again = mission_from_items(
        items_from_mission(global_mission, None), None, "fillets", frame=Frame.GLOBAL
    )
    assert again == global_mission


def test_downloaded_yaml_uploads_back_unchanged(tmp_path: Path) -> None:
    items = items_from_mission(_mission(), HOME, with_home_item=True)
    back = mission_from_items(items, HOME, "out", with_home_item=True)
    path = tmp_path / "out.yaml"
    path.write_text(dump_mission_yaml(back))
    reloaded = load_mission(path)
    assert reloaded == back
    assert items_from_mission(reloaded, HOME, with_home_item=True) == items


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda items: [i for i in items if i.command != 178], "no MAV_CMD_DO_CHANGE_SPEED"),
        (lambda items: items[:2] + items[-1:], "1 MAV_CMD_NAV_WAYPOINT, at least 2"),
        (lambda items: _replace(items, 3, z=7.0), r"items\[3\]\.z: altitude 7 m"),
        (lambda items: _replace(items, 2, frame=1), r"items\[2\]\.frame: 1"),
        (lambda items: _replace(items, 4, command=31), r"items\[4\]: MAV_CMD_NAV_LOITER_TO_ALT"),
        (lambda items: [*items, items[-1].with_seq(len(items))], "after MAV_CMD_NAV_LAND"),
        (lambda items: _replace(items, 0, param1=3.0), r"items\[0\]\.param1: speed type 3"),
    ],
)
def test_items_that_are_not_a_geoavoid_mission_are_named(
    edit: Callable[[list[MissionItem]], list[MissionItem]], message: str
) -> None:
    items = edit(items_from_mission(_mission(), HOME))
    with pytest.raises(ConfigError, match=message):
        mission_from_items(items, HOME, "bad")


def test_a_fillet_that_does_not_fit_is_caught_on_the_way_back() -> None:
    items = _replace(items_from_mission(_mission(), HOME), 2, param3=40.0)
    with pytest.raises(ConfigError, match="waypoints"):
        mission_from_items(items, HOME, "bad")


def _replace(items: list[MissionItem], index: int, **changes: float) -> list[MissionItem]:
    values = {name: getattr(items[index], name) for name in MissionItem.__dataclass_fields__}
    values.update(changes)
    return [*items[:index], MissionItem(**values), *items[index + 1:]]


def test_float32_values_print_back_as_written() -> None:
    assert f32_decimal(MissionItem(0, 0, 0, param2=1.3).param2) == 1.3
    assert f32_decimal(MissionItem(0, 0, 0, param2=0.1).param2) == 0.1
    assert f32_decimal(MissionItem(0, 0, 0, z=120.0).z) == 120.0


# ------------------------------------------------------------------------- over UDP


def _stored(vehicle: MissionVehicle) -> list[MissionItem]:
    return [MissionItem.from_message(m) for m in vehicle.server.items]


def _same_fields(a: list[MissionItem], b: list[MissionItem], skip_seq0: bool) -> None:
    """Equal but for ``current`` (a download marks the current item), and for ArduPilot's
    seq 0, which reads back as the vehicle's home whatever was written there; ArduPilot's
    items as ArduCopter stores them (:func:`stored_alike`: frames and centimetres)."""
    start = 1 if skip_seq0 else 0
    assert len(a) == len(b)
    for x, y in zip(a[start:], b[start:], strict=True):
        if skip_seq0:
            assert stored_alike(y, x), (y, x)
        else:
            assert x == dataclasses.replace(y, current=x.current)


def test_upload_download_round_trip(vehicle: MissionVehicle, link: MavlinkLink) -> None:
    home_item = vehicle.server.home_item
    items = items_from_mission(_mission(), HOME, with_home_item=home_item)
    progress: list[tuple[int, int]] = []
    upload_mission(link, items, progress=lambda done, total: progress.append((done, total)))
    assert progress == [(i, len(items)) for i in range(1, len(items) + 1)]
    _same_fields(_stored(vehicle), items, skip_seq0=False)

    downloaded = download_mission(link)
    _same_fields(downloaded, items, skip_seq0=home_item)
    mission = mission_from_items(downloaded, HOME, "fillets", with_home_item=home_item)
    assert mission == mission_from_items(items, HOME, "fillets", with_home_item=home_item)
    assert mission.on_arrival is OnArrival.LAND


def test_upload_cut_off_midway_keeps_the_old_mission(
    vehicle: MissionVehicle, link: MavlinkLink
) -> None:
    home_item = vehicle.server.home_item
    old = items_from_mission(load_mission(CONFIGS / "paper_example1.yaml"), HOME,
                             with_home_item=home_item)
    upload_mission(link, old)
    new = items_from_mission(_mission(), HOME, with_home_item=home_item)
    assert len(new) != len(old)

    # The link dies (both ways) when item 3 is on its way: the vehicle has items 0-2.
    vehicle.cut_when = lambda msg: msg.get_type() == "MISSION_ITEM_INT" and msg.seq >= 3
    start = time.monotonic()
    with pytest.raises(
        ProtocolError, match=rf"mission upload: stalled after seq 3 of {len(new)}: nothing from"
    ):
        upload_mission(link, new, timeout_s=0.2, retries=2)
    assert time.monotonic() - start < 3.0
    assert vehicle.dropped >= 1
    time.sleep(0.5)  # the vehicle's own item timeout runs out meanwhile
    vehicle.restore()
    _same_fields(_stored(vehicle), old, skip_seq0=False)
    _same_fields(download_mission(link), old, skip_seq0=home_item)


def test_refused_upload_names_the_result(vehicle: MissionVehicle, link: MavlinkLink) -> None:
    items = items_from_mission(_mission(), HOME, with_home_item=vehicle.server.home_item)
    bad = [*items[:2], MissionItem(seq=2, frame=77, command=16), *items[3:]]
    expected = rf"refused after seq 2 of {len(items)}: MAV_MISSION_UNSUPPORTED_FRAME"
    with pytest.raises(ProtocolError, match=expected):
        upload_mission(link, bad)


def test_download_resends_a_lost_request(vehicle: MissionVehicle, link: MavlinkLink) -> None:
    items = items_from_mission(_mission(), HOME, with_home_item=vehicle.server.home_item)
    upload_mission(link, items)
    lost: list[int] = []

    def lose_first_two_item_requests(msg: Message) -> bool:
        if msg.get_type() == "MISSION_REQUEST_INT" and msg.seq == 4 and len(lost) < 2:
            lost.append(msg.seq)
            return True
        return False

    vehicle.lose = lose_first_two_item_requests
    transfer = MissionDownload(link, timeout_s=0.1, retries=3)
    transfer.start()
    deadline = time.monotonic() + 3.0
    while not transfer.done and time.monotonic() < deadline:
        for msg in link.recv(0.02):
            transfer.on_message(msg)
        transfer.tick()
    assert transfer.error is None
    assert lost == [4, 4]
    assert len(transfer.items) == len(items)


def test_download_without_answer_names_what_is_missing(vehicle: MissionVehicle,
                                                        link: MavlinkLink) -> None:
    vehicle.lose = lambda _msg: True
    with pytest.raises(ProtocolError, match=r"no MISSION_COUNT from \(1, 1\) after 3 requests"):
        download_mission(link, timeout_s=0.1, retries=2)


def test_clear_then_download_is_empty(vehicle: MissionVehicle, link: MavlinkLink) -> None:
    upload_mission(link, items_from_mission(_mission(), HOME,
                                            with_home_item=vehicle.server.home_item))
    clear_mission(link)
    downloaded = download_mission(link)
    # ArduPilot keeps its home item; PX4's list is empty.
    assert len(downloaded) == (1 if vehicle.server.home_item else 0)


def test_upload_without_any_request_fails_and_cancels(link: MavlinkLink,
                                                      vehicle: MissionVehicle) -> None:
    vehicle.lose = lambda msg: msg.get_type() == "MISSION_COUNT"
    transfer = MissionUpload(link, items_from_mission(_mission(), HOME), timeout_s=0.1, retries=1)
    transfer.start()
    deadline = time.monotonic() + 2.0
    while not transfer.done and time.monotonic() < deadline:
        for msg in link.recv(0.02):
            transfer.on_message(msg)
        transfer.tick()
    assert transfer.failed
    assert "no MISSION_REQUEST from (1, 1) after 2 counts" in str(transfer.error)
    assert vehicle.dropped == 2


def test_items_with_wrong_seq_are_refused_before_sending(link: MavlinkLink) -> None:
    items = items_from_mission(_mission(), HOME)
    with pytest.raises(ConfigError, match=r"items\[1\]\.seq: 5, expected 1"):
        MissionUpload(link, [items[0], items[1].with_seq(5)])


def test_lost_final_ack_is_recovered_by_repeating_the_last_item(
    vehicle: MissionVehicle, link: MavlinkLink
) -> None:
    items = items_from_mission(_mission(), HOME, with_home_item=vehicle.server.home_item)
    lost: list[int] = []

    def lose_first_ack(msg: Message) -> bool:
        if msg.get_type() == "MISSION_ACK" and not lost:
            lost.append(int(msg.type))
            return True
        return False

    vehicle.lose_out = lose_first_ack
    upload_mission(link, items, timeout_s=0.2, retries=2)
    assert lost == [mavlink.MAV_MISSION_ACCEPTED]
    last_seq = len(items) - 1
    sent_last = [m for m in vehicle.received
                 if m.get_type() == "MISSION_ITEM_INT" and m.seq == last_seq]
    assert len(sent_last) == 2
    _same_fields(_stored(vehicle), items, skip_seq0=False)


def test_no_final_ack_at_all_fails_naming_it(vehicle: MissionVehicle, link: MavlinkLink) -> None:
    items = items_from_mission(_mission(), HOME, with_home_item=vehicle.server.home_item)
    vehicle.lose_out = lambda msg: msg.get_type() == "MISSION_ACK"
    with pytest.raises(ProtocolError, match=r"no MISSION_ACK from \(1, 1\) after the last item "
                       r"\(sent 3 times\)"):
        upload_mission(link, items, timeout_s=0.1, retries=2)


def test_home_from_home_position_and_its_checks() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    q = [1.0, 0.0, 0.0, 0.0]
    msg = mav.home_position_encode(473977420, 85455940, 488000, 0, 0, 0, q, 0, 0, 0)
    assert home_from_message(msg) == HOME
    origin = mav.gps_global_origin_encode(473977420, 85455940, 488000)
    assert home_from_message(origin) == HOME
    bad = mav.home_position_encode(953977420, 85455940, 488000, 0, 0, 0, q, 0, 0, 0)
    with pytest.raises(ConfigError, match=r"HOME_POSITION\.latitude: 95\.3977 degrees"):
        home_from_message(bad)


def test_legacy_mission_item_is_scaled_per_frame() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    wp = mav.mission_item_encode(1, 191, 3, 6, 16, 0, 1, 0, 2.0, 1.5, 0, 47.3977420, 8.5455940, 5.0)
    item = MissionItem.from_message(wp)
    # float32 latitude: within a few 1e-7 degree steps of the intended point.
    assert abs(item.x - 473977420) <= 20
    assert abs(item.y - 85455940) <= 5
    assert (item.seq, item.frame, item.command, item.param2, item.param3) == (3, 6, 16, 2.0, 1.5)
    speed = mav.mission_item_encode(1, 191, 1, 2, 178, 0, 1, 1, 2.0, -1, 0, 0.0, 0.0, 0.0)
    assert (MissionItem.from_message(speed).x, MissionItem.from_message(speed).y) == (0, 0)
    local = mav.mission_item_encode(1, 191, 1, 1, 16, 0, 1, 0, 0, 0, 0, 1.25, -2.5, -5.0)
    assert (MissionItem.from_message(local).x, MissionItem.from_message(local).y) == (12500, -25000)


def test_read_back_compares_altitude_at_the_vehicles_centimetre() -> None:
    """ArduCopter 4.6.2 answered home z 488.1 with 488.0999755859375 (whole centimetres, cut
    toward zero); that is the same item. A 2 cm change, another field, or NaN is not."""
    sent = MissionItem(seq=0, frame=0, command=16, x=473977420, y=85455940, z=488.1)
    read = dataclasses.replace(sent, z=488.0999755859375, current=1)
    assert sent != read  # exact float32 equality is what failed against the real vehicle
    assert stored_alike(sent, read)
    assert stored_alike(sent, dataclasses.replace(sent, z=488.0901))  # truncated: < 1 cm lost
    assert not stored_alike(sent, dataclasses.replace(sent, z=488.08))
    assert not stored_alike(sent, dataclasses.replace(sent, z=math.nan))
    assert not stored_alike(sent, dataclasses.replace(read, x=473977421))
    assert not stored_alike(sent, dataclasses.replace(read, param1=1.0))
    assert not stored_alike(sent, dataclasses.replace(read, frame=FRAME_GLOBAL_RELATIVE_ALT_INT))
    # DO_CHANGE_SPEED carries no position: ArduCopter answers frame MISSION (2) with GLOBAL (0).
    speed = MissionItem(seq=1, frame=2, command=178, param1=1.0, param2=2.0, param3=-1.0)
    assert stored_alike(speed, dataclasses.replace(speed, frame=0))
    assert not stored_alike(speed, dataclasses.replace(speed, frame=0, param2=3.0))
    # NAV_WAYPOINT in GLOBAL_RELATIVE_ALT_INT (6), yaw NaN: read back in frame 3, yaw 0.
    wp = MissionItem(seq=2, frame=6, command=16, param4=math.nan, x=473977420, y=85455940, z=5.0)
    assert stored_alike(wp, dataclasses.replace(wp, frame=3, param4=0.0))
    assert not stored_alike(wp, dataclasses.replace(wp, frame=0, param4=0.0))  # AMSL: not alike
    assert not stored_alike(wp, dataclasses.replace(wp, param4=90.0))
