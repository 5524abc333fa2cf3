"""Parameter protocol and MAVFTP NAK through the real ``geoavoid sitl`` subprocess over UDP."""

from __future__ import annotations

import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tests.tools.sitl import running_sitl

TIMEOUT_S = 10.0
PERSONALITY = {
    # autopilot: (a REAL32 param, a value in range, one out of range, an integer param)
    "ardupilot": ("GUID_TIMEOUT", 4.0, 50.0, "SYSID_THISMAV"),
    "px4": ("COM_OF_LOSS_T", 2.5, 500.0, "MAV_SYS_ID"),
}


def bits_of(value: float) -> int:
    return struct.unpack("<I", struct.pack("<f", value))[0]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_params_and_ftp_nak_over_udp(autopilot: str) -> None:
    real_name, good, bad, int_name = PERSONALITY[autopilot]
    with running_sitl(autopilot, grounds=((255, 190), (254, 190))) as (_proc, (gcs, other)):
        # MAVFTP first, as MAVProxy does for @PARAM/param.pck: a NAK comes straight back.
        path = b"@PARAM/param.pck"
        header = struct.pack("<HBBBBBBI", 9, 2, 4, len(path), 0, 0, 0, 0)
        gcs.send(mavlink.MAVLink_file_transfer_protocol_message(
            0, 1, 1, list((header + path).ljust(251, b"\0"))))  # fmt: skip
        nak = gcs.wait("FILE_TRANSFER_PROTOCOL", TIMEOUT_S)
        seq, session, opcode, size, req_opcode = struct.unpack("<HBBBB", bytes(nak.payload[:6]))
        assert (seq, session, opcode, size, req_opcode, nak.payload[12]) == (10, 2, 129, 1, 4, 10)
        assert (nak.target_system, nak.target_component) == (255, 190)

        gcs.send(mavlink.MAVLink_param_request_list_message(1, 1))
        values = gcs.collect("PARAM_VALUE", 1.5)
        count = values[0].param_count
        assert count >= 2
        assert sorted(v.param_index for v in values) == list(range(count))
        by_name = {v.param_id: v for v in values}
        assert real_name in by_name
        assert int_name in by_name
        assert by_name[int_name].param_type in (mavlink.MAV_PARAM_TYPE_INT16,
                                                mavlink.MAV_PARAM_TYPE_INT32)  # fmt: skip
        # System id 1, encoded as the personality does: PX4 bytewise, ArduPilot as a float.
        int_value = by_name[int_name].param_value
        if autopilot == "px4":
            assert bits_of(int_value) == 1
        else:
            assert int_value == 1.0

        index = by_name[real_name].param_index
        gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"", index))
        assert gcs.wait("PARAM_VALUE", TIMEOUT_S).param_id == real_name

        # A change reaches every endpoint, not only the one that asked.
        gcs.send(mavlink.MAVLink_param_set_message(1, 1, real_name.encode(), good,
                                                   mavlink.MAV_PARAM_TYPE_REAL32))  # fmt: skip
        for tool in (gcs, other):
            value = tool.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == real_name,
                              TIMEOUT_S)  # fmt: skip
            assert value.param_value == good
        # Out of range: refused, answered with the value kept.
        gcs.send(mavlink.MAVLink_param_set_message(1, 1, real_name.encode(), bad,
                                                   mavlink.MAV_PARAM_TYPE_REAL32))  # fmt: skip
        value = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == real_name,
                         TIMEOUT_S)  # fmt: skip
        assert value.param_value == good
        if autopilot == "px4":
            # 1.0 as a float is the int32 1065353216 bytewise: outside 1..255, refused.
            gcs.send(mavlink.MAVLink_param_set_message(1, 1, int_name.encode(), 1.0,
                                                       mavlink.MAV_PARAM_TYPE_INT32))  # fmt: skip
            value = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == int_name,
                             TIMEOUT_S)  # fmt: skip
            assert bits_of(value.param_value) == 1
