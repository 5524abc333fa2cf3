"""The broken-file corpus (tests/data/broken/) through the real command line.

Every file starts with ``# expect: TEXT``: the field (or the problem) its error message must
name. Each mission goes through ``geoavoid mission validate`` and ``geoavoid mission upload``
(a UDP socket listens where the upload would go: it must receive nothing at all, because
validation comes first), some through ``geoavoid sim``; each world through ``geoavoid sitl
--world`` (its ``--out`` socket must stay silent too) and some through ``geoavoid sim``; each
service config through ``geoavoid serve --config``. Files too big to keep in git (over the
loader's 1 MiB limit) and key files with the wrong mode or content are made here. Every run
must exit 2 with the expected text in its output and no Python traceback.

Most runs call the command line's own ``main(argv)`` in this process (a worker thread, so a
file that were wrongly accepted fails at once instead of running: a server's signal handler
cannot be installed off the main thread); in each test a few runs are real
``python -m geoavoid_mav`` subprocesses too, so the interpreter-level output (no traceback,
exit status 2) is checked as an operator sees it. Interpreter start-up dominates a subprocess
run on the shared 2-core machine, hence not all of them.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import pytest

from geoavoid_mav.cli import main
from tests.tools.net import LOOPBACK
from tests.tools.processes import REPO_ROOT

BROKEN = REPO_ROOT / "tests" / "data" / "broken"
GOOD_MISSION = REPO_ROOT / "configs" / "missions" / "paper_example1.yaml"
GOOD_WORLD = REPO_ROOT / "configs" / "worlds" / "paper_example1.yaml"
PARALLEL = 3
RUN_TIMEOUT_S = 120.0
SUBPROCESS_EVERY = 8  # one case in this many also runs as a real subprocess
KEY = bytes(range(100, 132))


@dataclass
class Case:
    """One command line and what its output must say."""

    label: str
    args: list[str]
    expect: str
    rc: int | None = None
    output: str = ""


def expectation(path: Path) -> str:
    first = path.read_bytes().split(b"\n", 1)[0].decode("ascii")
    assert first.startswith("# expect: "), f"{path}: no '# expect:' line"
    return first[len("# expect: ") :].strip()


def corpus(kind: str) -> list[Path]:
    return sorted((BROKEN / kind).glob("*.yaml"))


def run_inprocess(case: Case) -> None:
    """``main(case.args)`` in a worker thread with its output captured."""
    buffer = io.StringIO()
    result: list[int] = []

    def target() -> None:
        try:
            result.append(main(case.args))
        except SystemExit as stop:  # argparse
            result.append(int(stop.code or 0))
        except BaseException:  # an escaping exception is the failure this test looks for
            buffer.write("Traceback (in process)\n" + traceback.format_exc())
            result.append(-1)

    with contextlib.redirect_stdout(buffer), contextlib.redirect_stderr(buffer):
        worker = threading.Thread(target=target, daemon=True)
        worker.start()
        worker.join(RUN_TIMEOUT_S)
    case.rc = result[0] if result else None
    case.output = buffer.getvalue() + ("" if result else "\n<timed out>")


def run_all(cases: list[Case], cwd: Path) -> None:
    """Every case in process; every SUBPROCESS_EVERY-th also as a subprocess (checked too)."""
    chosen = [
        Case(f"{c.label} (subprocess)", c.args, c.expect) for c in cases[::SUBPROCESS_EVERY]
    ]
    for case in cases:
        run_inprocess(case)
    run_subprocesses(chosen, cwd)
    cases.extend(chosen)


def run_subprocesses(cases: list[Case], cwd: Path) -> None:
    """Run the cases PARALLEL at a time as ``python -m geoavoid_mav ARGS``."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO_ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    pending = list(cases)
    running: list[tuple[Case, subprocess.Popen[str], float]] = []
    while pending or running:
        while pending and len(running) < PARALLEL:
            case = pending.pop(0)
            proc = subprocess.Popen(
                [sys.executable, "-m", "geoavoid_mav", *case.args],
                cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT, text=True,
            )
            running.append((case, proc, time.monotonic()))
        case, proc, started = running.pop(0)
        try:
            out, _ = proc.communicate(timeout=max(1.0, started + RUN_TIMEOUT_S - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
            out += "\n<timed out>"
        case.rc = proc.returncode
        case.output = out


def check(cases: list[Case]) -> None:
    failures = []
    for case in cases:
        problems = []
        if case.rc != 2:
            problems.append(f"exit {case.rc}, expected 2")
        if "Traceback" in case.output:
            problems.append("a traceback")
        if case.expect not in case.output:
            problems.append(f"no {case.expect!r} in the message")
        if problems:
            failures.append(f"{case.label}: {', '.join(problems)}\n{case.output[-600:]}")
    assert not failures, "\n\n".join(failures)


@pytest.fixture
def listener():
    """A UDP socket where an upload (or the SITL's --out) would send: it must hear nothing."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    sock.setblocking(False)
    yield sock
    sock.close()


def heard(sock: socket.socket) -> list[bytes]:
    got = []
    while True:
        try:
            got.append(sock.recv(65535))
        except BlockingIOError:
            return got


def test_the_corpus_is_big_enough_and_every_file_says_what_it_expects() -> None:
    counts = {kind: len(corpus(kind)) for kind in ("missions", "worlds", "services")}
    assert counts["missions"] >= 20
    assert counts["worlds"] >= 10
    assert counts["services"] >= 10
    assert sum(counts.values()) + len(list((BROKEN / "keys").iterdir())) >= 50
    for kind in counts:
        for path in corpus(kind):
            assert expectation(path)


def _huge(path: Path, head: str, line: str) -> Path:
    """A file over the 1 MiB loader limit: a valid head, then one line repeated."""
    repeats = (1 << 20) // len(line) + 10
    path.write_text(f"# expect: larger than\n{head}" + line * repeats)
    return path


def test_broken_missions_exit_2_naming_the_field_and_upload_nothing(
    tmp_path: Path, listener: socket.socket
) -> None:
    files = corpus("missions")
    files.append(_huge(
        tmp_path / "huge_mission.yaml",
        "name: huge\nframe: enu\naltitude_m: 5.0\nspeed_mps: 2.0\nwaypoints:\n",
        "  - [0.0, 0.0]\n",
    ))
    url = f"udpout:{LOOPBACK}:{listener.getsockname()[1]}"
    cases = []
    for path in files:
        expect = expectation(path)
        cases.append(Case(f"validate {path.name}", ["mission", "validate", str(path)], expect))
        cases.append(Case(
            f"upload {path.name}", ["mission", "upload", str(path), "--connect", url], expect
        ))
    for path in files[:: max(1, len(files) // 4)]:
        cases.append(Case(
            f"sim {path.name}",
            ["sim", str(path), "--world", str(GOOD_WORLD), "--out", str(tmp_path / "out"),
             "--no-rrd"],
            expectation(path),
        ))
    run_all(cases, tmp_path)
    check(cases)
    assert heard(listener) == []
    assert not Path("/tmp/geoavoid-pwned").exists()
    print(f"\n{len(files)} broken missions, {len(cases)} runs: all exit 2, nothing sent")


def test_broken_worlds_exit_2_naming_the_field_and_the_sitl_sends_nothing(
    tmp_path: Path, listener: socket.socket
) -> None:
    files = corpus("worlds")
    files.append(_huge(
        tmp_path / "huge_world.yaml",
        "home: {lat: 47.397742, lon: 8.545594, alt_m: 488.0}\n"
        "start: {x: 0.0, y: 0.0, yaw_deg: 0.0}\nobstacles:\n",
        "  - {id: O, x: 6.5, y: 4.0, radius_m: 1.0}\n",
    ))
    out = f"udpout:{LOOPBACK}:{listener.getsockname()[1]}"
    cases = [
        Case(f"sitl {p.name}", ["sitl", "--world", str(p), "--out", out], expectation(p))
        for p in files
    ]
    for path in files[:: max(1, len(files) // 4)]:
        cases.append(Case(
            f"sim {path.name}",
            ["sim", str(GOOD_MISSION), "--world", str(path), "--out", str(tmp_path / "out"),
             "--no-rrd"],
            expectation(path),
        ))
    run_all(cases, tmp_path)
    check(cases)
    assert heard(listener) == []
    print(f"\n{len(files)} broken worlds, {len(cases)} runs: all exit 2, the SITL sent nothing")


def test_broken_service_configs_exit_2_naming_the_field(
    tmp_path: Path, listener: socket.socket
) -> None:
    files = corpus("services")
    files.append(_huge(tmp_path / "huge_service.yaml", "guidance:\n", "  # padding\n"))
    cases = []
    for path in files:
        args = ["serve", "--config", str(path)]
        if "connect" not in path.name:
            # never the default 0.0.0.0:14540: a loopback port that is ours
            args += ["--connect", f"udpin:{LOOPBACK}:0"]
        cases.append(Case(f"serve {path.name}", args, expectation(path)))
    run_all(cases, tmp_path)
    check(cases)
    assert heard(listener) == []
    print(f"\n{len(files)} broken service configs: all exit 2 naming the field")


def _keys(tmp_path: Path) -> list[tuple[Path, str]]:
    """(key file, expected text): the corpus's bad contents at mode 0600, and a good key that
    others may read (the content must never appear in any output)."""
    made = []
    for src in sorted((BROKEN / "keys").iterdir()):
        dst = tmp_path / src.name
        shutil.copyfile(src, dst)
        os.chmod(dst, 0o600)
        expect = "hexadecimal" if src.name.startswith("not_hex") else "expected 32 raw bytes"
        made.append((dst, expect))
    readable = tmp_path / "readable.key"
    readable.write_bytes(KEY)
    os.chmod(readable, 0o644)
    made.append((readable, "mode 0644 lets group or others read it"))
    made.append((tmp_path / "absent.key", "no such file"))
    return made


def test_bad_signing_keys_exit_2_naming_the_file_and_never_show_the_key(
    tmp_path: Path, listener: socket.socket
) -> None:
    url = f"udpout:{LOOPBACK}:{listener.getsockname()[1]}"
    cases = []
    for key, expect in _keys(tmp_path):
        cases.append(Case(f"sitl {key.name}", ["sitl", "--out", url, "--signing-key", str(key)],
                          expect))
        cases.append(Case(f"start {key.name}",
                          ["mission", "start", "--connect", url, "--signing-key", str(key)],
                          expect))
        config = tmp_path / f"service_{key.stem}.yaml"
        config.write_text(f"signing:\n  key_file: {key}\n")
        cases.append(Case(f"serve {key.name}",
                          ["serve", "--config", str(config), "--connect", f"udpin:{LOOPBACK}:0"],
                          expect))
    key, expect = next(k for k in _keys(tmp_path) if k[0].name == "readable.key")
    cases.append(Case(
        "upload with a readable key",
        ["mission", "upload", str(GOOD_MISSION), "--connect", url, "--signing-key", str(key)],
        expect,
    ))
    run_all(cases, tmp_path)
    check(cases)
    for case in cases:
        assert str(tmp_path) in case.output  # the file is named
        assert KEY.hex() not in case.output
        assert KEY.hex().upper() not in case.output
    assert heard(listener) == []
    print(f"\n{len(cases)} runs with bad signing key files: all exit 2, nothing sent")
