"""Parameter protocol server, driven in-process over real MAVLink 2 bytes (tests/tools/wire.py)."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.param_server import ParamServer, decode_value, encode_value
from tests.tools.wire import Bus

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32
UINT8 = mavlink.MAV_PARAM_TYPE_UINT8


def make_server(*, bytewise: bool, changes: list | None = None, **kwargs) -> ParamServer:
    server = ParamServer(bytewise_encoding=bytewise, **kwargs)
    on_change = changes.append if changes is not None else None
    server.register("GUID_TIMEOUT", 3.0, param_type=REAL32, min_value=0.1, max_value=10.0,
                    on_change=lambda n, v: on_change((n, v)) if on_change else None)
    server.register("COM_OF_LOSS_T", 1.0, param_type=REAL32, min_value=0.0, max_value=60.0)
    server.register("MIS_TAKEOFF_ALT", 2.5, param_type=REAL32, min_value=0.0, max_value=100.0)
    server.register("SYSID_THISMAV", 1, param_type=INT32, min_value=1, max_value=255)
    server.register("BIG_INT", 7, param_type=INT32,
                    on_change=lambda n, v: on_change((n, v)) if on_change else None)
    server.register("SMALL_U8", 200, param_type=UINT8)
    return server  # fmt: skip


def bits_of(value: float) -> int:
    return struct.unpack("<I", struct.pack("<f", value))[0]


def float_with_bits(bits: int) -> float:
    return struct.unpack("<f", struct.pack("<I", bits & 0xFFFFFFFF))[0]


@pytest.mark.parametrize("bytewise", [True, False])
def test_request_list_sends_every_param_once_with_count_and_index(bytewise: bool) -> None:
    server = make_server(bytewise=bytewise)
    bus = Bus(server)
    gcs = bus.ground(255, 190)
    assert gcs.send(mavlink.MAVLink_param_request_list_message(1, 0), 0.0)
    bus.run(0.0, 1.0)
    values = gcs.take("PARAM_VALUE")
    assert [v.param_id for v in values] == [
        "GUID_TIMEOUT", "COM_OF_LOSS_T", "MIS_TAKEOFF_ALT", "SYSID_THISMAV", "BIG_INT", "SMALL_U8",
    ]  # fmt: skip
    assert [v.param_index for v in values] == [0, 1, 2, 3, 4, 5]
    assert {v.param_count for v in values} == {6}
    assert [v.param_type for v in values] == [REAL32, REAL32, REAL32, INT32, INT32, UINT8]
    assert values[2].param_value == 2.5
    assert not server.list_in_progress


def test_request_list_is_paced_on_the_simulation_clock() -> None:
    server = ParamServer(bytewise_encoding=False, list_rate_hz=100.0, list_burst=3)
    for i in range(50):
        server.register(f"P{i:02d}", float(i), param_type=REAL32)
    bus = Bus(server)
    gcs = bus.ground(255, 190)
    gcs.send(mavlink.MAVLink_param_request_list_message(1, 1), 0.0)
    per_tick = []
    for step in range(100):  # 10 ms ticks: 1 s of simulated time
        bus.tick(step * 0.01)
        per_tick.append(len(gcs.take("PARAM_VALUE")))
    assert max(per_tick) <= 3
    # 100 params/s: by t = 0.1 s (11 ticks) the 3-token burst plus 10 more at most.
    assert sum(per_tick[:11]) <= 13
    assert sum(per_tick) == 50
    last_tick_with_a_param = max(i for i, n in enumerate(per_tick) if n)
    assert 44 <= last_tick_with_a_param <= 50  # (50 - 3) / 100 Hz = 0.47 s


def test_two_ground_tools_listing_at_once_both_get_everything() -> None:
    server = make_server(bytewise=False)
    bus = Bus(server)
    a, b = bus.ground(255, 190), bus.ground(254, 190)
    a.send(mavlink.MAVLink_param_request_list_message(1, 1), 0.0)
    b.send(mavlink.MAVLink_param_request_list_message(1, 1), 0.0)
    bus.run(0.0, 0.5)
    assert sorted(v.param_index for v in a.take("PARAM_VALUE")) == list(range(6))
    assert sorted(v.param_index for v in b.take("PARAM_VALUE")) == list(range(6))


def test_read_by_name_and_by_index() -> None:
    server = make_server(bytewise=False)
    bus = Bus(server)
    gcs = bus.ground(255, 190)
    gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1), 0.0)
    (by_name,) = gcs.take("PARAM_VALUE")
    assert (by_name.param_id, by_name.param_value, by_name.param_index) == (
        "MIS_TAKEOFF_ALT", 2.5, 2,
    )  # fmt: skip
    # An index other than -1 reads by index; the name is ignored.
    gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", 3), 0.0)
    (by_index,) = gcs.take("PARAM_VALUE")
    assert (by_index.param_id, by_index.param_value, by_index.param_count) == (
        "SYSID_THISMAV", 1.0, 6,
    )  # fmt: skip
    for request in (
        mavlink.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1),
        mavlink.MAVLink_param_request_read_message(1, 1, b"", 6),
    ):
        gcs.send(request, 0.0)
        assert gcs.take("PARAM_VALUE") == []
        (warning,) = gcs.take("STATUSTEXT")
        assert "NO_SUCH_PARAM" in warning.text or "6" in warning.text


def test_set_is_stored_reported_to_every_endpoint_and_calls_on_change() -> None:
    changes: list = []
    server = make_server(bytewise=False, changes=changes)
    bus = Bus(server)
    gcs, other = bus.ground(255, 190), bus.ground(1, 191)
    gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"GUID_TIMEOUT", 4.5, REAL32), 1.0)
    assert server.get("GUID_TIMEOUT") == 4.5
    assert changes == [("GUID_TIMEOUT", 4.5)]
    bus.tick(1.02)
    for tool in (gcs, other):
        (value,) = tool.take("PARAM_VALUE")
        assert (value.param_id, value.param_value, value.param_index) == ("GUID_TIMEOUT", 4.5, 0)
    # The same value again: answered, but nothing changed, so no callback.
    gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"GUID_TIMEOUT", 4.5, REAL32), 1.1)
    bus.tick(1.12)
    assert len(gcs.take("PARAM_VALUE")) == 1
    assert changes == [("GUID_TIMEOUT", 4.5)]
    # float32 on the wire: the stored value is what the wire carried.
    gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"GUID_TIMEOUT", 0.3, REAL32), 1.2)
    assert server.get("GUID_TIMEOUT") == struct.unpack("<f", struct.pack("<f", 0.3))[0]


@pytest.mark.parametrize(
    ("name", "wire_value", "kept"),
    [
        ("GUID_TIMEOUT", 11.0, 3.0),  # above max
        ("GUID_TIMEOUT", 0.05, 3.0),  # below min
        ("GUID_TIMEOUT", math.nan, 3.0),
        ("GUID_TIMEOUT", math.inf, 3.0),
        ("SYSID_THISMAV", 256.0, 1),  # above max
        ("SYSID_THISMAV", 2.5, 1),  # not an integer (C-cast encoding)
        ("SMALL_U8", 300.0, 200),  # outside uint8
    ],
)
def test_refused_set_keeps_old_value_and_answers_with_it(name, wire_value, kept) -> None:
    changes: list = []
    server = make_server(bytewise=False, changes=changes)
    bus = Bus(server)
    gcs = bus.ground(255, 190)
    param_type = next(p.param_type for p in server.parameters if p.name == name)
    gcs.send(mavlink.MAVLink_param_set_message(1, 1, name.encode(), wire_value, param_type), 0.0)
    assert server.get(name) == kept
    (warning,) = gcs.take("STATUSTEXT")
    assert name in warning.text
    bus.tick(0.02)
    (value,) = gcs.take("PARAM_VALUE")
    assert (value.param_id, value.param_value) == (name, float(kept))
    assert changes == []


def test_unknown_name_changes_nothing_and_gets_no_param_value() -> None:
    server = make_server(bytewise=True)
    bus = Bus(server)
    gcs = bus.ground(255, 190)
    before = [p.value for p in server.parameters]
    gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"NOT_A_PARAM", 1.0, REAL32), 0.0)
    bus.tick(0.02)
    assert gcs.take("PARAM_VALUE") == []
    (warning,) = gcs.take("STATUSTEXT")
    assert "NOT_A_PARAM" in warning.text
    assert [p.value for p in server.parameters] == before


def test_int32_bytewise_px4_versus_c_cast_ardupilot() -> None:
    """16777217 = 2**24 + 1 has no float32: bytewise carries it, a C cast cannot."""
    big = 2**24 + 1
    px4 = make_server(bytewise=True)
    ap = make_server(bytewise=False)
    px4_bus, ap_bus = Bus(px4), Bus(ap)
    px4_gcs, ap_gcs = px4_bus.ground(255, 190), ap_bus.ground(255, 190)

    # PX4: the ground tool puts the int32's bytes into the float (a denormal, not 16777217.0).
    px4_gcs.send(
        mavlink.MAVLink_param_set_message(1, 1, b"BIG_INT", float_with_bits(big), INT32), 0.0
    )
    assert px4.get("BIG_INT") == big
    px4_bus.tick(0.02)
    (value,) = px4_gcs.take("PARAM_VALUE")
    assert bits_of(value.param_value) == big
    assert value.param_value < 1e-30

    # ArduPilot: the float is the number; 16777217 arrives as float32 16777216.
    ap_gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"BIG_INT", float(big), INT32), 0.0)
    assert ap.get("BIG_INT") == 2**24
    ap_bus.tick(0.02)
    (value,) = ap_gcs.take("PARAM_VALUE")
    assert value.param_value == 16777216.0

    # A plain small integer reads back as 1 in both, encoded differently on the wire.
    px4_gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"SYSID_THISMAV", -1), 0.0)
    ap_gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"SYSID_THISMAV", -1), 0.0)
    (px4_value,) = px4_gcs.take("PARAM_VALUE")
    (ap_value,) = ap_gcs.take("PARAM_VALUE")
    assert bits_of(px4_value.param_value) == 1
    assert ap_value.param_value == 1.0
    # Negative int32 bytewise: -1 is the all-ones pattern (a quiet NaN, which survives).
    px4_gcs.send(
        mavlink.MAVLink_param_set_message(1, 1, b"BIG_INT", float_with_bits(-1), INT32), 0.1
    )
    assert px4.get("BIG_INT") == -1
    assert px4.capability_flag == mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert ap.capability_flag == mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST


def test_bytewise_refuses_values_a_float_field_cannot_carry() -> None:
    # 0x7F800001 is a signalling NaN: pymavlink's float quiets it, so it cannot be stored.
    server = make_server(bytewise=True)
    with pytest.raises(ValueError, match="bytewise"):
        server.set("BIG_INT", 0x7F800001)
    assert server.get("BIG_INT") == 7


def test_encode_decode_round_trip_per_type() -> None:
    for param_type, value in [
        (mavlink.MAV_PARAM_TYPE_UINT8, 255), (mavlink.MAV_PARAM_TYPE_INT8, -128),
        (mavlink.MAV_PARAM_TYPE_UINT16, 65535), (mavlink.MAV_PARAM_TYPE_INT16, -32768),
        (mavlink.MAV_PARAM_TYPE_UINT32, 123456789), (INT32, -123456789),
    ]:  # fmt: skip
        wire = encode_value(value, param_type, bytewise=True)
        assert decode_value(wire, param_type, bytewise=True) == value
        assert struct.pack("<f", wire)[:1] == struct.pack("<q", value)[:1]
        assert encode_value(value, param_type, bytewise=False) == float(value)


def test_core_set_and_register_checks() -> None:
    changes: list = []
    server = make_server(bytewise=False, changes=changes)
    bus = Bus(server)
    gcs = bus.ground(255, 190)
    server.set("GUID_TIMEOUT", 2.0)
    assert changes == [("GUID_TIMEOUT", 2.0)]
    bus.tick(0.0)
    assert [(v.param_id, v.param_value) for v in gcs.take("PARAM_VALUE")] == [
        ("GUID_TIMEOUT", 2.0)
    ]
    with pytest.raises(ValueError, match="max"):
        server.set("GUID_TIMEOUT", 20.0)
    with pytest.raises(ValueError, match="16"):
        server.register("A_NAME_LONGER_THAN_16", 0.0, param_type=REAL32)
    with pytest.raises(ValueError, match="already"):
        server.register("GUID_TIMEOUT", 0.0, param_type=REAL32)
    with pytest.raises(ValueError, match="default"):
        server.register("NEW_ONE", 5.0, param_type=REAL32, max_value=1.0)
    with pytest.raises(KeyError):
        server.get("NEVER_REGISTERED")
    name16 = "ABCDEFGHIJKLMNOP"
    server.register(name16, 1.0, param_type=REAL32)
    gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, name16.encode(), -1), 0.0)
    (value,) = gcs.take("PARAM_VALUE")
    assert value.param_id == name16
