"""Where the shipped configs are: in an installed wheel, or in the repository checkout.

``configs/`` at the top of the repository is the one source (service config, missions,
worlds, vehicles); the wheel installs it as the package data ``geoavoid_mav/configs``
(setup.py). :func:`configs_dir` finds whichever of the two this package runs from, so every
command works the same from a checkout, an editable install and a non-editable one.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent
#: an installed wheel: the package data next to the modules
INSTALLED_CONFIGS = _PACKAGE_DIR / "configs"
#: a checkout (or an editable install): configs/ beside the package
CHECKOUT_CONFIGS = _PACKAGE_DIR.parent / "configs"


def configs_dir() -> Path:
    """The shipped ``configs`` directory (the installed one first)."""
    if (INSTALLED_CONFIGS / "service.yaml").is_file():
        return INSTALLED_CONFIGS
    return CHECKOUT_CONFIGS


def config_file(relative: str) -> Path:
    """A shipped config by its path under ``configs/`` (``vehicles/quad_table1.yaml``)."""
    return configs_dir() / relative


__all__ = ["config_file", "configs_dir"]
