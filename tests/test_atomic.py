"""Atomic state files (geoavoid_mav/util/atomic.py) and the service's persisted GA_* parameters
(geoavoid_mav/state.py).

The crash test kills real writer processes with SIGKILL at random moments while they replace a
file over and over with large self-checking contents (a version number and the SHA-256 of the
body): after every kill the file must be one complete version, never torn, and never older than
one already seen. The same kills on a writer that writes in place (open "w") do tear the file,
so the test can tell the two apart. The service test sets a GA_* parameter over UDP, SIGKILLs
``geoavoid serve`` and checks the restarted service serves the value it had accepted.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import random
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.state import PARAMS_FILE, PersistentParamStore, param_state_text
from geoavoid_mav.util.atomic import (
    remove_stale_temporaries,
    write_bytes_atomic,
    write_text_atomic,
)
from tests.tools.net import free_udp_port
from tests.tools.processes import REPO_ROOT, geoavoid

BODY_BYTES = 2_000_000  # big enough that a write takes milliseconds: kills land inside it
KILLS = 25

WRITER = """
import hashlib, json, os, sys, time
from geoavoid_mav.util.atomic import write_text_atomic
path, mode, size = sys.argv[1], sys.argv[2], int(sys.argv[3])
version = int(sys.argv[4])
while True:
    version += 1
    body = (str(version) * (size // len(str(version)) + 1))[:size]
    text = json.dumps({"version": version, "sha256": hashlib.sha256(body.encode()).hexdigest(),
                       "body": body})
    if mode == "atomic":
        write_text_atomic(path, text)
    else:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        data = text.encode()
        for i in range(0, len(data), 65536):
            os.write(fd, data[i:i + 65536])
            if i == 0:
                print("open", flush=True)  # truncated and part written: a kill now tears it
            time.sleep(0.005)  # a slow disk: the in-place write is open for ~150 ms
        os.close(fd)
    print(version, flush=True)
"""


def _check(path: Path) -> int | None:
    """The file's version when it is complete and self-consistent, else None (torn)."""
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    body = data.get("body", "") if isinstance(data, dict) else ""
    if not body:
        return None
    if hashlib.sha256(body.encode()).hexdigest() != data["sha256"] or len(body) != BODY_BYTES:
        return None
    return int(data["version"])


def _kill_writers(path: Path, mode: str, kills: int, seed: int) -> list[int | None]:
    rng = random.Random(seed)
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    versions: list[int | None] = []
    version = _check(path) or 0
    for _ in range(kills):
        proc = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(path), mode, str(BODY_BYTES), str(version)],
            stdout=subprocess.PIPE, text=True, env=env,
        )
        assert proc.stdout is not None
        line = proc.stdout.readline()
        if mode == "inplace":
            # The control: kill inside an in-place write (after its first chunk, with ~150 ms
            # of it left), not at a random moment that a busy machine may stretch past it.
            while line and line.strip() != "open":
                line = proc.stdout.readline()
        else:
            # One whole version written: the kill lands at a random moment of a later one.
            time.sleep(rng.uniform(0.0, 0.05))
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10.0)
        proc.stdout.close()
        got = _check(path)
        versions.append(got)
        if got is not None:
            version = got
    return versions


