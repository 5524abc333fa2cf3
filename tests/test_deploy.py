"""The systemd deployment: unit hardening score, unit verification, install.sh into a temp root."""

from __future__ import annotations

import os
import re
import stat
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
UNIT = REPO / "deploy" / "geoavoid-mav.service"
INSTALL = REPO / "deploy" / "install.sh"


def _directives(text: str) -> dict[str, list[str]]:
    """Unit file key -> values in order (systemd allows a key many times)."""
    out: dict[str, list[str]] = {}
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";", "[")):
            continue
        key, _, value = line.partition("=")
        out.setdefault(key.strip(), []).append(value.strip())
    return out


def test_unit_declares_what_the_service_needs() -> None:
    d = _directives(UNIT.read_text())
    assert d["Type"] == ["notify"]
    assert d["ExecStart"] == [
        "/opt/geoavoid/venv/bin/geoavoid serve --config /etc/geoavoid/service.yaml"
        " --log-dir /var/log/geoavoid"
    ]
    assert d["Restart"] == ["on-failure"]
    assert float(d["WatchdogSec"][0]) > 0
    assert d["NotifyAccess"] == ["main"]
    assert d["User"] == ["geoavoid"]
    assert d["StateDirectory"] == ["geoavoid"]
    assert d["ConfigurationDirectory"] == ["geoavoid"]
    assert d["LogsDirectory"] == ["geoavoid"]  # the flight records' --log-dir
    assert d["SupplementaryGroups"] == ["dialout"]
    assert set(d["RestrictAddressFamilies"][0].split()) == {"AF_INET", "AF_INET6", "AF_UNIX"}
    assert sorted(d["DeviceAllow"]) == sorted(
        ["char-ttyUSB rw", "char-ttyAMA rw", "char-ttyACM rw", "char-ttyS rw"]
    )
    assert d["ProtectSystem"] == ["strict"]
    assert d["ReadWritePaths"] == ["/var/lib/geoavoid /var/log/geoavoid"]


