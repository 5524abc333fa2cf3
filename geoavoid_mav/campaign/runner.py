"""Fly campaign scenarios on the batch simulator, in parallel chunks, and judge each outcome.

Each chunk is one :func:`geoavoid_mav.sim.batch.run_batch` over many vehicles (vectorisation
is where the speed is); chunks go to ``jobs`` worker processes. A scenario's result does not
depend on its chunk: its seed is its own, the batch simulator draws its range noise, dropout
and gusts from streams seeded by that seed alone (``sitl.dynamics.wind.VehicleStreams``), and
it ends each vehicle's record at its own stop or time limit.

Outcome rules (the summary is the shared scorer's, geoavoid_mav.sim.batch -> score_flight):

- ``collision``: summary ``collided``.
- ``success``: summary ``success`` (stopped within 0.2 m of T, no collision, inside the limit).
- ``safe_stop``: the guidance stopped (BLOCKED) without collision and without reaching T.
- ``timeout``: the time limit ran out (no stop), or T was reached after it.
- ``not_reached``: the guidance declared ARRIVED but the vehicle did not settle within 0.2 m.

Expected: ``success`` for a feasible scenario, ``safe_stop`` for an infeasible-by-design one
(reaching T without contact is impossible there by construction, so no honest success).
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any, TextIO

import numpy as np

from geoavoid_mav.campaign.scenarios import CampaignScenario, ScenarioClass, generate_scenario
from geoavoid_mav.errors import ConfigError, FlightError, LinkError
from geoavoid_mav.guidance import Mode
from geoavoid_mav.sim.record import FlightRecord, StopCause
from geoavoid_mav.sim.summary import Summary
from geoavoid_mav.util.net import LOOPBACK

MAX_DEFAULT_CHUNK = 4000
# Fields of summary.json that are wall-clock times: left out of the campaign's scenario
# records so the same seed gives the same report.
WALL_FIELDS = ("wall_time_s", "total_wall_time_s")


class Outcome(Enum):
    """How one campaign flight ended (module docstring)."""

    SUCCESS = "success"
    COLLISION = "collision"
    SAFE_STOP = "safe_stop"
    TIMEOUT = "timeout"
    NOT_REACHED = "not_reached"


def expected_outcome(scenario_class: ScenarioClass) -> Outcome:
    """SUCCESS for a feasible scenario, SAFE_STOP for an infeasible-by-design one."""
    return Outcome.SUCCESS if scenario_class.feasible else Outcome.SAFE_STOP


@dataclass(frozen=True)
class ScenarioResult:
    """One flown scenario.

    index, seed, scenario_class, shape: the scenario's identity (scenarios.py).
    outcome, expected: Outcome enums. stop_cause: why the batch record ended (StopCause value).
    min_clearance_m: least over the world's obstacles of min_distance_m - (R_ob + R_mc) [m]
    (negative = collision; NaN when the world has no obstacle). summary: summary.json's
    fields without the wall times (WALL_FIELDS). diagnosis: what the truth record says about
    how the flight ended (:func:`diagnose`).
    """

    index: int
    seed: int
    scenario_class: ScenarioClass
    shape: str
    outcome: Outcome
    expected: Outcome
    stop_cause: str
    min_clearance_m: float
    summary: dict[str, Any]
    diagnosis: dict[str, Any]

    @property
    def as_expected(self) -> bool:
        return self.outcome is self.expected


def judge(summary: Summary, stop_cause: StopCause) -> Outcome:
    """The Outcome of one scored flight (module docstring)."""
    if summary.collided:
        return Outcome.COLLISION
    if summary.success:
        return Outcome.SUCCESS
    if stop_cause is StopCause.BLOCKED and not summary.reached_target:
        return Outcome.SAFE_STOP
    if stop_cause is StopCause.ARRIVED and not summary.reached_target:
        return Outcome.NOT_REACHED
    return Outcome.TIMEOUT


def min_clearance_m(summary: Summary) -> float:
    """Least min_distance_m - (R_ob + R_mc) over the obstacles [m]; NaN without obstacles."""
    values = [o.min_distance_m - (o.radius_m + summary.vehicle_radius_m)
              for o in summary.obstacles]
    return round(min(values), 4) if values else math.nan


STILL_MPS = 0.05  # slower than this, the vehicle is standing still
_MODE_NAMES = {int(m): m.name for m in Mode}


def _mode_name(value: int) -> str:
    return _MODE_NAMES.get(int(value), "NONE")


def diagnose(scenario: CampaignScenario, record: FlightRecord, summary: Summary) -> dict[str, Any]:
    """How a flight ended, from its truth record: the mechanism of a failure in one phrase.

    final_mode, final_speed_mps, distance_to_target_m: at the record's last sample.
    escape_entries: times the guidance entered ESCAPE (inside a risk circle). closest: the
    obstacle of least clearance, when [s], and the guidance modes in the second before it.
    mechanism: ``collision in <modes>``; ``deadlock: standing in AVOID``; ``stall: standing
    in TRACK outside the final approach`` (T farther than final_approach_m, nothing moves);
    ``still flying at the limit in <mode>``; ``stopped: <mode>``.
    """
    t = record.t_s
    mode = record.mode.astype(np.int64)
    speed = np.hypot(record.vx_mps, record.vy_mps)
    tx, ty = record.target_xy_m
    to_target = float(np.hypot(record.x_m[-1] - tx, record.y_m[-1] - ty))
    r_mc = summary.vehicle_radius_m
    best = (math.inf, 0, "")
    for o in scenario.world.obstacles:
        clearance = np.hypot(record.x_m - (o.x + o.vx * t), record.y_m - (o.y + o.vy * t)) - (
            o.radius_m + r_mc)
        k = int(np.argmin(clearance))
        if clearance[k] < best[0]:
            best = (float(clearance[k]), k, o.id)
    _, k_min, closest_id = best
    before = (t >= t[k_min] - 1.0) & (t <= t[k_min])
    modes_before = sorted({_mode_name(m) for m in mode[before] if m >= 0})
    final = _mode_name(mode[-1])
    still = float(speed[-1]) < STILL_MPS
    if summary.collided:
        mechanism = f"collision in {'+'.join(modes_before)}"
    elif still and final == Mode.AVOID.name:
        mechanism = "deadlock: standing in AVOID"
    elif still and final == Mode.TRACK.name and to_target > scenario.mission.final_approach_m:
        mechanism = "stall: standing in TRACK outside the final approach"
    elif record.stop_cause is StopCause.TIMEOUT:
        mechanism = f"still flying at the limit in {final}"
    else:
        mechanism = f"stopped: {final}"
    return {
        "mechanism": mechanism,
        "final_mode": final,
        "final_speed_mps": round(float(speed[-1]), 3),
        "distance_to_target_m": round(to_target, 3),
        "escape_entries": int(np.sum((mode[1:] == int(Mode.ESCAPE))
                                     & (mode[:-1] != int(Mode.ESCAPE)))),
        "closest": {"obstacle": closest_id, "t_s": round(float(t[k_min]), 3),
                    "modes_in_last_1_s": modes_before} if closest_id else None,
    }


def fly_scenarios(scenarios: Sequence[CampaignScenario]) -> list[ScenarioResult]:
    """Fly the scenarios as one batch (one run_batch) and judge each.

    A single scenario is flown as a batch of two copies of itself: at N = 1 the guidance and
    the batch simulator take their scalar paths, which agree with the vectorised ones to
    1e-9, not bit for bit, and a replay or a chunk of one must give the campaign's numbers.
    """
    from geoavoid_mav.sim.batch import BatchScenarios, run_batch  # noqa: PLC0415 - heavy, worker-side

    flown = list(scenarios) * 2 if len(scenarios) == 1 else list(scenarios)
    batch = BatchScenarios.from_files([(sc.mission, sc.world) for sc in flown])
    result = run_batch(batch)
    out: list[ScenarioResult] = []
    for sc, record, summary in zip(scenarios, result.records, result.summaries, strict=False):
        data = {k: v for k, v in summary.to_dict().items() if k not in WALL_FIELDS}
        out.append(ScenarioResult(
            index=sc.index, seed=sc.seed, scenario_class=sc.scenario_class,
            shape=sc.shape.value, outcome=judge(summary, record.stop_cause),
            expected=expected_outcome(sc.scenario_class), stop_cause=record.stop_cause.value,
            min_clearance_m=min_clearance_m(summary), summary=data,
            diagnosis=diagnose(sc, record, summary),
        ))
    return out


def _fly_chunk(job: tuple[int, tuple[int, ...]]) -> list[ScenarioResult]:
    campaign_seed, indices = job
    return fly_scenarios([generate_scenario(campaign_seed, i) for i in indices])


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def default_chunk(n: int, jobs: int) -> int:
    """Vehicles per run_batch: n / jobs (one chunk per worker), at most ``MAX_DEFAULT_CHUNK``.

    A chunk pays a fixed cost per tick (numpy's per-call overhead over the physics, cascade,
    sensing and guidance arrays) for as long as its longest flight, whatever its width, so
    wider chunks are cheaper per scenario: 0.107 CPU s at 250, 0.042 at 1000, 0.033 at 2000,
    0.027 at 4000 (docs/campaign.md). Chunks of one size cost about the same, so one per
    worker balances; the cap bounds a worker's memory (its peak RSS: 290 MB at 2000, 500 MB
    at 4000, mostly the flown samples)."""
    return max(1, min(MAX_DEFAULT_CHUNK, math.ceil(n / jobs)))


class Progress:
    """Progress on a stream: a redrawn bar on a TTY, else a plain line every ``every_s``."""

    def __init__(self, total: int, stream: TextIO | None = None, every_s: float = 5.0) -> None:
        self.total = total
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = every_s
        self.t0 = time.monotonic()
        self._last = -math.inf

    def update(self, done: int, bad: int) -> None:
        now = time.monotonic()
        elapsed = now - self.t0
        rate = done / elapsed if elapsed > 0 else 0.0
        if self.tty:
            width = 30
            fill = round(width * done / self.total)
            self.stream.write(
                f"\r[{'#' * fill}{'.' * (width - fill)}] {done}/{self.total} scenarios, "
                f"{bad} unexpected, {elapsed:.0f} s, {rate:.1f}/s"
            )
            if done == self.total:
                self.stream.write("\n")
        elif done == self.total or now - self._last >= self.every_s:
            self.stream.write(f"campaign: {done}/{self.total} scenarios flown, {bad} unexpected, "
                              f"{elapsed:.1f} s\n")
            self._last = now
        self.stream.flush()


class Executor(Enum):
    """Where the chunks run (``geoavoid campaign --executor``; docs/campaign.md, Executors)."""

    LOCAL = "local"  # a process pool on this machine (fork)
    DASK = "dask"  # Dask distributed: a scheduler's workers, or a LocalCluster
    RAY = "ray"  # named by the contract, not supported: a clear error


#: Seconds to reach a Dask scheduler given by ``--address`` before exit 3.
DASK_CONNECT_TIMEOUT_S = 10.0


def run_scenarios(
    campaign_seed: int,
    n: int,
    *,
    jobs: int,
    chunk: int,
    on_progress: Callable[[int, int], None] | None = None,
    executor: Executor = Executor.LOCAL,
    address: str | None = None,
) -> list[ScenarioResult]:
    """Fly scenarios 0..n-1 of the campaign; results in index order.

    ``on_progress(done, unexpected)`` is called after each chunk. ``executor`` DASK sends
    the chunks to the Dask scheduler at ``address`` (its workers must have this package
    installed), or without one to a LocalCluster of ``jobs`` single-threaded worker
    processes on 127.0.0.1. A scenario's result depends on its seed alone, so every
    executor gives the same results.
    """
    if executor is Executor.RAY:
        raise ConfigError(
            "--executor ray: not supported; use --executor dask (docs/campaign.md, Executors)"
        )
    if address is not None and executor is not Executor.DASK:
        raise ConfigError(f"--address: only with --executor dask, not {executor.value}")
    if n < 1:
        raise ConfigError(f"--n: expected at least 1 scenario, got {n}")
    if jobs < 1:
        raise ConfigError(f"--jobs: expected at least 1 process, got {jobs}")
    if chunk < 1:
        raise ConfigError(f"--chunk: expected at least 1 scenario per batch, got {chunk}")
    work = [(campaign_seed, tuple(range(start, min(n, start + chunk))))
            for start in range(0, n, chunk)]
    results: list[ScenarioResult] = []
    bad = 0

    def collect(part: list[ScenarioResult]) -> None:
        nonlocal bad
        results.extend(part)
        bad += sum(not r.as_expected for r in part)
        if on_progress is not None:
            on_progress(len(results), bad)

    if executor is Executor.DASK:
        _run_dask(work, jobs, address, collect)
    elif jobs == 1 or len(work) == 1:
        for job in work:
            collect(_fly_chunk(job))
    else:
        with multiprocessing.get_context("fork").Pool(min(jobs, len(work))) as pool:
            for part in pool.imap_unordered(_fly_chunk, work):
                collect(part)
    results.sort(key=lambda r: r.index)
    return results


def _run_dask(
    work: list[tuple[int, tuple[int, ...]]],
    jobs: int,
    address: str | None,
    collect: Callable[[list[ScenarioResult]], None],
) -> None:
    """The chunks on Dask distributed: one task per chunk, collected as they finish."""
    try:
        from distributed import Client, LocalCluster, as_completed  # noqa: PLC0415 - optional
    except ImportError:
        raise ConfigError(
            "--executor dask: Dask distributed is not installed "
            "(pip install 'geoavoid-mav[cluster]')"
        ) from None
    with contextlib.ExitStack() as stack:
        if address is None:
            # Loopback only, the scheduler's HTTP routes on a free port (its default 8787 may
            # be another cluster's); one thread a worker: a chunk is CPU-bound numpy.
            cluster = stack.enter_context(LocalCluster(
                n_workers=min(jobs, len(work)), threads_per_worker=1, processes=True,
                host=LOOPBACK, dashboard_address=f"{LOOPBACK}:0", silence_logs=logging.ERROR,
            ))
            target: Any = cluster
        else:
            target = address
        try:
            client = stack.enter_context(Client(target, timeout=DASK_CONNECT_TIMEOUT_S))
        except (OSError, TimeoutError, ValueError) as error:
            if address is None:
                raise FlightError(f"--executor dask: the LocalCluster failed ({error})") from None
            raise LinkError(f"--address {address}: no Dask scheduler there ({error})") from None
        # pure=False: two campaigns with the same chunks are two runs, not a cached result.
        futures = client.map(_fly_chunk, work, pure=False)
        for future in as_completed(futures):
            try:
                part = future.result()
            except Exception as error:  # a worker lost or a task failed on it
                raise FlightError(f"--executor dask: a chunk failed: {error!r}") from error
            collect(part)
