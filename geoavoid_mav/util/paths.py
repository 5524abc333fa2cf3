"""Checks of output paths before any work starts (a flight, a transfer, a campaign).

An output that cannot be written must fail at once with exit 2 and one line naming the flag
and the reason, not as a traceback after the work is done (and lost). Writability is probed by
creating and removing a file, because permission bits do not tell (root, read-only mounts,
/sys); the probe leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from geoavoid_mav.errors import ConfigError


def _nearest_existing(path: Path) -> Path:
    current = path
    while not current.exists() and current != current.parent:
        current = current.parent
    return current


def _probe(directory: Path, what: str) -> None:
    try:
        handle, name = tempfile.mkstemp(prefix=".geoavoid-probe-", dir=directory)
    except OSError as error:
        raise ConfigError(f"{what}: {directory}: not writable ({error.strerror})") from None
    os.close(handle)
    with contextlib.suppress(OSError):
        os.unlink(name)


def check_output_dir(path: str | Path, what: str, *, create: bool = False) -> Path:
    """``path`` is (or can become) a writable directory; with ``create`` it is made now.
    ConfigError naming ``what`` (the flag and its value) otherwise."""
    target = Path(path)
    if target.exists() and not target.is_dir():
        raise ConfigError(f"{what}: {target}: not a directory")
    base = _nearest_existing(target)
    if not base.is_dir():
        raise ConfigError(f"{what}: {base}: not a directory")
    _probe(base, what)
    if create:
        try:
            target.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise ConfigError(f"{what}: {target}: cannot create ({error.strerror})") from None
    return target


def check_output_file(path: str | Path, what: str) -> Path:
    """``path`` can be written as a file (its directory exists and is writable, it is not a
    directory); ConfigError naming ``what`` otherwise. Nothing is created."""
    target = Path(path)
    if target.is_dir():
        raise ConfigError(f"{what}: {target}: is a directory, expected a file")
    parent = target.parent
    if not parent.is_dir():
        reason = "not a directory" if parent.exists() else "no such directory"
        base = _nearest_existing(parent)
        if parent.exists() or not base.is_dir():
            raise ConfigError(f"{what}: {base if not base.is_dir() else parent}: {reason}")
        raise ConfigError(f"{what}: {parent}: {reason}")
    _probe(parent, what)
    return target


__all__ = ["check_output_dir", "check_output_file"]
