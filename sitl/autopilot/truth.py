"""The SITL's truth record (``geoavoid sitl --truth FILE``) and its reader.

Format (text, UTF-8, one row per control period, flushed as it goes):

- line 1: ``# geoavoid-truth 1 `` followed by one JSON object of metadata: ``autopilot``,
  ``control_rate_hz``, ``frame`` ("enu"), ``home`` {lat, lon, alt_m}, ``obstacles``
  [{id, radius_m, x_m, y_m, vx_mps, vy_mps}] (their state at t = 0, world-file order);
- line 2: the CSV header; then CSV rows. Floats are written with six decimals (micrometres,
  microradians; ``nan`` where there is no value), integers and names as they are, so two
  runs that fly the same flight write identical files.

Columns (paper frame ENU: x east, y north, z up; psi CCW from east; omega CCW positive):

======================  ==================================================================
``t_s``                 simulated seconds since SITL boot
``x_m y_m z_m``         true position, metres from home
``vx_mps vy_mps vz_mps``  true velocity
``phi_rad theta_rad psi_rad``  Euler angles of Eq. (1) (roll right-down, pitch nose-down)
``omega_rad_s``         true heading rate d psi / dt
``armed``               0 / 1
``mode``                the autopilot's own mode name (``GUIDED``, ``AUTO.LOITER``)
``phase``               ON_GROUND, TAKEOFF, IN_AIR, LANDING
``sp_time_ms``          time_boot_ms of the last accepted companion setpoint (-1: none yet)
``sp_vx_mps sp_vy_mps sp_vz_mps sp_omega_rad_s``  that setpoint, converted to ENU (NaN: none)
``command``             what the inner loops were asked to do (VelocityYawRate, PositionHold...)
``<id>_x_m <id>_y_m``   each obstacle's centre at ``t_s`` (they may move), per world obstacle
======================  ==================================================================
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.errors import ConfigError

MAGIC = "# geoavoid-truth 1 "

STATE_COLUMNS: tuple[str, ...] = (
    "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps",
    "phi_rad", "theta_rad", "psi_rad", "omega_rad_s",
)
FLAG_COLUMNS: tuple[str, ...] = ("armed", "mode", "phase")
SETPOINT_COLUMNS: tuple[str, ...] = (
    "sp_time_ms", "sp_vx_mps", "sp_vy_mps", "sp_vz_mps", "sp_omega_rad_s", "command",
)
TEXT_COLUMNS = frozenset({"mode", "phase", "command"})
INT_COLUMNS = frozenset({"armed", "sp_time_ms"})


def obstacle_columns(obstacle_ids: Sequence[str]) -> tuple[str, ...]:
    return tuple(c for oid in obstacle_ids for c in (f"{oid}_x_m", f"{oid}_y_m"))


class TruthWriter:
    """Writes the truth file; ``row`` takes the values in column order."""

    def __init__(self, path: str | Path, meta: dict[str, Any], obstacle_ids: Sequence[str],
                 *, flush_every: int = 50) -> None:
        self.path = Path(path)
        try:
            self._file: IO[str] = self.path.open("w", encoding="utf-8", newline="")
        except OSError as error:
            raise ConfigError(f"--truth {path}: cannot write ({error.strerror})") from error
        self.columns = STATE_COLUMNS + FLAG_COLUMNS + SETPOINT_COLUMNS + obstacle_columns(
            obstacle_ids
        )
        self._file.write(MAGIC + json.dumps(meta, sort_keys=True) + "\n")
        self._file.write(",".join(self.columns) + "\n")
        # one format for the whole row: ~3x cheaper than repr per float, and the writer runs
        # every control step
        self._format = ",".join(
            "%s" if c in TEXT_COLUMNS else "%d" if c in INT_COLUMNS else "%.6f"
            for c in self.columns
        ) + "\n"
        self._flush_every = flush_every
        self._pending = 0

    def row(self, values: Sequence[object]) -> None:
        """One row, values in column order (names for the text columns, ints for ``armed``
        and ``sp_time_ms``, floats for the rest)."""
        self._file.write(self._format % tuple(values))
        self._pending += 1
        if self._pending >= self._flush_every:
            self._file.flush()
            self._pending = 0

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()


@dataclass(frozen=True)
class Truth:
    """A read truth file: ``meta`` (the JSON of line 1) and one array per column.

    Numeric columns are float64 arrays of shape (n_rows,); ``mode``, ``phase`` and ``command``
    are tuples of str. ``obstacle_xy(id)`` gives an obstacle's track, shape (n_rows, 2).
    """

    meta: dict[str, Any]
    columns: dict[str, NDArray[np.float64]]
    text: dict[str, tuple[str, ...]]

    def __len__(self) -> int:
        return len(self.columns["t_s"])

    def obstacle_xy(self, obstacle_id: str) -> NDArray[np.float64]:
        return np.column_stack(
            (self.columns[f"{obstacle_id}_x_m"], self.columns[f"{obstacle_id}_y_m"])
        )


def read_truth(path: str | Path) -> Truth:
    """Read a truth file written by ``geoavoid sitl --truth`` (ConfigError when malformed).

    A last line cut short (the SITL killed while writing) is dropped, not an error.
    """
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines(keepends=True)
    except OSError as error:
        raise ConfigError(f"{path}: cannot read truth file ({error.strerror})") from error
    if not lines or not lines[0].startswith(MAGIC):
        raise ConfigError(f"{path}:1: not a geoavoid truth file (expected {MAGIC.strip()!r})")
    try:
        meta = json.loads(lines[0][len(MAGIC):])
    except json.JSONDecodeError as error:
        raise ConfigError(f"{path}:1: bad metadata JSON ({error.msg})") from error
    if len(lines) < 2:
        raise ConfigError(f"{path}:2: missing the CSV header")
    header = lines[1].strip().split(",")
    if tuple(header[: len(STATE_COLUMNS)]) != STATE_COLUMNS:
        raise ConfigError(f"{path}:2: header does not start with {','.join(STATE_COLUMNS)}")
    body = lines[2:]
    if body and not body[-1].endswith("\n"):
        body = body[:-1]
    rows = list(csv.reader(body))
    numeric: dict[str, list[float]] = {c: [] for c in header if c not in TEXT_COLUMNS}
    text: dict[str, list[str]] = {c: [] for c in header if c in TEXT_COLUMNS}
    for line_no, row in enumerate(rows, start=3):
        if len(row) != len(header):
            raise ConfigError(f"{path}:{line_no}: {len(row)} fields, header has {len(header)}")
        for name, value in zip(header, row, strict=True):
            if name in TEXT_COLUMNS:
                text[name].append(value)
                continue
            try:
                numeric[name].append(float(value))
            except ValueError:
                raise ConfigError(
                    f"{path}:{line_no}: column {name}: not a number: {value!r}"
                ) from None
    return Truth(
        meta=meta,
        columns={k: np.asarray(v, dtype=np.float64) for k, v in numeric.items()},
        text={k: tuple(v) for k, v in text.items()},
    )