def _security_score(unit: Path) -> tuple[float, str]:
    result = subprocess.run(
        ["systemd-analyze", "security", "--offline=yes", "--no-pager", str(unit)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    text = result.stdout + result.stderr
    match = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", text)
    assert match, text
    return float(match.group(1)), text


def test_security_exposure_is_at_most_2() -> None:
    score, text = _security_score(UNIT)
    assert score <= 2.0, text  # measured 1.4
    # The same bound through systemd-analyze's own gate (threshold in tenths).
    gate = subprocess.run(
        ["systemd-analyze", "security", "--offline=yes", "--threshold=20", str(UNIT)],
        capture_output=True,
        timeout=120,
        check=False,
    )
    assert gate.returncode == 0


def test_security_score_would_catch_a_weakened_unit(tmp_path: Path) -> None:
    weak = tmp_path / "geoavoid-mav.service"
    kept = [
        line
        for line in UNIT.read_text().splitlines()
        if not line.startswith(("Protect", "Restrict", "SystemCall", "Private", "Capability"))
    ]
    weak.write_text("\n".join(kept) + "\n")
    score, _ = _security_score(weak)
    assert score > 2.0


def _verifiable_copy(tmp_path: Path) -> Path:
    """The unit with ExecStart on an executable that exists here (verify checks it exists)."""
    unit = tmp_path / "geoavoid-mav.service"
    exe = Path(sys.executable).with_name("geoavoid")
    assert exe.exists(), exe
    unit.write_text(UNIT.read_text().replace("/opt/geoavoid/venv/bin/geoavoid", str(exe)))
    return unit


def test_systemd_analyze_verify_is_clean(tmp_path: Path) -> None:
    result = subprocess.run(
        ["systemd-analyze", "verify", str(_verifiable_copy(tmp_path))],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.strip() == ""
    assert "geoavoid-mav" not in result.stderr, result.stderr
    # And verify does catch a broken unit: a misspelt directive.
    broken = tmp_path / "broken" / "geoavoid-mav.service"
    broken.parent.mkdir()
    broken.write_text(_verifiable_copy(tmp_path).read_text().replace("Restart=", "Restrat="))
    bad = subprocess.run(
        ["systemd-analyze", "verify", str(broken)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert "Restrat" in bad.stderr


def _source_copy(tmp_path: Path) -> Path:
    """What pip installs, copied so building never writes into the shared work tree."""
    from tests.tools.packaging import source_copy  # noqa: PLC0415 - one list of what ships

    return source_copy(tmp_path)


def _install(root: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("DESTDIR", "PYTHONPATH")}
    command = [
        "bash", str(INSTALL), "--destdir", str(root), "--prefix", "/opt/geo-test",
        "--python", sys.executable, *extra,
    ]
    return subprocess.run(command, capture_output=True, text=True, env=env, timeout=600,
                          check=False)


def test_install_into_a_temporary_root_is_complete_and_idempotent(tmp_path: Path) -> None:
    root = tmp_path / "root"
    env = {k: v for k, v in os.environ.items() if k not in ("DESTDIR", "PYTHONPATH")}
    command = [
        "bash",
        str(INSTALL),
        "--destdir",
        str(root),
        "--prefix",
        "/opt/geo-test",
        "--python",
        sys.executable,
        "--source",
        str(_source_copy(tmp_path)),
        # Dependencies are not the layout's concern (and would be a long download).
        "--pip-args",
        "--no-deps",
    ]
    passwd_before = Path("/etc/passwd").read_text()
    first = subprocess.run(
        command, capture_output=True, text=True, env=env, timeout=600, check=False
    )
    assert first.returncode == 0, first.stdout + first.stderr
    assert "not creating the geoavoid user, not calling systemctl" in first.stdout
    assert Path("/etc/passwd").read_text() == passwd_before

    venv = root / "opt/geo-test/venv"
    assert os.access(venv / "bin/geoavoid", os.X_OK)
    where = subprocess.run(
        [str(venv / "bin/python"), "-c", "import geoavoid_mav; print(geoavoid_mav.__file__)"],
        cwd=tmp_path,  # not the work tree, whose package would shadow the installed one
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout.strip()
    assert where.startswith(str(venv)), where  # a real install, not the work tree
    config = root / "etc/geoavoid/service.yaml"
    # The packaged config, except that a vehicle does not lockstep (the telemetry budget).
    shipped_config = (REPO / "configs/service.yaml").read_text()
    assert "\nlockstep_answer: true" in shipped_config
    assert config.read_text() == shipped_config.replace(
        "\nlockstep_answer: true", "\nlockstep_answer: false"
    )
    for directory in ("var/lib/geoavoid", "var/log/geoavoid"):
        state = root / directory
        assert state.is_dir()
        assert stat.S_IMODE(state.stat().st_mode) == 0o750
    unit = root / "etc/systemd/system/geoavoid-mav.service"
    shipped = UNIT.read_text().replace("/opt/geoavoid/", "/opt/geo-test/")
    assert unit.read_text() == shipped  # ExecStart and Documentation follow --prefix
    assert _directives(unit.read_text())["ExecStart"] == [
        "/opt/geo-test/venv/bin/geoavoid serve --config /etc/geoavoid/service.yaml"
        " --log-dir /var/log/geoavoid"
    ]
    assert (root / "opt/geo-test/share/doc/deploy.md").exists()

    # Second run: the operator's configuration survives, the rest is laid again.
    config.write_text("connect: udpin:0.0.0.0:14541\n")
    unit.unlink()
    second = subprocess.run(
        command, capture_output=True, text=True, env=env, timeout=600, check=False
    )
    assert second.returncode == 0, second.stdout + second.stderr
    assert "kept existing" in second.stdout
    assert config.read_text() == "connect: udpin:0.0.0.0:14541\n"
    assert unit.read_text() == shipped

    # Uninstall: the unit and the prefix go; configuration, state and logs stay ...
    (root / "var/log/geoavoid/service.tlog").write_bytes(b"")
    removed = _install(root, "--uninstall")
    assert removed.returncode == 0, removed.stdout + removed.stderr
    assert not unit.exists()
    assert not (root / "opt/geo-test").exists()
    assert config.read_text() == "connect: udpin:0.0.0.0:14541\n"
    assert (root / "var/log/geoavoid/service.tlog").exists()
    assert (root / "var/lib/geoavoid").is_dir()
    # ... unless purged.
    purged = _install(root, "--uninstall", "--purge")
    assert purged.returncode == 0, purged.stdout + purged.stderr
    for gone in ("etc/geoavoid", "var/lib/geoavoid", "var/log/geoavoid"):
        assert not (root / gone).exists(), gone
    assert Path("/etc/passwd").read_text() == passwd_before


def test_install_rejects_bad_options_with_exit_2(tmp_path: Path) -> None:
    for args, word in (
        (["--prefix", "relative"], "--prefix"),
        (["--frobnicate"], "--frobnicate"),
        (["--source", str(tmp_path / "missing")], "--source"),
        (["--purge"], "--purge"),
    ):
        result = subprocess.run(
            ["bash", str(INSTALL), "--destdir", str(tmp_path / "r"), *args],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert result.returncode == 2, result.stderr
        assert word in result.stderr
    assert not (tmp_path / "r").exists()
