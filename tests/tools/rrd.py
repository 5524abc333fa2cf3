"""Read a rerun recording (.rrd) back with rerun's own reader."""

from __future__ import annotations

import re
from pathlib import Path

import rerun_bindings


def entity_rows(path: Path) -> dict[str, int]:
    reader = rerun_bindings.RrdReaderInternal(str(path))
    (entry,) = reader.store_entries()
    summary = reader.store(entry).summary()
    rows: dict[str, int] = {}
    for entity, count in re.findall(r"^(/\S+) rows=(\d+)", summary, re.M):
        rows[entity] = rows.get(entity, 0) + int(count)  # one summary line per chunk
    return rows