def test_sigkill_at_random_moments_never_leaves_a_torn_file(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    began = time.monotonic()
    versions = _kill_writers(path, "atomic", KILLS, seed=1)
    took = time.monotonic() - began
    print(f"\n{KILLS} SIGKILLs of an atomic writer in {took:.1f} s; versions {versions}")
    assert None not in versions
    # Each life completed a version before its kill: the file only ever moves forward.
    assert all(b > a for a, b in itertools.pairwise(versions))  # type: ignore[operator]
    strays = list(tmp_path.glob(f".{path.name}.*.tmp"))
    print(f"temporaries left by kills inside a write: {len(strays)}")
    assert remove_stale_temporaries(path) == len(strays)
    assert not list(tmp_path.glob(f".{path.name}.*.tmp"))


def test_the_same_kills_tear_a_file_written_in_place(tmp_path: Path) -> None:
    path = tmp_path / "state.json"
    write_text_atomic(path, "{}")
    versions = _kill_writers(path, "inplace", 15, seed=2)
    assert versions.count(None) >= 10, versions  # the check sees a torn file


def test_replace_keeps_mode_and_content_and_cleans_up_on_error(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "f.json"
    write_text_atomic(path, "old\n")
    write_text_atomic(path, "new\n", mode=0o600)
    assert path.read_text() == "new\n"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    with pytest.raises(TypeError):
        write_bytes_atomic(path, None)  # type: ignore[arg-type]  # fails after mkstemp
    assert path.read_text() == "new\n"  # a failed write leaves the old content
    assert [p.name for p in path.parent.iterdir()] == ["f.json"]  # and no temporary


def test_parameters_set_at_run_time_survive_a_new_store(tmp_path: Path) -> None:
    store = PersistentParamStore({"k2": 1.0}, tmp_path)
    assert store.value("GA_K2") == 1.0
    assert not (tmp_path / PARAMS_FILE).exists()  # nothing set yet: nothing written
    assert store.set("GA_K2", 0.8) == ""
    assert store.set("GA_K1", 99.0) != ""  # out of range: refused, not saved
    saved = json.loads((tmp_path / PARAMS_FILE).read_text())
    assert saved == {"format": "geoavoid-params", "version": 1, "params": {"GA_K2": 0.8}}
    again = PersistentParamStore({"k2": 1.0}, tmp_path)
    assert again.value("GA_K2") == pytest.approx(0.8)
    assert again.value("GA_K1") == pytest.approx(0.8)  # the table's default
    assert again.restored == {"GA_K2": pytest.approx(0.8)}
    assert (again.sets_accepted, again.sets_refused) == (0, 0)


def test_an_unusable_state_file_is_reported_by_key_and_ignored(tmp_path: Path) -> None:
    path = tmp_path / PARAMS_FILE
    warnings: list[str] = []
    path.write_text(param_state_text({"GA_K2": 0.8, "GA_K3": 500.0, "GA_NOPE": 1.0}))
    store = PersistentParamStore({}, tmp_path, warn=warnings.append)
    assert store.value("GA_K2") == pytest.approx(0.8)
    assert store.value("GA_K3") == pytest.approx(1.8)  # out of range: the default stays
    assert any("params.GA_K3" in w and "outside" in w for w in warnings), warnings
    assert any("GA_NOPE" in w and "unknown" in w for w in warnings), warnings
    warnings.clear()
    path.write_text("{not json")
    store = PersistentParamStore({}, tmp_path, warn=warnings.append)
    assert store.value("GA_K2") == pytest.approx(1.2)
    assert len(warnings) == 1
    assert str(path) in warnings[0]


def _param(link: MavlinkLink, msg: mavlink.MAVLink_message, name: str) -> float:
    for _attempt in range(10):
        link.send(msg)
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            for reply in link.recv(0.1):
                if reply.get_type() == "PARAM_VALUE" and reply.param_id == name:
                    return float(reply.param_value)
    raise AssertionError(f"no PARAM_VALUE {name} from the service")


def test_the_service_restarted_after_sigkill_serves_the_parameter_it_accepted(
    tmp_path: Path,
) -> None:
    config = yaml.safe_load((REPO_ROOT / "configs" / "service.yaml").read_text())
    config["state_dir"] = str(tmp_path / "state")
    config_path = tmp_path / "service.yaml"
    config_path.write_text(yaml.safe_dump(config))
    port = free_udp_port()
    read = mavlink.MAVLink_param_request_read_message(1, 191, b"GA_K2", -1)
    for life, expected in enumerate((1.2, 0.65)):
        serve = geoavoid("serve", "--config", str(config_path), "--connect",
                         f"udpin:127.0.0.1:{port}")
        link = MavlinkLink.open(f"udpout:127.0.0.1:{port}", source_system=255,
                                source_component=190)
        try:
            assert _param(link, read, "GA_K2") == pytest.approx(expected)
            if life == 0:
                set_msg = mavlink.MAVLink_param_set_message(
                    1, 191, b"GA_K2", 0.65, mavlink.MAV_PARAM_TYPE_REAL32
                )
                assert _param(link, set_msg, "GA_K2") == pytest.approx(0.65)
                serve.proc.send_signal(signal.SIGKILL)  # no chance to save anything on exit
                serve.proc.wait(timeout=10.0)
        finally:
            link.close()
            serve.stop()
    saved = json.loads((tmp_path / "state" / PARAMS_FILE).read_text())
    assert saved["params"] == {"GA_K2": pytest.approx(0.65)}
