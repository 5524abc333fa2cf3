"""The rules of the test suite itself: no test module imports another, every test module is
tiered, and pytest refuses a test without a tier (the hook of tests/conftest.py)."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import MODULE_TIERS, SLOW, TEST_TIERS, TIERS
from tests.tools.processes import REPO_ROOT

TESTS = REPO_ROOT / "tests"


def _imported_modules(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return names


@pytest.mark.unit
def test_no_test_module_imports_another() -> None:
    """Shared code lives in tests/tools or in conftest fixtures, never in a test module."""
    offenders = {
        path.name: sorted(n for n in _imported_modules(path) if n.startswith("tests.test_"))
        for path in sorted([*TESTS.glob("test_*.py"), *TESTS.glob("tools/*.py")])
    }
    assert {name: found for name, found in offenders.items() if found} == {}


@pytest.mark.unit
def test_the_tier_tables_name_existing_tests_and_tiers() -> None:
    """A renamed or deleted module or test must leave the tables too (else they rot)."""
    for module, tier in MODULE_TIERS.items():
        assert (TESTS / module).is_file(), module
        assert tier in TIERS, (module, tier)
    for entry in [*TEST_TIERS, *SLOW]:
        module, _, function = entry.partition("::")
        assert (TESTS / module).is_file(), entry
        if function:
            assert f"def {function}(" in (TESTS / module).read_text(encoding="utf-8"), entry
    for entry, tier in TEST_TIERS.items():
        assert tier in TIERS, entry
        assert tier != MODULE_TIERS[entry.partition("::")[0]], f"{entry}: same as its module"


@pytest.mark.integration  # runs pytest as a subprocess
def test_collection_fails_for_a_test_without_a_tier(tmp_path: Path) -> None:
    suite = tmp_path / "tests"
    shutil.copytree(TESTS / "tools", suite / "tools")
    shutil.copy(TESTS / "conftest.py", suite / "conftest.py")
    (suite / "__init__.py").write_text("")
    (suite / "test_untiered.py").write_text("def test_nothing_chosen():\n    pass\n")
    (suite / "test_twice.py").write_text(
        "import pytest\npytestmark = [pytest.mark.unit]\n\n"
        "@pytest.mark.flight\ndef test_two_tiers():\n    pass\n"
    )
    (suite / "test_tiered.py").write_text(
        "import pytest\npytestmark = [pytest.mark.unit]\n\ndef test_chosen():\n    pass\n"
    )
    argv = [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
            "--rootdir", str(tmp_path), "-c", str(REPO_ROOT / "pyproject.toml"), str(suite)]
    done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          check=False)
    out = done.stdout + done.stderr
    assert done.returncode == 4, out  # pytest's usage error
    assert "test_untiered.py::test_nothing_chosen: no tier" in out
    assert "test_twice.py::test_two_tiers: ['flight', 'unit']" in out
    assert "test_tiered.py::test_chosen:" not in out  # listed as collected, not refused
    (suite / "test_untiered.py").unlink()
    (suite / "test_twice.py").unlink()
    done = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          check=False)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.unit
def test_a_unit_test_cannot_open_a_socket_or_start_a_process() -> None:
    import socket  # noqa: PLC0415 - the guard patches the class, not the module

    with pytest.raises(AssertionError, match="mark it integration"):
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with pytest.raises(AssertionError, match="mark it integration"):
        subprocess.run([sys.executable, "-c", "pass"], check=False)
