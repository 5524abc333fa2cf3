"""The service's persistent state: the GA_* parameters a ground tool set at run time.

A PARAM_SET that the service accepts is written at once to ``STATE_DIR/params.json`` with
:func:`geoavoid_mav.util.atomic.write_text_atomic` (temporary file in the same directory,
fsync, rename, fsync of the directory), so a crash, SIGKILL or power cut at any instant leaves
the previous complete file or the new one. At start the file is read back over the config's
defaults (``configs/service.yaml``'s ``guidance`` block), so a gain tuned from QGroundControl
or ``geoavoid mission upload`` survives a restart, as autopilot parameters do.

The file holds only the parameters set at run time (by MAVLink name)::

    {"format": "geoavoid-params", "version": 1, "params": {"GA_K2": 0.8}}

A file that cannot be used (not JSON, another format, a name the service does not know, a
value out of range) does not stop the service: each problem is reported once on stderr naming
the file and the key, and that entry is ignored (the config's default stays in force). The
mission itself is not state of the service: it lives on the autopilot and is downloaded at
each MISSION_START.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Mapping
from pathlib import Path

from geoavoid_mav.service.params import ParamStore
from geoavoid_mav.util.atomic import remove_stale_temporaries, write_text_atomic

PARAMS_FILE = "params.json"
FORMAT = "geoavoid-params"
VERSION = 1


def _warn(text: str) -> None:
    print(f"geoavoid serve: {text}", file=sys.stderr, flush=True)


def read_param_state(path: Path, warn: Callable[[str], None] = _warn) -> dict[str, float]:
    """The ``params`` of a state file ({} when it is missing or unusable, with a warning)."""
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        warn(f"{path}: not a parameter state file ({error}); ignored")
        return {}
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        warn(f"{path}: format: expected {FORMAT!r}; ignored")
        return {}
    if data.get("version") != VERSION:
        warn(f"{path}: version: expected {VERSION}, got {data.get('version')!r}; ignored")
        return {}
    params = data.get("params")
    if not isinstance(params, dict):
        warn(f"{path}: params: expected a mapping; ignored")
        return {}
    out: dict[str, float] = {}
    for name, value in params.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            warn(f"{path}: params.{name}: expected a number, got {value!r}; ignored")
            continue
        out[str(name)] = float(value)
    return out


def param_state_text(params: Mapping[str, float]) -> str:
    """The file's text for these parameters (sorted, so equal states are equal bytes)."""
    body = {"format": FORMAT, "version": VERSION, "params": dict(sorted(params.items()))}
    return json.dumps(body, indent=2) + "\n"


class PersistentParamStore(ParamStore):
    """A :class:`ParamStore` that loads ``STATE_DIR/params.json`` at start and writes it
    atomically after each accepted set (module docstring)."""

    def __init__(
        self,
        overrides: Mapping[str, float] | None,
        state_dir: str | Path,
        warn: Callable[[str], None] = _warn,
    ) -> None:
        super().__init__(overrides)
        self.path = Path(state_dir) / PARAMS_FILE
        self._warn = warn
        self._saved: dict[str, float] = {}
        remove_stale_temporaries(self.path)
        for name, value in read_param_state(self.path, warn).items():
            reason = super().set(name, value)
            if reason:
                warn(f"{self.path}: params.{reason}; ignored")
                self.sets_refused -= 1  # a stored value is not a refused PARAM_SET
                continue
            self.sets_accepted -= 1  # restoring is not a PARAM_SET either
            self._saved[name] = value
        self.restored = dict(self._saved)

    def set(self, name: str, value: float) -> str:
        """Set one parameter; when accepted, persist it before answering (atomic write)."""
        reason = super().set(name, value)
        if not reason:
            self._saved[name] = float(value)
            try:
                write_text_atomic(self.path, param_state_text(self._saved))
            except OSError as error:
                # The set is in force; only its persistence failed (a full or read-only disk).
                self._warn(f"{self.path}: could not save {name} ({error})")
        return reason
