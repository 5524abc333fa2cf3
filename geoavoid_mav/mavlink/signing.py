"""MAVLink 2 message signing: the key file, and the check of incoming signatures.

Key file (``signing.key_file`` of the service config, ``--signing-key FILE`` of the SITL and the
CLI): exactly 32 raw bytes, or 64 hexadecimal characters (surrounding whitespace allowed). It
must be a regular file that neither its group nor others may read or write (mode 0600 or
stricter): anything else is a ConfigError naming the file and never its content. The key is
never logged, printed or put in an error message (``repr`` of a :class:`SigningKey` hides it).

Incoming signatures (:class:`SignatureVerifier`): pymavlink's own check records a stream's
timestamp *before* it compares the signature, so one forged packet with a far-future timestamp
would lock out the real sender; and it keeps the timestamps per parser, while the link keeps one
parser per UDP sender, so a packet replayed from another port would look like a new stream. The
verifier here compares the signature first and keeps one table of stream timestamps
(link id, system, component) for every parser of a node, so:

- a wrongly signed packet is refused and changes nothing;
- a replayed packet (timestamp not above its stream's last one) is refused, from any address;
- a new stream whose timestamp is more than a minute older than the node's clock (UTC since
  2015-01-01, in 10 us units, as the MAVLink signing spec says) is refused too, so a capture
  replayed after a restart does not pass.
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import os
import stat
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from geoavoid_mav.errors import ConfigError

KEY_BYTES = 32
_HEX_CHARS = 2 * KEY_BYTES
_MAX_KEY_FILE_BYTES = 4096  # a key file is tiny; do not read a huge file a path points at
#: The MAVLink signing epoch (2015-01-01 00:00:00 UTC) in Unix seconds.
SIGNING_EPOCH_UNIX_S = 1420070400
#: A new stream may start at most this far (10 us units) behind the node's clock: one minute.
NEW_STREAM_WINDOW = 60 * 100_000


class SignatureFailure(Enum):
    """Why an incoming signed message was refused."""

    BAD_SIGNATURE = "bad_signature"
    REPLAY = "replay"
    STALE_STREAM = "stale_stream"


@dataclass(frozen=True)
class SigningKey:
    """A 32-byte MAVLink signing secret read from ``path`` (``repr`` never shows the bytes).

    Fields:
        secret: the 32 key bytes.
        path: the file it came from (for messages).
    """

    secret: bytes = field(repr=False)
    path: str = ""

    def __repr__(self) -> str:
        return f"SigningKey(path={self.path!r}, secret=<{len(self.secret)} bytes hidden>)"


def load_signing_key(path: str | Path, *, what: str = "signing key file") -> SigningKey:
    """Read and check a key file (module docstring); ConfigError naming ``path`` otherwise."""
    name = str(path)
    try:
        info = os.stat(name)
    except FileNotFoundError:
        raise ConfigError(f"{what} {name}: no such file") from None
    except OSError as error:
        raise ConfigError(f"{what} {name}: cannot read: {error.strerror}") from None
    if not stat.S_ISREG(info.st_mode):
        raise ConfigError(f"{what} {name}: not a regular file")
    mode = stat.S_IMODE(info.st_mode)
    if mode & 0o077:
        raise ConfigError(
            f"{what} {name}: mode {mode:04o} lets group or others read it; "
            f"use chmod 600 {name}"
        )
    if info.st_size > _MAX_KEY_FILE_BYTES:
        raise ConfigError(
            f"{what} {name}: {info.st_size} bytes; expected 32 raw bytes or 64 hex characters"
        )
    try:
        with open(name, "rb") as handle:
            data = handle.read(_MAX_KEY_FILE_BYTES + 1)
    except OSError as error:
        raise ConfigError(f"{what} {name}: cannot read: {error.strerror}") from None
    if len(data) == KEY_BYTES:
        return SigningKey(bytes(data), name)
    text = data.strip()
    if len(text) == _HEX_CHARS:
        try:
            return SigningKey(bytes.fromhex(text.decode("ascii")), name)
        except (UnicodeDecodeError, ValueError):
            pass
        raise ConfigError(f"{what} {name}: 64 characters but not all hexadecimal digits")
    # The length only: the content is secret even when it is wrong.
    raise ConfigError(
        f"{what} {name}: {len(data)} bytes; expected 32 raw bytes or 64 hex characters"
    )


def signing_timestamp_now(clock_unix_s: Callable[[], float] = time.time) -> int:
    """The signing clock: 10 us units since 2015-01-01 UTC (the spec asks for real time, so a
    restarted node's timestamps keep increasing; nothing else here depends on wall time)."""
    return int((clock_unix_s() - SIGNING_EPOCH_UNIX_S) * 1e5)


class SignatureVerifier:
    """One node's check of incoming signatures, shared by all of its parsers.

    :meth:`install` replaces a pymavlink parser's ``check_signature`` with :meth:`check`.
    ``counts`` holds the refusals by :class:`SignatureFailure` value; ``last_failure`` the
    reason of the newest one (the link reads it to count replays apart).
    """

    def __init__(
        self, secret: bytes, *, clock_unix_s: Callable[[], float] = time.time
    ) -> None:
        if len(secret) != KEY_BYTES:
            raise ConfigError(f"signing key: {len(secret)} bytes, expected {KEY_BYTES}")
        self._secret = bytes(secret)
        self._clock = clock_unix_s
        self._streams: dict[tuple[int, int, int], int] = {}
        self.counts: collections.Counter[str] = collections.Counter()
        self.last_failure: SignatureFailure | None = None

    def install(self, parser: Any) -> None:
        """Make ``parser`` (a pymavlink ``MAVLink``) check signatures with this verifier."""
        parser.signing.secret_key = self._secret
        parser.check_signature = self.check

    def _refuse(self, reason: SignatureFailure) -> bool:
        self.counts[reason.value] += 1
        self.last_failure = reason
        return False

    def check(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """True when ``msgbuf`` (a whole MAVLink 2 frame with its 13-byte signature block)
        carries a valid signature with a timestamp newer than its stream's last one."""
        frame = bytes(msgbuf)
        expected = hashlib.sha256(self._secret + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, frame[-6:]):
            return self._refuse(SignatureFailure.BAD_SIGNATURE)
        link_id = frame[-13]
        timestamp = int.from_bytes(frame[-12:-6], "little")
        key = (link_id, int(src_system), int(src_component))
        last = self._streams.get(key)
        if last is not None:
            if timestamp <= last:
                return self._refuse(SignatureFailure.REPLAY)
        elif timestamp + NEW_STREAM_WINDOW < signing_timestamp_now(self._clock):
            return self._refuse(SignatureFailure.STALE_STREAM)
        self._streams[key] = timestamp
        return True


def add_signing_arguments(parser: Any, *, link_id: bool = False) -> None:
    """``--signing-key FILE`` (and with ``link_id`` ``--signing-link-id N``,
    ``--accept-unsigned``) on an argparse parser: one spelling for every command."""
    parser.add_argument(
        "--signing-key", metavar="FILE", default=None,
        help="MAVLink 2 signing key file (32 raw bytes or 64 hex chars, mode 0600); "
        "sign what is sent, refuse unsigned or wrongly signed input",
    )
    if link_id:
        parser.add_argument("--signing-link-id", type=int, default=0, metavar="N",
                            help="link id in the signature block (0..255, default 0)")
        parser.add_argument("--accept-unsigned", action="store_true",
                            help="with --signing-key: also accept unsigned messages")


def configure_encoder(encoder: Any, secret: bytes, link_id: int) -> None:
    """Sign everything ``encoder`` (a pymavlink ``MAVLink``) sends, stamped from the signing
    clock now (pymavlink then increments the timestamp per message)."""
    encoder.signing.secret_key = bytes(secret)
    encoder.signing.link_id = int(link_id)
    encoder.signing.sign_outgoing = True
    encoder.signing.timestamp = signing_timestamp_now()


__all__ = [
    "KEY_BYTES",
    "SignatureFailure",
    "SignatureVerifier",
    "SigningKey",
    "add_signing_arguments",
    "configure_encoder",
    "load_signing_key",
    "signing_timestamp_now",
]
