"""Subprocesses for tests: started with a deadline, their output collected line by line, and
always stopped (SIGTERM, then SIGKILL) so a failing test never leaves one behind."""

from __future__ import annotations

import contextlib
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


class Process:
    """A running child process whose stdout+stderr lines are collected by a reader thread.

    ``wait_for(pattern, timeout_s)`` returns the first new line matching ``pattern`` (a regular
    expression) or raises AssertionError with the tail of the output.
    """

    def __init__(
        self,
        argv: Sequence[str],
        *,
        cwd: Path | None = None,
        env: dict[str, str] | None = None,
        stdin: bool = False,
    ) -> None:
        self.argv = list(argv)
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self.proc = subprocess.Popen(
            self.argv,
            cwd=cwd,
            env=env,
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,  # its own process group: stop() reaches its children too
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def write(self, line: str) -> None:
        """Send one line to the child's stdin."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def wait_for(self, pattern: str, timeout_s: float) -> re.Match[str]:
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(
                    f"no line matching {pattern!r} within {timeout_s} s from {self.argv[:3]}; "
                    f"last output:\n" + "\n".join(self.lines[-30:])
                )
            try:
                line = self._queue.get(timeout=min(remaining, 0.2))
            except queue.Empty:
                continue
            if line is None:
                self._queue.put(None)  # keep reporting EOF to later waits
                raise AssertionError(
                    f"{self.argv[:3]} exited (rc={self.proc.poll()}) before {pattern!r}; "
                    f"output:\n" + "\n".join(self.lines[-30:])
                )
            self.lines.append(line)
            match = regex.search(line)
            if match:
                return match

    def drain(self) -> list[str]:
        """Collect the lines already printed (without waiting) and return all lines so far."""
        while True:
            try:
                line = self._queue.get_nowait()
            except queue.Empty:
                return self.lines
            if line is None:
                self._queue.put(None)
                return self.lines
            self.lines.append(line)

    def stop(self, timeout_s: float = 5.0) -> int:
        """SIGTERM the process group, SIGKILL it after ``timeout_s``; return the exit code."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=timeout_s)
        if self.proc.stdin is not None:
            with contextlib.suppress(BrokenPipeError):
                self.proc.stdin.close()
        self._reader.join(timeout=1.0)
        self.drain()
        return int(self.proc.returncode)

    def __enter__(self) -> Process:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def geoavoid(*args: str, cwd: Path | None = None, stdin: bool = False) -> Process:
    """``geoavoid ARGS...`` run as ``python -m geoavoid_mav`` with this interpreter."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO_ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    return Process([sys.executable, "-m", "geoavoid_mav", *args], cwd=cwd, env=env, stdin=stdin)


FINISH_TIMEOUT_S = 600.0  # generous: a whole flight on a shared, loaded machine


def popen_geoavoid(*args: str, cwd: Path) -> subprocess.Popen[str]:
    """``geoavoid ARGS...`` with stdout and stderr piped apart, for a test that reads them
    whole after the exit (:func:`finish`) rather than line by line (:func:`geoavoid`)."""
    return subprocess.Popen(
        [sys.executable, "-m", "geoavoid_mav", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
    )


def finish(process: subprocess.Popen[str]) -> tuple[int, str, str]:
    """Wait for ``process`` (at most :data:`FINISH_TIMEOUT_S`): its code, stdout and stderr."""
    out, err = process.communicate(timeout=FINISH_TIMEOUT_S)
    return process.returncode, out, err
