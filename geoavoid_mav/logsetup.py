"""Logging of the ``geoavoid`` processes: one stderr handler, journald priorities, rate limits.

Every module logs through :func:`logging.getLogger` under ``geoavoid`` (``geoavoid.serve``,
``geoavoid.sitl``, ``geoavoid.cli`` ...); :func:`configure` (called once by the console
script with ``--log-level``) installs the one handler:

- on a terminal or in a file: ``2026-12-18 13:40:00,123 WARNING geoavoid serve: STOPPED
  (position stale)``;
- under systemd (``JOURNAL_STREAM`` set, the unit's stderr is the journal): ``<4>geoavoid
  serve: STOPPED (position stale)``. journald reads the ``<N>`` prefix as the syslog priority
  (sd-daemon(3)), so ``journalctl -u geoavoid-mav -p warning`` shows the failsafes; the
  journal stamps the time itself.

Warnings that can repeat (a refused start, dropped input during a flood) pass a
:class:`RateLimit` filter: the first of each message template goes out, then at most one per
``period_s``, carrying how many were held back, so a fault storm cannot flood the journal.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable
from typing import TextIO

#: the root of the project's loggers
ROOT_LOGGER = "geoavoid"
LEVELS: tuple[str, ...] = ("debug", "info", "warning", "error", "critical")
DEFAULT_LEVEL = "info"
#: syslog priorities of the logging levels (sd-daemon(3): <3> error, <4> warning, <6> info)
SYSLOG_PRIORITY: dict[int, int] = {
    logging.CRITICAL: 2,
    logging.ERROR: 3,
    logging.WARNING: 4,
    logging.INFO: 6,
    logging.DEBUG: 7,
}
RATE_LIMIT_PERIOD_S = 10.0
#: ``extra`` key of a record whose caller paces it already (the rate limit lets it through)
PACED = "geoavoid_paced"
#: templates remembered by the rate limit; beyond this the oldest are forgotten (bounded memory)
RATE_LIMIT_KEYS_MAX = 256


def get_logger(name: str) -> logging.Logger:
    """The project logger ``geoavoid.NAME`` (shown as ``geoavoid NAME:``)."""
    return logging.getLogger(f"{ROOT_LOGGER}.{name}")


def syslog_priority(levelno: int) -> int:
    """The syslog priority journald should give a record of ``levelno``."""
    for level in sorted(SYSLOG_PRIORITY, reverse=True):
        if levelno >= level:
            return SYSLOG_PRIORITY[level]
    return SYSLOG_PRIORITY[logging.DEBUG]


def under_journal(environ: dict[str, str] | None = None) -> bool:
    """True when stderr goes to the systemd journal (systemd sets JOURNAL_STREAM then)."""
    env = os.environ if environ is None else environ
    return bool(env.get("JOURNAL_STREAM"))


class ProjectFormatter(logging.Formatter):
    """``geoavoid serve: text`` with a time and level, or with a ``<N>`` journald prefix."""

    def __init__(self, journal: bool) -> None:
        super().__init__()
        self.journal = journal

    def format(self, record: logging.LogRecord) -> str:
        who = record.name.replace(".", " ", 1)  # geoavoid.serve -> "geoavoid serve"
        text = f"{who}: {record.getMessage()}"
        if record.exc_info and record.levelno >= logging.ERROR:
            text += " (" + str(record.exc_info[1]) + ")"  # one line: never a traceback
        if self.journal:
            # One journal entry per line: a newline would split the record.
            return f"<{syslog_priority(record.levelno)}>" + text.replace("\n", " ")
        stamp = self.formatTime(record)
        return f"{stamp} {record.levelname} {text}"


class RateLimit(logging.Filter):
    """At most one WARNING record per message template and ``period_s``.

    The clock is monotonic wall time (an operator reads the journal in real time). A record
    let through after others were held carries ``(N similar suppressed)``.
    """

    def __init__(
        self, period_s: float = RATE_LIMIT_PERIOD_S, clock: Callable[[], float] = time.monotonic
    ) -> None:
        super().__init__()
        self.period_s = period_s
        self._clock = clock
        self._last: dict[tuple[str, str], float] = {}
        self._held: dict[tuple[str, str], int] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno != logging.WARNING or getattr(record, PACED, False):
            # Errors and critical events (failsafes, a lost link) always go; so do lines their
            # caller already paces (extra={PACED: True}: the periodic rx-dropped counts).
            return True
        key = (record.name, str(record.msg))
        now = self._clock()
        last = self._last.get(key)
        if last is not None and now - last < self.period_s:
            self._held[key] = self._held.get(key, 0) + 1
            return False
        if last is None and len(self._last) >= RATE_LIMIT_KEYS_MAX:
            oldest = min(self._last, key=self._last.__getitem__)
            del self._last[oldest]
            self._held.pop(oldest, None)
        self._last[key] = now
        held = self._held.pop(key, 0)
        if held:
            record.msg = f"{record.msg} ({held} similar suppressed)"
        return True


_HANDLER_ATTR = "_geoavoid_handler"


def configure(level: str = DEFAULT_LEVEL, stream: TextIO | None = None) -> logging.Handler:
    """Install (or replace) the project's one handler on the ``geoavoid`` logger."""
    if level not in LEVELS:
        raise ValueError(f"log level {level!r}: expected one of {', '.join(LEVELS)}")
    root = logging.getLogger(ROOT_LOGGER)
    for handler in list(root.handlers):
        if getattr(handler, _HANDLER_ATTR, False):
            root.removeHandler(handler)
    handler = logging.StreamHandler(stream if stream is not None else sys.stderr)
    handler.setFormatter(ProjectFormatter(journal=under_journal()))
    handler.addFilter(RateLimit())
    setattr(handler, _HANDLER_ATTR, True)
    root.addHandler(handler)
    root.setLevel(level.upper())
    root.propagate = False
    return handler


__all__ = [
    "DEFAULT_LEVEL", "LEVELS", "PACED", "ROOT_LOGGER", "ProjectFormatter", "RateLimit", "configure",
    "get_logger", "syslog_priority", "under_journal",
]
