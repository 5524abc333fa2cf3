"""The wheel: built from a copy of the work tree, installed (non-editable) into a fresh venv,
and every entry point run from it, away from the checkout.

Fast on purpose: the registry is slow, so the wheel is built with the main venv's setuptools
(``--no-build-isolation``) and installed with ``--no-deps``; the fresh venv sees the
dependencies (numpy, pymavlink, msgspec, pyyaml, pyserial) through a ``.pth`` file naming the
main venv's site-packages, *after* its own. So what the test checks is the wheel's own content
(modules, the shipped configs, the console script), not the dependency resolution.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import sysconfig
import time
import zipfile
from pathlib import Path

import pytest

from tests.tools.net import LOOPBACK, free_udp_ports
from tests.tools.packaging import source_copy
from tests.tools.processes import REPO_ROOT

pytestmark = [pytest.mark.integration, pytest.mark.slow]

def _clean_env() -> dict[str, str]:
    return {
        k: v for k, v in os.environ.items()
        if k not in ("PYTHONPATH", "JOURNAL_STREAM", "GEOAVOID_CONFIG", "VIRTUAL_ENV")
    }


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv with the wheel installed; returns its bin directory."""
    root = tmp_path_factory.mktemp("wheel")
    env = _clean_env()
    src = source_copy(root)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(root / "dist"), str(src)],
        check=True, cwd=root, env=env, timeout=300, capture_output=True,
    )
    (wheel,) = (root / "dist").glob("geoavoid_mav-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for shipped in ("geoavoid_mav/configs/service.yaml",
                    "geoavoid_mav/configs/vehicles/quad_table1.yaml",
                    "geoavoid_mav/configs/missions/paper_example1.yaml",
                    "geoavoid_mav/configs/worlds/paper_example1.yaml"):
        assert shipped in names, shipped
    assert any(n.endswith(".dist-info/LICENSE") for n in names)
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=120, env=env)
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install",
         "--no-deps", "-q", str(wheel)],
        check=True, env=env, timeout=300, capture_output=True,
    )
    site = subprocess.run(
        [str(venv / "bin" / "python"), "-c",
         "import sysconfig; print(sysconfig.get_path('purelib'))"],
        check=True, capture_output=True, text=True, env=env, timeout=60,
    ).stdout.strip()
    # The dependencies from the main venv, after the wheel's own site-packages.
    Path(site, "zz_main_venv_deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    meta = subprocess.run(
        [str(venv / "bin" / "python"), "-c",
         "import importlib.metadata as m; print(m.requires('geoavoid-mav'))"],
        check=True, capture_output=True, text=True, env=env, timeout=60,
    ).stdout
    assert "pyserial" in meta  # serial links work after the documented install
    return venv / "bin"


def _geoavoid(bin_dir: Path, *args: str, cwd: Path, env: dict[str, str] | None = None,
              timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(bin_dir / "geoavoid"), *args], capture_output=True, text=True, cwd=cwd,
        env=env or _clean_env(), timeout=timeout_s, check=False,
    )


def test_the_installed_package_is_the_wheel_not_the_checkout(installed: Path,
                                                              tmp_path: Path) -> None:
    where = subprocess.run(
        [str(installed / "python"), "-c",
         "import geoavoid_mav, sitl, serial; from geoavoid_mav.resources import configs_dir; "
         "print(geoavoid_mav.__file__); print(sitl.__file__); print(configs_dir())"],
        capture_output=True, text=True, cwd=tmp_path, env=_clean_env(), timeout=60, check=True,
    ).stdout.split()
    venv = str(installed.parent)
    assert all(path.startswith(venv) for path in where), where
    assert str(REPO_ROOT) not in " ".join(where)


def test_sim_kinematic_runs_from_the_wheel_with_the_shipped_files(installed: Path,
                                                                  tmp_path: Path) -> None:
    configs = Path(subprocess.run(
        [str(installed / "python"), "-c",
         "from geoavoid_mav.resources import configs_dir; print(configs_dir())"],
        capture_output=True, text=True, cwd=tmp_path, env=_clean_env(), timeout=60, check=True,
    ).stdout.strip())
    done = _geoavoid(
        installed, "sim", str(configs / "missions/paper_example1.yaml"),
        "--world", str(configs / "worlds/paper_example1.yaml"), "--model", "kinematic",
        "--out", str(tmp_path / "out"), cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["success"]
    assert [o["id"] for o in summary["obstacles"]] == ["O1", "O2"]
    demo = _geoavoid(installed, "demo", "--model", "kinematic", cwd=tmp_path)
    assert demo.returncode == 0, demo.stderr  # finds the paper's example as shipped


def test_sitl_and_serve_run_from_the_wheel(installed: Path, tmp_path: Path) -> None:
    ground, onboard = free_udp_ports(2)
    sitl = _geoavoid(
        installed, "sitl", "--duration", "1", "--speedup", "5",
        "--out", f"udpout:{LOOPBACK}:{ground}", "--out", f"udpout:{LOOPBACK}:{onboard}",
        cwd=tmp_path,
    )
    assert sitl.returncode == 0, sitl.stderr  # the default vehicle file came with the wheel
    for env_config, expected in ((None, "(packaged default)"),
                                 (str(tmp_path / "mine.yaml"), "($GEOAVOID_CONFIG)")):
        env = _clean_env()
        if env_config is not None:
            Path(env_config).write_text("guidance_rate_hz: 25.0\n")
            env["GEOAVOID_CONFIG"] = env_config
        proc = subprocess.Popen(
            [str(installed / "geoavoid"), "serve", "--connect", f"udpin:{LOOPBACK}:{onboard}",
             "--log-dir", str(tmp_path / "logs")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env,
        )
        try:
            deadline = time.monotonic() + 60.0
            while not (tmp_path / "logs" / "service.tlog").exists():
                assert time.monotonic() < deadline, "serve did not start"
                assert proc.poll() is None, proc.communicate()
                time.sleep(0.05)
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 0, err
        config_line = next(ln for ln in err.splitlines() if "geoavoid serve: config " in ln)
        assert config_line.endswith(expected), config_line
        if env_config is None:
            assert "/geoavoid_mav/configs/service.yaml" in config_line
            assert str(installed.parent) in config_line
        assert "geoavoid serve: stats " in out
        (tmp_path / "logs" / "service.tlog").unlink()
