"""MAVLink 2 signing, in process: key files, and the signature check over real UDP sockets.

The key file rules (32 raw bytes or 64 hex characters, mode 0600 or stricter, errors name the
file and never show the key) and the verifier's three refusals: a wrong key, a replayed frame
(from the same or another address: one table of stream timestamps per node) and a forged frame
with a far-future timestamp, which must not lock out the real sender.
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import pytest

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.mavlink.link import MavlinkLink, SigningConfig
from geoavoid_mav.mavlink.messages import mavlink, new_encoder
from geoavoid_mav.mavlink.signing import (
    SignatureFailure,
    SignatureVerifier,
    configure_encoder,
    load_signing_key,
    signing_timestamp_now,
)

KEY = bytes(range(1, 33))


def write_key(path: Path, data: bytes, mode: int = 0o600) -> Path:
    path.write_bytes(data)
    os.chmod(path, mode)
    return path


def test_raw_and_hex_key_files_give_the_same_key(tmp_path: Path) -> None:
    raw = load_signing_key(write_key(tmp_path / "raw.key", KEY))
    hexed = load_signing_key(write_key(tmp_path / "hex.key", (KEY.hex() + "\n").encode()))
    upper = load_signing_key(write_key(tmp_path / "up.key", KEY.hex().upper().encode(), 0o400))
    assert raw.secret == hexed.secret == upper.secret == KEY
    assert KEY.hex() not in repr(raw)
    assert repr(KEY) not in repr(raw)


@pytest.mark.parametrize(
    ("name", "data", "mode", "needle"),
    [
        ("group.key", KEY, 0o640, "mode 0640 lets group or others read it"),
        ("world.key", KEY, 0o604, "mode 0604"),
        ("short.key", KEY[:31], 0o600, "31 bytes; expected 32 raw bytes or 64 hex"),
        ("long.key", KEY + b"x", 0o600, "33 bytes"),
        ("nothex.key", b"z" * 64, 0o600, "not all hexadecimal"),
        ("empty.key", b"", 0o600, "0 bytes"),
    ],
)
def test_bad_key_files_are_refused_naming_the_file(
    tmp_path: Path, name: str, data: bytes, mode: int, needle: str
) -> None:
    path = write_key(tmp_path / name, data, mode)
    with pytest.raises(ConfigError) as caught:
        load_signing_key(path)
    text = str(caught.value)
    assert str(path) in text
    assert needle in text
    if len(data) >= 8:
        assert data.hex() not in text
        assert data[:8].decode("latin-1") not in text


def test_missing_and_directory_key_paths(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_signing_key(tmp_path / "absent.key")
    with pytest.raises(ConfigError, match="not a regular file"):
        load_signing_key(tmp_path)


def _signed_frame(key: bytes, timestamp: int, link_id: int = 0, seq_msg: int = 1) -> bytes:
    encoder = new_encoder(255, 190)
    configure_encoder(encoder, key, link_id)
    encoder.signing.timestamp = timestamp
    return encoder.heartbeat_encode(6, 8, 0, seq_msg, 4).pack(encoder)


def _parse(verifier: SignatureVerifier, data: bytes) -> list[str]:
    parser = new_encoder(1, 191)
    verifier.install(parser)
    return [m.get_type() for m in parser.parse_buffer(data) or []]


def test_verifier_refuses_wrong_key_replay_stale_and_survives_a_future_forgery() -> None:
    verifier = SignatureVerifier(KEY)
    now = signing_timestamp_now()
    good = _signed_frame(KEY, now)
    assert _parse(verifier, good) == ["HEARTBEAT"]
    # the same frame again, through a fresh parser (another sender address): a replay
    assert _parse(verifier, good) == ["BAD_DATA"]
    assert verifier.last_failure is SignatureFailure.REPLAY
    # a wrong key, with a timestamp far in the future: refused, and it moves nothing
    forged = _signed_frame(bytes(32), now + 10**12)
    assert _parse(verifier, forged) == ["BAD_DATA"]
    assert verifier.last_failure is SignatureFailure.BAD_SIGNATURE
    assert _parse(verifier, _signed_frame(KEY, now + 5)) == ["HEARTBEAT"]
    # a new stream (another link id) two minutes old: a capture replayed after a restart
    stale = _signed_frame(KEY, now - 120 * 100_000, link_id=9)
    assert _parse(verifier, stale) == ["BAD_DATA"]
    assert verifier.last_failure is SignatureFailure.STALE_STREAM
    assert dict(verifier.counts) == {"replay": 1, "bad_signature": 1, "stale_stream": 1}


def test_link_counts_unsigned_wrong_key_and_a_replay_from_another_port() -> None:
    link = MavlinkLink.open("udpin:127.0.0.1:0", signing=SigningConfig(KEY, link_id=2))
    senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    try:
        address = link.local_address
        assert address is not None
        now = signing_timestamp_now()
        good = _signed_frame(KEY, now)
        unsigned_encoder = new_encoder(255, 190)
        unsigned = unsigned_encoder.heartbeat_encode(6, 8, 0, 0, 4).pack(unsigned_encoder)
        senders[0].sendto(good, address)
        senders[0].sendto(unsigned, address)
        senders[0].sendto(_signed_frame(bytes(32), now + 1), address)
        senders[1].sendto(good, address)  # the captured frame, replayed from another port
        got: list[mavlink.MAVLink_message] = []
        deadline = time.monotonic() + 2.0
        while link.stats.datagrams_received < 4 and time.monotonic() < deadline:
            got += link.recv(0.1)
        stats = link.stats
        assert [m.get_type() for m in got] == ["HEARTBEAT"]
        assert got[0]._signed
        assert (stats.bad_signature, stats.unsigned, stats.replayed) == (3, 1, 1)
    finally:
        for sock in senders:
            sock.close()
        link.close()
