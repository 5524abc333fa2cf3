"""Flight records: the service's .tlog read back by pymavlink's own tools, and reviewed.

One real flight (``geoavoid sim``, full stack, PX4 personality, the paper's example 1) leaves
DIR/service.tlog; pymavlink's ``mavutil.mavlink_connection`` and ``mavlogdump.py`` (tools we
did not write) read it; ``geoavoid replay`` gives the very same setpoints from it (exit 0) and
detects a changed gain (exit 1); ``geoavoid report`` scores it from the log alone, close to the
SITL's truth.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.tlog import TlogWriter, read_tlog, rotated_path
from tests.tools.processes import REPO_ROOT

# Each test names its tier: the flights below, and the record format checked on files alone.

GEOAVOID = [sys.executable, "-m", "geoavoid_mav", "--log-level", "warning"]


def _run(*args: str, timeout_s: float = 300.0) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "JOURNAL_STREAM"}
    return subprocess.run(
        [*GEOAVOID, *args], capture_output=True, text=True, timeout=timeout_s, check=False,
        cwd=REPO_ROOT, env={**env, "PYTHONPATH": str(REPO_ROOT)},
    )


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("flight")
    done = _run(
        "sim", "configs/missions/paper_example1.yaml", "--world",
        "configs/worlds/paper_example1.yaml", "--out", str(out), "--no-rrd",
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert (out / "service.tlog").stat().st_size > 10_000
    return out


def _stats(out: Path) -> dict:
    line = next(ln for ln in (out / "serve.log").read_text().splitlines() if " stats " in ln)
    return json.loads(line.split(" stats ", 1)[1])


@pytest.mark.flight
def test_pymavlink_reads_the_log_back(flight: Path) -> None:
    log = mavutil.mavlink_connection(str(flight / "service.tlog"))
    counts: dict[tuple[str, int], int] = {}
    stamps: list[float] = []
    while (msg := log.recv_match(blocking=False)) is not None:
        if msg.get_type() == "BAD_DATA":
            pytest.fail(f"bad frame in the log: {msg}")
        key = (msg.get_type(), msg.get_srcComponent())
        counts[key] = counts.get(key, 0) + 1
        stamps.append(msg._timestamp)
    stats = _stats(flight)
    # Sent by the service: every setpoint it counted; received: the autopilot's stream.
    assert counts[("SET_POSITION_TARGET_LOCAL_NED", 191)] == stats["setpoints"]
    assert counts[("LOCAL_POSITION_NED", 1)] >= stats["setpoints"]
    assert counts[("OBSTACLE_DISTANCE", 1)] > 100
    assert counts[("HEARTBEAT", 191)] >= 1
    assert counts[("HEARTBEAT", 1)] >= 1
    assert counts[("MISSION_ITEM_INT", 1)] >= 2  # the mission the service downloaded
    # Stamps: microseconds of the epoch, in order, within the run.
    assert stamps == sorted(stamps)
    assert 1.7e9 < stamps[0] <= stamps[-1] < stamps[0] + 600.0
    # Our own reader agrees frame for frame.
    assert sum(counts.values()) == sum(1 for _ in read_tlog(flight / "service.tlog"))


@pytest.mark.flight
def test_mavlogdump_prints_the_flight(flight: Path) -> None:
    tool = shutil.which("mavlogdump.py") or str(Path(sys.executable).with_name("mavlogdump.py"))
    done = subprocess.run(
        [sys.executable, tool, "--types", "SET_POSITION_TARGET_LOCAL_NED,STATUSTEXT",
         str(flight / "service.tlog")],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert sum("SET_POSITION_TARGET_LOCAL_NED" in ln for ln in lines) == _stats(flight)["setpoints"]
    assert any("geoavoid: FLYING" in ln for ln in lines)
    assert any("geoavoid: guidance AVOID" in ln for ln in lines)


@pytest.mark.flight
def test_replay_gives_the_same_setpoints_and_catches_a_changed_gain(flight: Path) -> None:
    config = str(flight / "service.yaml")
    same = _run("replay", str(flight / "service.tlog"), "--config", config)
    assert same.returncode == 0, same.stdout + same.stderr
    n = _stats(flight)["setpoints"]
    assert f"{n} setpoints compared, 0 differ" in same.stdout
    changed = _run(
        "replay", str(flight / "service.tlog"), "--config", config, "--param", "GA_K1=1.0"
    )
    assert changed.returncode == 1, changed.stdout + changed.stderr
    differ = int(changed.stdout.split(" differ")[0].rsplit(", ", 1)[1])
    # k1 of the tracking law (Eq. 8) shapes every TRACK step: most setpoints change.
    assert differ > n // 2
    assert "logged" in changed.stdout
    assert "replayed" in changed.stdout


@pytest.mark.flight
def test_report_scores_the_flight_from_its_log_alone(flight: Path, tmp_path: Path) -> None:
    done = _run(
        "report", str(flight / "service.tlog"), "--config", str(flight / "service.yaml"),
        "-o", str(tmp_path / "review"),
    )
    assert done.returncode == 0, done.stdout + done.stderr
    review = json.loads((tmp_path / "review" / "summary.json").read_text())
    truth = json.loads((flight / "summary.json").read_text())
    assert (tmp_path / "review" / "report.png").stat().st_size > 50_000
    assert review["success"]
    assert review["reached_target"]
    assert not review["collided"]
    assert review["flight_time_s"] == pytest.approx(truth["flight_time_s"], abs=0.05)
    assert review["path_length_m"] == pytest.approx(truth["path_length_m"], abs=0.1)
    # The obstacles as perceived: two, passed on the truth's sides at its distances.
    assert [o["side"] for o in review["obstacles"]] == [o["side"] for o in truth["obstacles"]]
    for seen, real in zip(review["obstacles"], truth["obstacles"], strict=True):
        assert seen["radius_m"] == pytest.approx(real["radius_m"], abs=0.15)
        assert seen["min_distance_m"] == pytest.approx(real["min_distance_m"], abs=0.15)
    assert [e["side"] for e in review["avoidance_episodes"]] == [
        e["side"] for e in truth["avoidance_episodes"]
    ]


@pytest.mark.unit
def test_writer_rotates_at_the_cap_and_keeps_the_backups(tmp_path: Path) -> None:
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    frame = bytes(mavlink.MAVLink_named_value_float_message(1, b"e1", 0.5).pack(encoder))
    clock = iter(float(1_700_000_000 + i) for i in range(10_000))
    writer = TlogWriter(tmp_path, max_bytes=4096, backups=2, clock=lambda: next(clock))
    for _ in range(1000):
        writer.write(frame)
    writer.close()
    path = tmp_path / "service.tlog"
    files = [path, rotated_path(path, 1), rotated_path(path, 2)]
    assert [f.name for f in files] == ["service.tlog", "service.1.tlog", "service.2.tlog"]
    assert not rotated_path(path, 3).exists()  # the oldest beyond the backups is gone
    assert writer.rotations > 2
    for f in files:
        assert f.stat().st_size <= 4096
        records = list(read_tlog(f))
        assert records
        assert all(r.msg.get_type() == "NAMED_VALUE_FLOAT" for r in records)
        assert all(math.isclose(r.t_s % 1.0, 0.0) for r in records)
    # Newest last: the live file holds the latest stamps.
    assert next(iter(read_tlog(files[0]))).t_s > next(iter(read_tlog(files[1]))).t_s


@pytest.mark.unit
def test_a_torn_last_record_ends_the_log(tmp_path: Path) -> None:
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    frame = bytes(mavlink.MAVLink_named_value_float_message(1, b"e1", 0.5).pack(encoder))
    writer = TlogWriter(tmp_path)
    for _ in range(3):
        writer.write(frame)
    writer.close()
    path = tmp_path / "service.tlog"
    path.write_bytes(path.read_bytes()[:-5])  # a crash in the middle of the third frame
    assert len(list(read_tlog(path))) == 2
