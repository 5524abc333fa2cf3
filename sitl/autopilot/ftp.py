"""MAVFTP for the SITL: every request is answered with a NAK (mavlink.io "File Transfer Protocol").

The SITL has no file system to offer. Ground tools (MAVProxy, QGroundControl, MAVSDK) first try
to fetch parameters or component metadata over MAVFTP; a prompt NAK makes them fall back to the
parameter protocol at once instead of waiting for their FTP timeouts.

The FILE_TRANSFER_PROTOCOL payload (uint8[251]) starts with the FTP header, little-endian::

    0  uint16 seq_number      response = request + 1 (mod 2**16), as the specification says
    2  uint8  session         echoed
    3  uint8  opcode          129 = NAK in a response
    4  uint8  size            bytes used in data: 1 (the error code)
    5  uint8  req_opcode      the request's opcode
    6  uint8  burst_complete  0
    7  uint8  padding         0
    8  uint32 offset          0
    12 uint8  data[239]       data[0] = MAV_FTP_ERR

Error chosen per request opcode: operations that name an existing path (ListDirectory, OpenFileRO,
OpenFileWO, RemoveFile, RemoveDirectory, TruncateFile, Rename, CalcFileCRC32) get FileNotFound
(10); the other defined operations (session ones, CreateFile, CreateDirectory, WriteFile) get
Fail (1); an opcode FTP does not define gets UnknownCommand (7). ACK/NAK opcodes (128, 129) are
responses, not requests, and are ignored. The reply is addressed to the requester's system and
component with target_network 0, as MAVProxy and QGroundControl check.
"""

from __future__ import annotations

import struct
from enum import IntEnum

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.handlers import SendFn

PAYLOAD_LEN = 251
HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst, pad, offset


class FtpOpcode(IntEnum):
    """MAVLink FTP opcodes (header byte 3)."""

    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class FtpError(IntEnum):
    """MAV_FTP_ERR codes carried in a NAK's data[0]."""

    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


_PATH_OPCODES: frozenset[int] = frozenset(
    {
        FtpOpcode.LIST_DIRECTORY,
        FtpOpcode.OPEN_FILE_RO,
        FtpOpcode.OPEN_FILE_WO,
        FtpOpcode.REMOVE_FILE,
        FtpOpcode.REMOVE_DIRECTORY,
        FtpOpcode.TRUNCATE_FILE,
        FtpOpcode.RENAME,
        FtpOpcode.CALC_FILE_CRC32,
    }
)


def nak_error_for(opcode: int) -> FtpError:
    """The MAV_FTP_ERR a server with no files answers to a request with ``opcode``."""
    if opcode in _PATH_OPCODES:
        return FtpError.FILE_NOT_FOUND
    if opcode <= FtpOpcode.BURST_READ_FILE:
        return FtpError.FAIL
    return FtpError.UNKNOWN_COMMAND


def nak_payload(request_payload: bytes | list[int], error: FtpError) -> list[int]:
    """The 251-byte NAK payload answering ``request_payload`` with ``error``."""
    raw = bytes(request_payload[: HEADER.size]).ljust(HEADER.size, b"\x00")
    seq, session, opcode, _size, _req, _burst, _pad, _offset = HEADER.unpack(raw)
    header = HEADER.pack((seq + 1) & 0xFFFF, session, FtpOpcode.NAK, 1, opcode, 0, 0, 0)
    return list((header + bytes([int(error)])).ljust(PAYLOAD_LEN, b"\x00"))


class FtpServer:
    """MAVFTP server with nothing to serve; implements ``MessageHandler``.

    ``naks_sent`` counts the NAKs answered (for diagnostics and tests).
    """

    def __init__(self) -> None:
        self.naks_sent = 0

    def handle(self, msg: mavlink.MAVLink_message, reply: SendFn, now_s: float) -> bool:  # noqa: ARG002
        if msg.get_msgId() != mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL:
            return False
        if int(msg.target_network) != 0:
            return True  # another network's FTP: not ours to answer, and no one else's here
        payload = bytes(msg.payload)
        opcode = payload[3] if len(payload) > 3 else FtpOpcode.NONE
        if opcode in (FtpOpcode.ACK, FtpOpcode.NAK):
            return True
        reply(
            mavlink.MAVLink_file_transfer_protocol_message(
                0,
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                nak_payload(payload, nak_error_for(opcode)),
            )
        )
        self.naks_sent += 1
        return True

    def tick(self, now_s: float, send: SendFn) -> None:
        """Nothing runs on a timer: every answer is immediate."""
