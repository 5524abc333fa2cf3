"""MAVFTP NAK server: ground tools asking for files (parameters, metadata) get a prompt NAK."""

from __future__ import annotations

import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.ftp import FtpError, FtpOpcode, FtpServer
from tests.tools.wire import Bus

HEADER = struct.Struct("<HBBBBBBI")


def request(seq: int, session: int, opcode: int, path: bytes = b"", offset: int = 0) -> list[int]:
    header = HEADER.pack(seq, session, opcode, len(path), 0, 0, 0, offset)
    return list((header + path).ljust(251, b"\x00"))


def parse(payload: list[int]) -> tuple[int, int, int, int, int, int]:
    seq, session, opcode, size, req_opcode, _burst, _pad, _offset = HEADER.unpack(
        bytes(payload[:12])
    )
    return seq, session, opcode, size, req_opcode, payload[12]


@pytest.mark.parametrize(
    ("opcode", "error"),
    [
        (FtpOpcode.OPEN_FILE_RO, FtpError.FILE_NOT_FOUND),  # MAVProxy: @PARAM/param.pck
        (FtpOpcode.LIST_DIRECTORY, FtpError.FILE_NOT_FOUND),  # QGC: component metadata
        (FtpOpcode.CALC_FILE_CRC32, FtpError.FILE_NOT_FOUND),
        (FtpOpcode.READ_FILE, FtpError.FAIL),
        (FtpOpcode.TERMINATE_SESSION, FtpError.FAIL),
        (FtpOpcode.RESET_SESSIONS, FtpError.FAIL),
        (FtpOpcode.CREATE_FILE, FtpError.FAIL),
        (77, FtpError.UNKNOWN_COMMAND),
    ],
)
def test_every_request_gets_a_nak_to_its_sender(opcode: int, error: FtpError) -> None:
    server = FtpServer()
    bus = Bus(server)
    gcs = bus.ground(255, 190)
    msg = mavlink.MAVLink_file_transfer_protocol_message(
        0, 1, 1, request(41, 3, opcode, b"@PARAM/param.pck", offset=512)
    )
    assert gcs.send(msg, 0.0)
    (nak,) = gcs.take("FILE_TRANSFER_PROTOCOL")
    assert (nak.target_network, nak.target_system, nak.target_component) == (0, 255, 190)
    # seq = request + 1, session echoed, opcode NAK, one data byte, req_opcode = request's.
    assert parse(nak.payload) == (42, 3, FtpOpcode.NAK, 1, opcode, error)
    assert server.naks_sent == 1


def test_sequence_wraps_and_repeated_request_gets_the_same_answer() -> None:
    bus = Bus(FtpServer())
    gcs = bus.ground(255, 190)
    for _ in range(2):  # the spec: a resent request (same seq) is answered again
        gcs.send(mavlink.MAVLink_file_transfer_protocol_message(
            0, 1, 1, request(0xFFFF, 0, FtpOpcode.OPEN_FILE_RO, b"x")), 0.0)  # fmt: skip
    naks = gcs.take("FILE_TRANSFER_PROTOCOL")
    assert [parse(n.payload)[0] for n in naks] == [0, 0]


def test_responses_and_other_networks_are_not_answered() -> None:
    server = FtpServer()
    bus = Bus(server)
    gcs = bus.ground(255, 190)
    for opcode in (FtpOpcode.ACK, FtpOpcode.NAK):
        msg = mavlink.MAVLink_file_transfer_protocol_message(0, 1, 1, request(5, 0, opcode))
        assert gcs.send(msg, 0.0)
    other_net = mavlink.MAVLink_file_transfer_protocol_message(
        7, 1, 1, request(5, 0, FtpOpcode.OPEN_FILE_RO)
    )
    assert gcs.send(other_net, 0.0)
    assert gcs.inbox == []
    assert server.naks_sent == 0
    assert not gcs.send(mavlink.MAVLink_param_request_list_message(1, 1), 0.0)
