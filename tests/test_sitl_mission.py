"""Mission protocol server, driven in-process over real MAVLink 2 bytes (tests/tools/wire.py)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink import mission_items
from geoavoid_mav.mavlink.mission_items import MissionItem
from sitl.autopilot import mission_server
from sitl.autopilot.mission_server import MissionServer, UploadEnd
from tests.tools.wire import Bus, Ground

HOME = (473977420, 85455940, 488.0)  # lat_e7, lon_e7, alt AMSL m (the paper worlds' home)


def wp_item(seq: int, lat_e7: int, lon_e7: int, alt_m: float, radius_m: float = 0.0) -> MissionItem:
    return MissionItem(
        seq=seq,
        frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        command=mavlink.MAV_CMD_NAV_WAYPOINT,
        current=0,
        autocontinue=1,
        param1=0.0,
        param2=0.0,
        param3=radius_m,
        param4=math.nan,  # "keep yaw": NaN must survive verbatim
        x=lat_e7,
        y=lon_e7,
        z=alt_m,
    )


def speed_item(seq: int, speed_mps: float) -> MissionItem:
    return MissionItem(
        seq=seq,
        frame=mavlink.MAV_FRAME_MISSION,
        command=mavlink.MAV_CMD_DO_CHANGE_SPEED,
        current=0,
        autocontinue=1,
        param1=1.0,
        param2=speed_mps,
        param3=-1.0,
        param4=0.0,
        x=0,
        y=0,
        z=0.0,
    )


PLAN_A = (
    speed_item(0, 2.0),
    wp_item(1, 473977420, 85455940, 5.0),
    wp_item(2, 473978773, 85457672, 5.0, radius_m=1.5),
    wp_item(3, 473979774, 85458300, 5.0),
)
PLAN_B = (
    wp_item(0, 473977000, 85455000, 7.5),
    wp_item(1, 473977100, 85455100, 7.5),
    wp_item(2, 473977200, 85455200, 7.5),
)


def same_fields(a: MissionItem, b: MissionItem, *, ignore_current: bool = False) -> bool:
    """Field-by-field equality where NaN equals NaN (stored verbatim, so bit-for-bit floats)."""
    for name in MissionItem.__dataclass_fields__:
        if ignore_current and name == "current":
            continue
        va, vb = getattr(a, name), getattr(b, name)
        if isinstance(va, float) and math.isnan(va):
            if not (isinstance(vb, float) and math.isnan(vb)):
                return False
        elif va != vb:
            return False
    return True


def upload(tool: Ground, plan: tuple[MissionItem, ...], now_s: float = 0.0) -> list[str]:
    """Upload ``plan`` answering each request as a ground tool would; return the exchange."""
    log: list[str] = []
    tool.send(mavlink.MAVLink_mission_count_message(1, 1, len(plan), 0), now_s)
    for _ in range(len(plan) + 2):
        requests = tool.take("MISSION_REQUEST_INT")
        acks = tool.take("MISSION_ACK")
        if acks:
            log.append(f"ack {acks[0].type}")
            break
        assert len(requests) == 1, tool.types()
        req = requests[0]
        assert (req.target_system, req.target_component) == tool.ids
        assert req.mission_type == mavlink.MAV_MISSION_TYPE_MISSION
        log.append(f"req {req.seq}")
        tool.send(plan[req.seq].to_int_message((1, 1)), now_s)
    return log


def download(
    tool: Ground, now_s: float = 0.0, legacy: bool = False
) -> list[mavlink.MAVLink_message]:
    tool.send(mavlink.MAVLink_mission_request_list_message(1, 1, 0), now_s)
    (count,) = tool.take("MISSION_COUNT")
    assert (count.target_system, count.target_component) == tool.ids
    received = []
    request = (
        mavlink.MAVLink_mission_request_message
        if legacy
        else mavlink.MAVLink_mission_request_int_message
    )
    item_type = "MISSION_ITEM" if legacy else "MISSION_ITEM_INT"
    for seq in range(count.count):
        tool.send(request(1, 1, seq, 0), now_s)
        (item,) = tool.take(item_type)
        assert item.seq == seq
        received.append(item)
    tool.send(mavlink.MAVLink_mission_ack_message(1, 1, mavlink.MAV_MISSION_ACCEPTED, 0), now_s)
    return received


@pytest.fixture
def px4() -> tuple[MissionServer, Bus, list[tuple]]:
    changes: list[tuple] = []
    server = MissionServer(home_item=False, on_mission_changed=changes.append)
    return server, Bus(server), changes


def test_upload_then_download_returns_identical_items(px4) -> None:
    server, bus, changes = px4
    gcs = bus.ground(255, 190)
    log = upload(gcs, PLAN_A)
    assert log == ["req 0", "req 1", "req 2", "req 3", f"ack {mavlink.MAV_MISSION_ACCEPTED}"]
    assert len(changes) == 1
    assert len(changes[0]) == 4
    assert all(same_fields(a, b) for a, b in zip(server.records, PLAN_A, strict=True))
    assert [m.x for m in server.items] == [0, 473977420, 473978773, 473979774]

    got = download(gcs)
    assert len(got) == 4
    for msg, sent in zip(got, PLAN_A, strict=True):
        assert same_fields(MissionItem.from_message(msg), sent, ignore_current=True)
    # Only the current item (0 after an upload) carries current = 1 on download.
    assert [m.current for m in got] == [1, 0, 0, 0]
    assert got[2].param3 == 1.5
    assert math.isnan(got[1].param4)


def test_upload_with_legacy_mission_item_scales_to_int(px4) -> None:
    server, bus, _ = px4
    gcs = bus.ground(255, 190)
    gcs.send(mavlink.MAVLink_mission_count_message(1, 1, 1, 0), 0.0)
    gcs.take("MISSION_REQUEST_INT")
    legacy = mavlink.MAVLink_mission_item_message(
        1, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_WAYPOINT,
        0, 1, 0.0, 0.0, 0.0, 0.0, 47.397742, 8.545594, 5.0,
    )  # fmt: skip
    gcs.send(legacy, 0.0)
    (ack,) = gcs.take("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    (item,) = server.records
    # MISSION_ITEM carries float32 degrees: about 4e-6 deg resolution at 47 deg = 40 units.
    assert abs(item.x - 473977420) <= 40
    assert abs(item.y - 85455940) <= 10
    (back,) = download(gcs, legacy=True)
    assert back.get_type() == "MISSION_ITEM"
    assert back.x == pytest.approx(47.397742, abs=1e-5)
    assert back.y == pytest.approx(8.545594, abs=1e-5)


def test_the_sitl_stores_the_shared_mission_item_record() -> None:
    # One decoding of MISSION_ITEM / MISSION_ITEM_INT for the SITL and the client.
    assert mission_server.MissionItem is mission_items.MissionItem
    assert "_xy_scale" not in vars(mission_server)


@pytest.mark.parametrize(
    ("x", "y", "result"),
    [
        (math.nan, 8.5, mavlink.MAV_MISSION_INVALID_PARAM5_X),
        (47.3, math.inf, mavlink.MAV_MISSION_INVALID_PARAM6_Y),
        (300.0, 8.5, mavlink.MAV_MISSION_INVALID_PARAM5_X),  # 3e9 does not fit int32
    ],
)
def test_legacy_item_with_bad_x_or_y_is_refused_naming_it(px4, x, y, result) -> None:
    server, bus, _ = px4
    upload(bus.ground(255, 190), PLAN_B)
    gcs = bus.ground(255, 190)
    gcs.send(mavlink.MAVLink_mission_count_message(1, 1, 1, 0), 1.0)
    gcs.take("MISSION_REQUEST_INT")
    bad = mavlink.MAVLink_mission_item_message(
        1, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_WAYPOINT,
        0, 1, 0.0, 0.0, 0.0, 0.0, x, y, 5.0,
    )  # fmt: skip
    gcs.send(bad, 1.0)
    (ack,) = gcs.take("MISSION_ACK")
    assert ack.type == result
    assert server.last_upload_end is UploadEnd.REFUSED_ITEM
    assert len(server.records) == len(PLAN_B)  # the old mission is kept


def test_legacy_item_without_a_position_keeps_params_5_6_plain(px4) -> None:
    # DO_CHANGE_SPEED in a global frame: x/y are plain params (ArduPilot), not degrees.
    server, bus, _ = px4
    gcs = bus.ground(255, 190)
    gcs.send(mavlink.MAVLink_mission_count_message(1, 1, 1, 0), 0.0)
    gcs.take("MISSION_REQUEST_INT")
    gcs.send(mavlink.MAVLink_mission_item_message(
        1, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_DO_CHANGE_SPEED,
        0, 1, 1.0, 2.5, -1.0, 0.0, 3.0, 4.0, 0.0,
    ), 0.0)  # fmt: skip
    (ack,) = gcs.take("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    (item,) = server.records
    assert (item.x, item.y, item.param2) == (3, 4, 2.5)
    (back,) = download(gcs, legacy=True)
    assert (back.x, back.y) == (3.0, 4.0)


def test_stalled_upload_is_retried_then_abandoned_and_old_mission_kept(px4) -> None:
    server, bus, changes = px4
    gcs = bus.ground(255, 190)
    upload(gcs, PLAN_A)
    changes.clear()
    gcs.send(mavlink.MAVLink_mission_count_message(1, 1, 3, 0), 10.0)
    for seq in range(2):
        (req,) = gcs.take("MISSION_REQUEST_INT")
        assert req.seq == seq
        gcs.send(PLAN_B[seq].to_int_message((1, 1)), 10.0)
    (req,) = gcs.take("MISSION_REQUEST_INT")
    assert req.seq == 2
    # The uploader goes silent. No re-request before the 1.5 s timeout ...
    bus.run(10.0, 11.48)
    assert gcs.take("MISSION_REQUEST_INT") == []
    # ... then 5 re-requests of seq 2, 1.5 s apart, then the upload is cancelled.
    bus.run(11.5, 20.0)
    retries = gcs.take("MISSION_REQUEST_INT")
    assert [r.seq for r in retries] == [2] * 5
    (ack,) = gcs.take("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    assert not server.upload_in_progress
    assert server.last_upload_end is UploadEnd.TIMED_OUT
    assert changes == []
    assert all(same_fields(a, b) for a, b in zip(server.records, PLAN_A, strict=True))


def test_lost_request_is_recovered_by_retry(px4) -> None:
    server, bus, _ = px4
    gcs = bus.ground(255, 190)
    gcs.send(mavlink.MAVLink_mission_count_message(1, 1, 3, 0), 0.0)
    gcs.take("MISSION_REQUEST_INT")  # lost: the ground tool never sees it
    bus.run(0.0, 1.6)
    (again,) = gcs.take("MISSION_REQUEST_INT")
    assert again.seq == 0
    for seq in range(3):
        gcs.send(PLAN_B[seq].to_int_message((1, 1)), 1.6)
        if seq < 2:
            (req,) = gcs.take("MISSION_REQUEST_INT")
            assert req.seq == seq + 1
    (ack,) = gcs.take("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    assert [r.z for r in server.records] == [7.5, 7.5, 7.5]


def test_out_of_sequence_items_are_dropped_and_expected_one_requested(px4) -> None:
    server, bus, _ = px4
    gcs = bus.ground(255, 190)
    gcs.send(mavlink.MAVLink_mission_count_message(1, 1, 3, 0), 0.0)
    gcs.take("MISSION_REQUEST_INT")
    gcs.send(PLAN_B[0].to_int_message((1, 1)), 0.0)
    assert [r.seq for r in gcs.take("MISSION_REQUEST_INT")] == [1]
    gcs.send(PLAN_B[0].to_int_message((1, 1)), 0.0)  # duplicate: silently dropped
    assert gcs.inbox == []
    gcs.send(PLAN_B[2].to_int_message((1, 1)), 0.0)  # ahead: re-request seq 1 at once
    assert [r.seq for r in gcs.take("MISSION_REQUEST_INT")] == [1]
    assert server.upload_in_progress
    assert server.records == ()


def test_second_uploader_is_denied_without_disturbing_the_first(px4) -> None:
    server, bus, changes = px4
    first = bus.ground(255, 190)
    second = bus.ground(254, 190)
    first.send(mavlink.MAVLink_mission_count_message(1, 1, 3, 0), 0.0)
    (req,) = first.take("MISSION_REQUEST_INT")
    first.send(PLAN_B[0].to_int_message((1, 1)), 0.0)
    (req,) = first.take("MISSION_REQUEST_INT")
    assert req.seq == 1

    second.send(mavlink.MAVLink_mission_count_message(1, 1, 4, 0), 0.1)
    (denied,) = second.take("MISSION_ACK")
    assert denied.type == mavlink.MAV_MISSION_DENIED
    assert (denied.target_system, denied.target_component) == (254, 190)
    second.send(PLAN_A[1].to_int_message((1, 1)), 0.1)  # an item from the wrong peer
    assert [a.type for a in second.take("MISSION_ACK")] == [mavlink.MAV_MISSION_DENIED]
    second.send(mavlink.MAVLink_mission_clear_all_message(1, 1, 0), 0.1)
    assert [a.type for a in second.take("MISSION_ACK")] == [mavlink.MAV_MISSION_DENIED]
    assert first.inbox == []

    for seq in (1, 2):
        first.send(PLAN_B[seq].to_int_message((1, 1)), 0.2)
    (ack,) = first.take("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    assert len(changes) == 1
    assert all(same_fields(a, b) for a, b in zip(server.records, PLAN_B, strict=True))


def test_lost_final_ack_is_repeated_without_recommitting(px4) -> None:
    server, bus, changes = px4
    gcs = bus.ground(255, 190)
    upload(gcs, PLAN_B)
    gcs.send(PLAN_B[2].to_int_message((1, 1)), 1.0)  # the tool did not get the ACK
    (ack,) = gcs.take("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    assert len(changes) == 1
    assert len(server.records) == 3


def test_clear_all_and_count_zero_clear(px4) -> None:
    server, bus, changes = px4
    gcs = bus.ground(255, 190)
    upload(gcs, PLAN_A)
    gcs.send(mavlink.MAVLink_mission_clear_all_message(1, 1, 0), 1.0)
    (ack,) = gcs.take("MISSION_ACK")
    assert (ack.type, ack.mission_type) == (mavlink.MAV_MISSION_ACCEPTED, 0)
    assert server.records == ()
    assert server.items == ()
    assert changes[-1] == ()
    gcs.send(mavlink.MAVLink_mission_request_list_message(1, 1, 0), 1.0)
    assert [c.count for c in gcs.take("MISSION_COUNT")] == [0]

    upload(gcs, PLAN_B)
    gcs.send(mavlink.MAVLink_mission_count_message(1, 1, 0, 0), 2.0)
    assert [a.type for a in gcs.take("MISSION_ACK")] == [mavlink.MAV_MISSION_ACCEPTED]
    assert server.records == ()


def test_too_many_items_and_bad_frame_are_refused_and_old_mission_kept() -> None:
    server = MissionServer(home_item=False, max_items=3)
    bus = Bus(server)
    gcs = bus.ground(255, 190)
    upload(gcs, PLAN_B)
    gcs.send(mavlink.MAVLink_mission_count_message(1, 1, 4, 0), 1.0)
    assert [a.type for a in gcs.take("MISSION_ACK")] == [mavlink.MAV_MISSION_NO_SPACE]
    assert gcs.take("MISSION_REQUEST_INT") == []

    gcs.send(mavlink.MAVLink_mission_count_message(1, 1, 2, 0), 2.0)
    gcs.take("MISSION_REQUEST_INT")
    bad = wp_item(0, 1, 2, 3.0).to_int_message((1, 1))
    bad.frame = 13  # MAV_FRAME_RESERVED_13
    gcs.send(bad, 2.0)
    assert [a.type for a in gcs.take("MISSION_ACK")] == [mavlink.MAV_MISSION_UNSUPPORTED_FRAME]
    assert not server.upload_in_progress
    assert [r.x for r in server.records] == [473977000, 473977100, 473977200]


def test_fence_and_rally_are_honest_empty_lists(px4) -> None:
    server, bus, _ = px4
    gcs = bus.ground(255, 190)
    upload(gcs, PLAN_B)
    for mission_type in (mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
        gcs.send(mavlink.MAVLink_mission_request_list_message(1, 1, mission_type), 1.0)
        (count,) = gcs.take("MISSION_COUNT")
        assert (count.count, count.mission_type) == (0, mission_type)
        gcs.send(mavlink.MAVLink_mission_count_message(1, 1, 2, mission_type), 1.0)
        (ack,) = gcs.take("MISSION_ACK")
        assert (ack.type, ack.mission_type) == (mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
        assert gcs.take("MISSION_REQUEST_INT") == []
    assert len(server.records) == 3


def test_download_beyond_the_list_is_an_invalid_sequence(px4) -> None:
    _, bus, _ = px4
    gcs = bus.ground(255, 190)
    upload(gcs, PLAN_B)
    gcs.send(mavlink.MAVLink_mission_request_int_message(1, 1, 3, 0), 1.0)
    (ack,) = gcs.take("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_INVALID_SEQUENCE


def test_download_reads_its_snapshot_while_another_upload_completes(px4) -> None:
    _, bus, _ = px4
    reader = bus.ground(255, 190)
    writer = bus.ground(254, 190)
    upload(writer, PLAN_A)
    reader.send(mavlink.MAVLink_mission_request_list_message(1, 1, 0), 1.0)
    assert [c.count for c in reader.take("MISSION_COUNT")] == [4]
    upload(writer, PLAN_B, now_s=1.1)
    reader.send(mavlink.MAVLink_mission_request_int_message(1, 1, 3, 0), 1.2)
    (item,) = reader.take("MISSION_ITEM_INT")
    assert item.x == PLAN_A[3].x


def test_mission_current_at_1_hz_set_current_and_item_reached(px4) -> None:
    server, bus, _ = px4
    gcs = bus.ground(255, 190)
    upload(gcs, PLAN_A)
    bus.run(0.0, 2.9)
    currents = gcs.take("MISSION_CURRENT")
    assert len(currents) == 3  # t = 0, 1, 2 s
    assert [(c.seq, c.total, c.mission_state) for c in currents] == [
        (0, 4, mavlink.MISSION_STATE_NOT_STARTED)
    ] * 3

    gcs.send(mavlink.MAVLink_mission_set_current_message(1, 1, 2), 3.0)
    bus.tick(3.0)
    (current,) = gcs.take("MISSION_CURRENT")
    assert current.seq == 2
    gcs.send(mavlink.MAVLink_mission_set_current_message(1, 1, 9), 3.1)
    bus.tick(3.1)
    (warning,) = gcs.take("STATUSTEXT")
    assert "9" in warning.text
    assert server.current_seq == 2

    server.set_active(True)
    server.item_reached(2)
    bus.tick(3.2)
    assert [m.seq for m in gcs.take("MISSION_ITEM_REACHED")] == [2]
    (current,) = gcs.take("MISSION_CURRENT")
    assert (current.seq, current.mission_state) == (3, mavlink.MISSION_STATE_ACTIVE)
    server.item_reached(3)
    bus.tick(3.3)
    assert [m.seq for m in gcs.take("MISSION_ITEM_REACHED")] == [3]
    (current,) = gcs.take("MISSION_CURRENT")
    assert current.mission_state == mavlink.MISSION_STATE_COMPLETE


def test_ardupilot_keeps_seq_0_as_home() -> None:
    changes: list[tuple] = []
    server = MissionServer(home_item=True, on_mission_changed=changes.append)
    server.set_home(*HOME)
    assert [[m.x for m in c] for c in changes] == [[HOME[0]]]
    bus = Bus(server)
    gcs = bus.ground(255, 190)
    (home,) = download(gcs)  # an empty ArduPilot mission is the home item alone
    assert (home.x, home.y, home.z) == (HOME[0], HOME[1], HOME[2])
    assert home.frame == mavlink.MAV_FRAME_GLOBAL

    plan = (wp_item(0, 0, 0, 0.0), *PLAN_B[1:])  # uploaded seq 0 is a placeholder home
    upload(gcs, plan)
    got = download(gcs)
    assert (got[0].x, got[0].y, got[0].z) == (HOME[0], HOME[1], HOME[2])
    for msg, sent in zip(got[1:], plan[1:], strict=True):
        # as ArduCopter stores it: 6 reads back as 3, z in whole centimetres
        assert mission_items.stored_alike(sent, MissionItem.from_message(msg))
    assert server.items[0].x == HOME[0]
    assert server.set_current(0) is False  # home is not a flyable item
    assert server.set_current(1) is True
    bus.tick(0.0)
    (current,) = gcs.take("MISSION_CURRENT")
    assert (current.seq, current.total) == (1, 2)  # the home item is not counted

    gcs.send(mavlink.MAVLink_mission_clear_all_message(1, 1, 0), 1.0)
    gcs.take("MISSION_ACK")
    assert [m.x for m in server.items] == [HOME[0]]


def test_ack_error_from_uploader_cancels_upload(px4) -> None:
    server, bus, _ = px4
    gcs = bus.ground(255, 190)
    upload(gcs, PLAN_A)
    gcs.send(mavlink.MAVLink_mission_count_message(1, 1, 3, 0), 1.0)
    gcs.take("MISSION_REQUEST_INT")
    gcs.send(
        mavlink.MAVLink_mission_ack_message(1, 1, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0), 1.1
    )
    assert not server.upload_in_progress
    assert server.last_upload_end is UploadEnd.CANCELLED_BY_PEER
    bus.run(1.1, 12.0)
    assert gcs.take("MISSION_REQUEST_INT") == []
    assert len(server.records) == 4


def test_partial_lists_are_refused_as_unsupported(px4) -> None:
    server, bus, _ = px4
    gcs = bus.ground(255, 190)
    upload(gcs, PLAN_B)
    for msg in (
        mavlink.MAVLink_mission_write_partial_list_message(1, 1, 1, 2, 0),
        mavlink.MAVLink_mission_request_partial_list_message(1, 1, 0, 1, 0),
    ):
        assert gcs.send(msg, 1.0)
        (ack,) = gcs.take("MISSION_ACK")
        assert ack.type == mavlink.MAV_MISSION_UNSUPPORTED
        assert gcs.take("MISSION_REQUEST_INT") == []
    assert not server.upload_in_progress
    assert len(server.records) == 3


def test_messages_of_other_protocols_are_not_consumed(px4) -> None:
    _, bus, _ = px4
    gcs = bus.ground(255, 190)
    assert not gcs.send(mavlink.MAVLink_param_request_list_message(1, 1), 0.0)
    assert gcs.send(mavlink.MAVLink_mission_request_list_message(1, 1, 0), 0.0)
