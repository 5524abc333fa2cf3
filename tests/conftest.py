"""Fixtures every test module may use, and the rule that every test chooses its tier.

Shared helpers live in tests/tools/ (imported by name); fixtures shared by more than one test
module live here, so no test module imports another.

Tiers (declared in pyproject.toml): ``unit`` (pure functions and in-process objects: no
socket, no subprocess; ``make test-fast``), ``integration`` (real sockets on loopback or real
subprocesses, no whole flight) and ``flight`` (a whole flight: SITL + service, kinematic or
batch). Every test has exactly one; ``slow`` and ``real_autopilot`` come on top. A new test
module declares its tier itself (``pytestmark = [pytest.mark.unit]``, a test of another tier
decorated with its own); the modules that predate the tiers are listed in
:data:`MODULE_TIERS` here, so their files did not have to change. A test with no tier fails
the collection, and a ``unit`` test that opens a socket or starts a process fails.
"""

from __future__ import annotations

import socket
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from geoavoid_mav.mavlink.link import MavlinkLink
from tests.tools.rig import Rig
from tests.tools.standin import StandInAutopilot

TIERS = ("unit", "integration", "flight")

#: The tier of each module written before the tiers, by file name.
MODULE_TIERS: dict[str, str] = {
    "test_atomic.py": "integration",
    "test_batch_physics.py": "unit",
    "test_batch_sensing.py": "unit",
    "test_batch_sim.py": "unit",
    "test_bench_scripts.py": "integration",
    "test_broken_files.py": "integration",
    "test_campaign.py": "flight",
    "test_campaign_scenarios.py": "unit",
    "test_deploy.py": "integration",
    "test_failsafe_service.py": "flight",
    "test_files_mission.py": "unit",
    "test_files_world.py": "unit",
    "test_files_yaml.py": "unit",
    "test_frames.py": "unit",
    "test_fullstack_ports.py": "integration",
    "test_fullstack_record.py": "unit",
    "test_fullstack_sim.py": "flight",
    "test_fuzz_flight.py": "flight",
    "test_guidance_barrier.py": "unit",
    "test_guidance_laws.py": "unit",
    "test_guidance_scalar.py": "unit",
    "test_guidance_step.py": "unit",
    "test_kinematic_flight.py": "flight",
    "test_link_faults.py": "flight",
    "test_mavlink_commands.py": "integration",
    "test_mavlink_dispatcher.py": "unit",
    "test_mavlink_link.py": "integration",
    "test_mavlink_mission.py": "integration",
    "test_mavlink_profiles.py": "unit",
    "test_mavlink_setpoints.py": "integration",
    "test_mavlink_sitl.py": "integration",
    "test_mavproxy.py": "integration",
    "test_mission_cli.py": "integration",
    "test_netem.py": "integration",
    "test_operator_cli.py": "flight",
    "test_path_reference.py": "unit",
    "test_perception.py": "unit",
    "test_perception_scalar.py": "unit",
    "test_process_faults.py": "flight",
    "test_range_sensor.py": "unit",
    "test_rates.py": "unit",
    "test_sdnotify.py": "integration",
    "test_sdnotify_service.py": "integration",
    "test_service_config.py": "unit",
    "test_service_flight.py": "flight",
    "test_service_harness.py": "integration",
    "test_service_lockstep_answer.py": "integration",
    "test_service_loop.py": "integration",
    "test_service_machine.py": "unit",
    "test_service_param_check.py": "integration",
    "test_service_params.py": "unit",
    "test_service_preflight.py": "flight",
    "test_service_telemetry.py": "unit",
    "test_service_visual.py": "unit",
    "test_signing_keys.py": "unit",
    "test_signing_udp.py": "integration",
    "test_sitl_autopilot_core.py": "unit",
    "test_sitl_autopilot_modes.py": "unit",
    "test_sitl_control.py": "unit",
    "test_sitl_datagrams.py": "integration",
    "test_sitl_dynamics.py": "unit",
    "test_sitl_mission.py": "unit",
    "test_sitl_mission_udp.py": "integration",
    "test_sitl_params.py": "unit",
    "test_sitl_params_ftp.py": "unit",
    "test_sitl_params_udp.py": "integration",
    "test_sitl_sensors.py": "integration",
    "test_sitl_udp.py": "integration",
    "test_sitl_udp_lockstep.py": "integration",
    "test_sitl_udp_routing.py": "integration",
    "test_sitl_vehicle.py": "unit",
    "test_summary_cli.py": "flight",
    "test_summary_score.py": "unit",
}

#: Tests of those modules whose tier is not their module's ("file::function").
TEST_TIERS: dict[str, str] = {
    "test_batch_physics.py::test_fused_vehicles_fly_the_shared_vehicles_closed_loop": "flight",
    "test_batch_physics.py::test_rk4_at_the_cascade_rate_flies_the_1khz_physics": "flight",
    "test_batch_physics.py::test_finished_flights_leave_the_batch_without_changing_the_others": (
        "flight"
    ),
    "test_batch_sensing.py::test_a_scenario_flies_the_same_in_any_batch_and_its_seed_matters": (
        "flight"
    ),
    "test_batch_sim.py::test_batch_flight_agrees_with_the_full_stack": "flight",
    "test_guidance_barrier.py::"
    "test_lagged_flights_past_an_obstacle_never_sag_into_its_circle_and_arrive": "flight",
    "test_guidance_scalar.py::test_paper_examples_fly_the_same_both_ways": "flight",
    "test_kinematic_flight.py::test_unicycle_step_is_exact_on_a_circle": "unit",
    "test_service_params.py::test_guidance_rules_default_to_the_core_and_reach_it": "integration",
    "test_signing_keys.py::"
    "test_link_counts_unsigned_wrong_key_and_a_replay_from_another_port": "integration",
    "test_sitl_vehicle.py::test_bench_script_prints_one_json_object": "integration",
}

