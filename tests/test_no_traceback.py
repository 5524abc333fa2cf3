"""No traceback anywhere: every subcommand against missing, unwritable and wrong-kind paths and
an unreachable viewer exits with the contract's code and a one-line reason, before any work.

"Unwritable" is /sys (read-only even for root, which these tests may run as); "wrong kind" is
a directory where a file is expected, or a path under a regular file. Most cases call the
console script's ``main`` in-process (the same code path, and fast); ``serve`` with an
unreachable rerun viewer runs as a subprocess and must stop within 2 s of SIGTERM.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from geoavoid_mav.cli import main
from tests.tools.processes import REPO_ROOT

pytestmark = [pytest.mark.integration]

MISSION = str(REPO_ROOT / "configs/missions/paper_example1.yaml")
WORLD = str(REPO_ROOT / "configs/worlds/paper_example1.yaml")
UNWRITABLE = "/sys"
NO_LINK = "udpin:127.0.0.1:0"


@pytest.fixture
def paths(tmp_path: Path) -> dict[str, str]:
    a_file = tmp_path / "a_file"
    a_file.write_text("x\n")
    return {
        "missing": str(tmp_path / "missing" / "x"),
        "file": str(a_file),
        "under_file": str(a_file / "x"),
        "dir": str(tmp_path),
    }


CASES: list[tuple[str, list[str], int, str]] = [
    ("validate missing", ["mission", "validate", "{missing}"], 2, "no such mission file"),
    ("validate dir", ["mission", "validate", "{dir}"], 2, "is a directory"),
    ("upload missing", ["mission", "upload", "{missing}"], 2, "no such mission file"),
    ("download -o missing dir", ["mission", "download", "-o", "{missing}", "--connect",
                                 NO_LINK], 2, "no such directory"),
    ("download -o dir", ["mission", "download", "-o", "{dir}", "--connect", NO_LINK], 2,
     "is a directory"),
    ("download -o unwritable", ["mission", "download", "-o", UNWRITABLE + "/x.yaml",
                                "--connect", NO_LINK], 2, "not writable"),
    ("sitl world missing", ["sitl", "--world", "{missing}"], 2, "no such world file"),
    ("sitl vehicle dir", ["sitl", "--vehicle", "{dir}"], 2, "is a directory"),
    ("sitl truth under file", ["sitl", "--truth", "{under_file}", "--duration", "1"], 2,
     "cannot write"),
    ("serve config missing", ["serve", "--config", "{missing}"], 2, "no such service config"),
    ("serve config dir", ["serve", "--config", "{dir}"], 2, "is a directory"),
    ("serve log-dir file", ["serve", "--log-dir", "{file}"], 2, "not a directory"),
    ("serve log-dir unwritable", ["serve", "--log-dir", UNWRITABLE], 2, "not writable"),
    ("serve rerun save missing dir", ["serve", "--rerun", "save:/nonexistent/dir/x.rrd"], 2,
     "no such directory"),
    ("serve rerun save dir", ["serve", "--rerun", "save:{dir}"], 2, "is a directory"),
    ("sim mission missing", ["sim", "{missing}", "--world", WORLD], 2, "no such mission file"),
    ("sim out under file", ["sim", MISSION, "--world", WORLD, "--out", "{under_file}"], 2,
     "not a directory"),
    ("sim kinematic out unwritable", ["sim", MISSION, "--world", WORLD, "--model", "kinematic",
                                      "--out", UNWRITABLE + "/x"], 2, "not writable"),
    ("campaign out under file", ["campaign", "--seed", "1", "--n", "2", "--out",
                                 "{under_file}"], 2, "not a directory"),
    ("campaign out dir", ["campaign", "--seed", "1", "--n", "2", "--out", "{dir}"], 2,
     "is a directory"),
    ("campaign out unwritable", ["campaign", "--seed", "1", "--n", "2", "--out",
                                 UNWRITABLE + "/r.json"], 2, "not writable"),
    ("report missing", ["report", "{missing}"], 2, "no such log file"),
    ("report dir", ["report", "{dir}"], 2, "is a directory"),
    ("report not a log", ["report", "{file}"], 2, "no frame of the service"),
    ("report -o under file", ["report", "{file}", "-o", "{under_file}"], 2, "not a directory"),
    ("replay missing", ["replay", "{missing}"], 2, "no such log file"),
    ("start no vehicle", ["mission", "start", "--connect", NO_LINK], 3, "no HEARTBEAT"),
]


@pytest.mark.parametrize(("name", "argv", "code", "reason"), CASES, ids=[c[0] for c in CASES])
def test_bad_paths_exit_with_their_code_and_one_line(
    name: str, argv: list[str], code: int, reason: str, paths: dict[str, str],
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    monkeypatch.chdir(paths["dir"])
    if name == "start no vehicle":
        monkeypatch.setattr("geoavoid_mav.ground.link.HEARTBEAT_TIMEOUT_S", 0.3)
    args = ["--log-level", "warning", *(a.format(**paths) for a in argv)]
    assert main(args) == code
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1, err
    assert err[0].startswith("geoavoid: "), err
    assert reason in err[0], err
    # Nothing was written where the output was refused.
    assert not Path(UNWRITABLE, "x").exists()


@pytest.mark.slow
def test_serve_with_no_rerun_viewer_says_so_and_stops_within_two_seconds(
    tmp_path: Path,
) -> None:
    env = {k: v for k, v in os.environ.items() if k != "JOURNAL_STREAM"}
    env["PYTHONPATH"] = str(REPO_ROOT)
    proc = subprocess.Popen(
        [sys.executable, "-m", "geoavoid_mav", "serve", "--connect", NO_LINK,
         "--rerun", "connect", "--log-dir", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
    )
    try:
        deadline = time.monotonic() + 60.0
        while not (tmp_path / "service.tlog").exists() and time.monotonic() < deadline:
            time.sleep(0.05)  # the log file is opened after the viewer check: up and running
        assert (tmp_path / "service.tlog").exists()
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        sent = time.monotonic()
        out, err = proc.communicate(timeout=30)
        stopped_s = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert stopped_s < 2.0, stopped_s
    assert "Traceback" not in err
    assert "--rerun connect: no viewer at 127.0.0.1:9876; not visualising" in err
    assert "geoavoid serve: stats " in out


def test_rerun_is_imported_only_when_asked_for() -> None:
    # Everything serve, sim, report and replay import without --rerun: no rerun among them.
    code = (
        "import sys\n"
        "from geoavoid_mav.cli import build_parser\n"
        "build_parser()\n"
        "import geoavoid_mav.service.app, geoavoid_mav.sim.fullstack, geoavoid_mav.review\n"
        "import geoavoid_mav.sim.run, geoavoid_mav.cli.serve_cmd, sitl.autopilot.runner\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rerun', 'rerun_bindings')))\n"
        "import geoavoid_mav.service.visual\n"
        "print('rerun' in sys.modules)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
    )
    assert done.stdout.split("\n")[:2] == ["[]", "True"], done.stdout
