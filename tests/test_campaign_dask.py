"""``geoavoid campaign --executor dask``: the same seed gives the same results on a Dask
LocalCluster of two worker processes (loopback) as on the local executor in this process, and
the executors the CLI refuses exit with their codes.

Dask distributed is the optional ``cluster`` extra (in ``dev`` too, so CI has it); without it
the cluster test is skipped, saying why.
"""

from __future__ import annotations

import importlib.util
import math
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from geoavoid_mav.campaign.runner import Executor, run_scenarios
from geoavoid_mav.cli import main

pytestmark = [pytest.mark.integration]

SEED = 7  # scenarios 0 and 1: feasible, the shortest paths of seeds 1..39 (the quickest)
N = 2  # two chunks of one on the cluster, one worker each; one batch of two locally
HAVE_DASK = importlib.util.find_spec("distributed") is not None


def _comparable(results: list) -> list[dict]:
    """Each result's fields, NaN made comparable (a world without obstacles has none)."""
    out = []
    for r in results:
        fields = {k: getattr(r, k) for k in r.__dataclass_fields__}
        if isinstance(fields["min_clearance_m"], float) and math.isnan(fields["min_clearance_m"]):
            fields["min_clearance_m"] = "nan"
        out.append(fields)
    return out


@pytest.mark.skipif(not HAVE_DASK, reason="Dask distributed not installed (the 'cluster' extra)")
def test_a_local_cluster_of_two_workers_gives_the_local_executors_results() -> None:
    progress: list[tuple[int, int]] = []
    # The cluster's run waits on its workers from a thread while this one flies the local
    # run: both at once on two cores, about half the test's time.
    with ThreadPoolExecutor(1) as pool:
        cluster_run = pool.submit(
            run_scenarios, SEED, N, jobs=2, chunk=1, executor=Executor.DASK,
            on_progress=lambda done, bad: progress.append((done, bad)),
        )
        local = run_scenarios(SEED, N, jobs=1, chunk=N)
        on_dask = cluster_run.result(timeout=600)
    assert [r.index for r in on_dask] == list(range(N))
    assert _comparable(on_dask) == _comparable(local)
    # Both chunks reported as they came back, whichever finished first.
    assert [done for done, _ in progress] == [1, 2]
    assert {r.scenario_class for r in on_dask}  # real flights were judged
    assert all(r.summary["flight_time_s"] > 0.0 for r in on_dask)


def test_ray_and_a_misplaced_address_exit_2_and_an_absent_scheduler_exits_3(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["campaign", "--n", "2", "--seed", "1", "--executor", "ray"]) == 2
    assert "--executor ray: not supported" in capsys.readouterr().err
    assert main(["campaign", "--n", "2", "--seed", "1", "--address", "tcp://127.0.0.1:9"]) == 2
    assert "--address" in capsys.readouterr().err
    if HAVE_DASK:
        monkeypatch.setattr("geoavoid_mav.campaign.runner.DASK_CONNECT_TIMEOUT_S", 1.0)
        # Port 9 (discard) on loopback: nothing listens, the connection is refused.
        assert main(["campaign", "--n", "2", "--seed", "1", "--executor", "dask",
                     "--address", "tcp://127.0.0.1:9"]) == 3
        assert "no Dask scheduler there" in capsys.readouterr().err
    assert not (tmp_path / "geoavoid-campaign" / "report.json").exists()
