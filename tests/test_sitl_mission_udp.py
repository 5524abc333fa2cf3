"""Mission protocol through the real ``geoavoid sitl`` subprocess over UDP on 127.0.0.1."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.mission_items import MissionItem, stored_alike
from tests.tools.ground import UdpGround
from tests.tools.sitl import running_sitl

TIMEOUT_S = 10.0


def plan(n: int) -> list[mavlink.MAVLink_mission_item_int_message]:
    items = [
        mavlink.MAVLink_mission_item_int_message(
            1, 1, 0, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED,
            0, 1, 1.0, 2.0, -1.0, 0.0, 0, 0, 0.0, 0,
        )
    ]  # fmt: skip
    for seq in range(1, n):
        items.append(
            mavlink.MAVLink_mission_item_int_message(
                1, 1, seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT,
                0, 1, 0.0, 0.0, 1.5, math.nan, 473977420 + 1000 * seq, 85455940 + 700 * seq,
                5.0, 0,
            )
        )  # fmt: skip
    return items


def answer_requests(tool: UdpGround, items: list, stop_before: int | None = None) -> None:
    """Answer MISSION_REQUEST_INTs with ``items`` until MISSION_ACK (or seq ``stop_before``)."""
    sent = set()
    while True:
        msg = tool.wait(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"),
                        TIMEOUT_S)  # fmt: skip
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == mavlink.MAV_MISSION_ACCEPTED, msg
            assert (msg.target_system, msg.target_component) == tool.ids
            return
        assert (msg.target_system, msg.target_component) == tool.ids
        if stop_before is not None and msg.seq >= stop_before:
            return
        sent.add(msg.seq)
        tool.send(items[msg.seq])


def download(tool: UdpGround) -> list:
    tool.send(mavlink.MAVLink_mission_request_list_message(1, 1, 0))
    count = tool.wait("MISSION_COUNT", TIMEOUT_S).count
    got = []
    for seq in range(count):
        tool.send(mavlink.MAVLink_mission_request_int_message(1, 1, seq, 0))
        got.append(tool.wait(lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s,
                             TIMEOUT_S))  # fmt: skip
    tool.send(mavlink.MAVLink_mission_ack_message(1, 1, mavlink.MAV_MISSION_ACCEPTED, 0))
    return got


def same_item(a, b) -> bool:
    fields = ("seq", "frame", "command", "autocontinue", "param1", "param2", "param3",
              "x", "y", "z", "mission_type")  # fmt: skip
    nan_ok = math.isnan(a.param4) and math.isnan(b.param4)
    return all(getattr(a, f) == getattr(b, f) for f in fields) and (
        nan_ok or a.param4 == b.param4
    )


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_upload_download_and_second_uploader_over_udp(autopilot: str) -> None:
    with running_sitl(autopilot, grounds=((255, 190), (254, 190))) as (_proc, (gcs, other)):
        items = plan(4)
        gcs.send(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0))
        answer_requests(gcs, items, stop_before=2)  # seq 0 and 1 sent; 2 requested
        # A second ground tool trying to upload meanwhile is denied ...
        other.send(mavlink.MAVLink_mission_count_message(1, 1, 2, 0))
        denied = other.wait("MISSION_ACK", TIMEOUT_S)
        assert denied.type == mavlink.MAV_MISSION_DENIED
        assert (denied.target_system, denied.target_component) == (254, 190)
        # ... and the first upload goes on (its pending request is re-sent on timeout).
        gcs.send(items[2])
        answer_requests(gcs, items)

        got = download(other)
        assert len(got) == 4
        first_mission_item = 1 if autopilot == "ardupilot" else 0
        for msg, sent in zip(got[first_mission_item:], items[first_mission_item:], strict=True):
            if autopilot == "ardupilot":  # as ArduCopter stores it (frames, centimetres)
                assert stored_alike(MissionItem.from_message(sent), MissionItem.from_message(msg))
            else:
                assert same_item(msg, sent), (msg, sent)
        # ArduPilot's item 0 is home: the in-process tests hold MissionServer.set_home to that;
        # here it is whatever the core has told the server (not compared).

        current = gcs.wait("MISSION_CURRENT", TIMEOUT_S)
        assert current.total == (3 if autopilot == "ardupilot" else 4)  # home is not counted

        gcs.send(mavlink.MAVLink_mission_clear_all_message(1, 1, 0))
        ack = gcs.wait("MISSION_ACK", TIMEOUT_S)
        assert ack.type == mavlink.MAV_MISSION_ACCEPTED
        after = download(gcs)
        assert len(after) <= first_mission_item  # nothing left but ArduPilot's home item


