"""The project's own configuration files the tests fly with (configs/ of the repository)."""

from __future__ import annotations

from tests.tools.processes import REPO_ROOT

CONFIGS = REPO_ROOT / "configs"
WORLD1 = CONFIGS / "worlds" / "paper_example1.yaml"
MISSION1 = CONFIGS / "missions" / "paper_example1.yaml"
