"""Flight records: MAVLink telemetry logs in the .tlog format MAVProxy writes.

A .tlog is a sequence of records, each an 8-byte big-endian count of microseconds since the
Unix epoch followed by one raw MAVLink frame (v1 or v2, signature included), so pymavlink's
``mavutil.mavlink_connection("x.tlog")``, ``mavlogdump.py`` and MAVExplorer read it.

:class:`TlogWriter` is the service's recorder: the link gives it every frame it received (and
accepted) and every frame it sent. It writes through a 64 KiB buffer, flushed once a wall second
and on close, so a crash loses at most a second. Size cap: past ``max_bytes`` the file is
renamed ``NAME.1.tlog`` (``.1`` -> ``.2`` ..., the oldest beyond ``backups`` deleted) and a
new one begun, so a service that runs for months keeps a bounded amount of disk.

:func:`read_tlog` reads a log back as (epoch seconds, message) pairs with the project's
dialect, for ``geoavoid report`` and ``geoavoid replay``.
"""

from __future__ import annotations

import contextlib
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.logsetup import get_logger
from geoavoid_mav.util.paths import check_output_dir

_log = get_logger("serve")

STAMP = struct.Struct(">Q")
DEFAULT_NAME = "service.tlog"
DEFAULT_MAX_BYTES = 64 * 1024 * 1024
DEFAULT_BACKUPS = 4
FLUSH_PERIOD_S = 1.0
_BUFFER_BYTES = 64 * 1024


def rotated_path(path: Path, index: int) -> Path:
    """``service.tlog`` -> ``service.1.tlog`` (keeps the .tlog suffix tools key on)."""
    return path.with_name(f"{path.stem}.{index}{path.suffix}")


def check_log_dir(directory: str | Path, what: str = "--log-dir") -> Path:
    """``directory`` exists (made if missing) and is writable; ConfigError naming ``what``
    otherwise, before any flight starts."""
    return check_output_dir(directory, f"{what} {directory}", create=True)


class TlogWriter:
    """Appends (stamp, frame) records to ``directory/name``, rotated at ``max_bytes``."""

    def __init__(
        self,
        directory: str | Path,
        name: str = DEFAULT_NAME,
        *,
        max_bytes: int = DEFAULT_MAX_BYTES,
        backups: int = DEFAULT_BACKUPS,
        clock: Callable[[], float] = time.time,
        flush_clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = check_log_dir(directory) / name
        self.max_bytes = max(1024, int(max_bytes))
        self.backups = max(0, int(backups))
        self._clock = clock
        self._flush_clock = flush_clock
        self._file: IO[bytes] | None = None
        self._size = 0
        self._flushed_s = flush_clock()
        self.frames = 0
        self.rotations = 0
        self.failed = False
        self._open()
        _log.info("flight log %s", self.path)

    def _open(self) -> None:
        self._file = self.path.open("ab", buffering=_BUFFER_BYTES)
        self._size = self.path.stat().st_size

    def _rotate(self) -> None:
        assert self._file is not None
        self._file.close()
        oldest = rotated_path(self.path, self.backups)
        with contextlib.suppress(FileNotFoundError):
            if self.backups == 0:
                self.path.unlink()
            else:
                oldest.unlink()
        for index in range(self.backups - 1, 0, -1):
            with contextlib.suppress(FileNotFoundError):
                rotated_path(self.path, index).rename(rotated_path(self.path, index + 1))
        if self.backups > 0:
            self.path.rename(rotated_path(self.path, 1))
        self.rotations += 1
        self._open()

    def write(self, frame: bytes) -> None:
        """One raw MAVLink frame, stamped now. A full disk stops the log, never the flight."""
        if self._file is None:
            return
        try:
            if self._size + STAMP.size + len(frame) > self.max_bytes and self._size > 0:
                self._rotate()
            self._file.write(STAMP.pack(int(self._clock() * 1e6)))
            self._file.write(frame)
            self._size += STAMP.size + len(frame)
            self.frames += 1
            now = self._flush_clock()
            if now - self._flushed_s >= FLUSH_PERIOD_S:
                self._flushed_s = now
                self._file.flush()
        except OSError as error:
            self.failed = True
            _log.error("flight log %s stopped: %s", self.path, error.strerror)
            with contextlib.suppress(OSError):
                self._file.close()
            self._file = None

    def close(self) -> None:
        if self._file is not None:
            with contextlib.suppress(OSError):
                self._file.close()
            self._file = None


@dataclass(frozen=True)
class TlogRecord:
    """One logged frame: ``t_s`` epoch seconds and the decoded message (who sent it is in
    the frame's own system and component ids)."""

    t_s: float
    msg: mavlink.MAVLink_message


def read_tlog(path: str | Path) -> Iterator[TlogRecord]:
    """The records of a .tlog in order; ConfigError for a missing or unreadable file. A
    truncated last record (a crash mid-write) ends the log; a bad frame is skipped."""
    source = Path(path)
    try:
        data = source.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{source}: no such log file") from None
    except IsADirectoryError:
        raise ConfigError(f"{source}: is a directory, expected a .tlog file") from None
    except OSError as error:
        raise ConfigError(f"{source}: cannot read: {error.strerror}") from None
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    offset = 0
    end = len(data)
    while offset + STAMP.size + 8 <= end:
        (stamp_us,) = STAMP.unpack_from(data, offset)
        offset += STAMP.size
        magic = data[offset]
        if magic == mavlink.PROTOCOL_MARKER_V2:
            length = data[offset + 1]
            signed = data[offset + 2] & 0x01
            size = 10 + length + 2 + (13 if signed else 0)
        elif magic == mavlink.PROTOCOL_MARKER_V1:
            size = 6 + data[offset + 1] + 2
        else:
            raise ConfigError(f"{source}: byte {offset}: 0x{magic:02X} is not a MAVLink frame")
        frame = data[offset : offset + size]
        offset += size
        if len(frame) < size:
            break
        try:
            msg = parser.decode(bytearray(frame))
        except mavlink.MAVError:
            continue
        yield TlogRecord(stamp_us / 1e6, msg)


__all__ = ["DEFAULT_NAME", "TlogRecord", "TlogWriter", "check_log_dir", "read_tlog"]
