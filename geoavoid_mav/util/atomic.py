"""Atomic file replacement: a reader (or the next start after a crash) sees the old complete
file or the new complete file, never a torn one.

The recipe (POSIX): write a temporary file in the *same directory* (so the rename cannot cross
a file system), ``fsync`` it (its data is on disk before its name is), ``os.replace`` it over
the target (rename(2) is atomic), then ``fsync`` the directory (the rename itself survives a
power cut). A writer killed at any instant leaves at most a stray ``.NAME.*.tmp`` file, which
:func:`remove_stale_temporaries` (run by the owner at start, when no writer is running)
deletes.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

TMP_SUFFIX = ".tmp"


def _fsync_dir(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def remove_stale_temporaries(path: Path) -> int:
    """Delete temporaries a killed writer of ``path`` left behind; returns how many."""
    removed = 0
    for stray in path.parent.glob(f".{path.name}.*{TMP_SUFFIX}"):
        with contextlib.suppress(FileNotFoundError):
            stray.unlink()
            removed += 1
    return removed


def write_bytes_atomic(path: str | Path, data: bytes, *, mode: int = 0o644) -> Path:
    """Replace ``path`` with ``data`` atomically and durably (module docstring)."""
    target = Path(path)
    directory = target.parent
    directory.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=TMP_SUFFIX, dir=directory)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    _fsync_dir(directory)
    return target


def write_text_atomic(path: str | Path, text: str, *, mode: int = 0o644) -> Path:
    """:func:`write_bytes_atomic` of UTF-8 text."""
    return write_bytes_atomic(path, text.encode("utf-8"), mode=mode)
