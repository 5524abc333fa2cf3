"""Fixtures every test module may use, and the rule that every test chooses its tier.

Shared helpers live in tests/tools/ (imported by name); fixtures shared by more than one test
module live here, so no test module imports another.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.tools.rig import Rig


@pytest.fixture
def rig_factory(tmp_path: Path) -> Iterator[Callable[..., Rig]]:
    """Make :class:`~tests.tools.rig.Rig` s (SITL + service + ground tool) in ``tmp_path``; stop
    every process a test leaves running, however it ends."""
    rigs: list[Rig] = []

    def make(autopilot: str, world: Path, **kwargs: Any) -> Rig:
        rig = Rig(tmp_path, autopilot, world, **kwargs)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.service.stop()
        rig.sitl.stop()
        rig.ground.close()