#: Tests of those modules that take more than about 20 s on an idle 2-core machine (a module
#: name alone: all its tests, e.g. when a module-scoped fixture flies for them all).
SLOW: frozenset[str] = frozenset({
    "test_campaign.py",
    "test_kinematic_flight.py::test_clusters_are_passed_around_not_threaded",
    "test_link_faults.py::test_both_paper_examples_succeed_with_20_percent_loss_and_50_ms_delay",
})


def _tiers_of(item: pytest.Item) -> set[str]:
    """The test's tier markers, else its tier in the tables."""
    marked = {mark.name for mark in item.iter_markers() if mark.name in TIERS}
    if marked:
        return marked
    module = item.path.name
    function = getattr(item, "originalname", item.name)
    listed = TEST_TIERS.get(f"{module}::{function}", MODULE_TIERS.get(module))
    return {listed} if listed else set()


def _has_module_fixture(item: pytest.Item) -> bool:
    """The test uses a module- (or session-) scoped fixture (an expensive set-up, such as a
    campaign flown once for all the module's tests)."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    return any(
        defs and defs[-1].scope in ("module", "session")
        for name, defs in info.name2fixturedefs.items()
        if not name.startswith(("_", "tmp_path", "worker_id", "testrun_uid"))
    )


@pytest.hookimpl(tryfirst=True)  # before -m deselects by marker
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # Under pytest-xdist (``make test``: ``-n 2 --dist loadgroup``) tests go to the workers one
    # by one, except a module with a module-scoped fixture: its tests form one group on one
    # worker, so the fixture is set up once, not once per worker.
    xdist = config.pluginmanager.hasplugin("xdist")
    untiered = []
    for item in items:
        if xdist and _has_module_fixture(item) and item.get_closest_marker("xdist_group") is None:
            # (a module that names its group, e.g. "px4_sitl", keeps it: xdist takes the
            # closest xdist_group marker, which an added one would hide)
            item.add_marker(pytest.mark.xdist_group(item.path.name))
        tiers = _tiers_of(item)
        if len(tiers) != 1:
            # None, or two (a module's pytestmark and a test's own): -m would select it twice
            # over, so a module of mixed tiers marks each test instead.
            untiered.append(f"{item.nodeid}: {sorted(tiers) or 'no tier'}")
            continue
        (tier,) = tiers
        if item.get_closest_marker(tier) is None:
            item.add_marker(tier)
        module = item.path.name
        function = getattr(item, "originalname", item.name)
        if {module, f"{module}::{function}"} & SLOW and item.get_closest_marker("slow") is None:
            item.add_marker("slow")
    if untiered:
        raise pytest.UsageError(
            "every test needs exactly one tier marker (" + ", ".join(TIERS) + "; e.g. a "
            "module-level `pytestmark = [pytest.mark.unit]`, or one on each test of a module of "
            "mixed tiers):\n  " + "\n  ".join(untiered)
        )


def _refuse(what: str) -> Callable[..., Any]:
    def refuse(*_args: object, **_kwargs: object) -> None:
        raise AssertionError(
            f"a unit test {what}: mark it integration (the unit tier is pure, see conftest.py)"
        )

    return refuse


@pytest.fixture(autouse=True)
def _unit_tests_stay_in_process(
    request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A ``unit`` test that opens a socket or starts a process fails, so the tier stays true
    (and ``make test-fast`` fast) as tests change."""
    if request.node.get_closest_marker("unit") is None:
        return
    monkeypatch.setattr(socket.socket, "__init__", _refuse("opened a socket"))
    monkeypatch.setattr(subprocess.Popen, "__init__", _refuse("started a process"))


@pytest.fixture
def rig_factory(tmp_path: Path) -> Iterator[Callable[..., Rig]]:
    """Make :class:`~tests.tools.rig.Rig` s (SITL + service + ground tool) in ``tmp_path``; stop
    every process a test leaves running, however it ends."""
    rigs: list[Rig] = []

    def make(autopilot: str, world: Path, **kwargs: Any) -> Rig:
        rig = Rig(tmp_path, autopilot, world, **kwargs)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.service.stop()
        rig.sitl.stop()
        rig.ground.close()


@pytest.fixture
def pair() -> Iterator[tuple[MavlinkLink, StandInAutopilot]]:
    """A MavlinkLink on an ephemeral loopback port and a :class:`StandInAutopilot` it has
    heard (heartbeat seen, nothing else pending): the command and retry tests' pair."""
    link = MavlinkLink.open("udpin:127.0.0.1:0")
    peer = StandInAutopilot()
    peer.dest = link.local_address
    peer.send(peer.heartbeat())
    link.wait_heartbeat(2.0)
    link.recv(0.05)
    yield link, peer
    peer.close()
    link.close()
