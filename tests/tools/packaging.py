"""What the wheel is built from (the packaging and deploy tests share one list of it)."""

from __future__ import annotations

import shutil
from pathlib import Path

from tests.tools.processes import REPO_ROOT

SOURCE_PARTS = ("pyproject.toml", "setup.py", "README.md", "LICENSE")
SOURCE_TREES = ("geoavoid_mav", "sitl", "configs")


def source_copy(into: Path) -> Path:
    """What the wheel is built from, copied so building never writes into the work tree."""
    src = into / "src"
    src.mkdir()
    for name in SOURCE_PARTS:
        shutil.copy(REPO_ROOT / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for tree in SOURCE_TREES:
        shutil.copytree(REPO_ROOT / tree, src / tree, ignore=ignore)
    return src
