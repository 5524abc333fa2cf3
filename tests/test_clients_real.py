"""The MAVSDK client steps of ``test_clients_mavsdk.py`` against the real autopilots.

ArduCopter 4.6.2 SITL and PX4 1.15.4 SIH from ``../shared/bin`` (one boot each, through the
real-binary harness ``tests/tools/autopilots.py``) answer the same MAVSDK-Python calls that
``geoavoid sitl`` answers in its two personalities: discovery, telemetry, parameters, a
mission_raw round trip, arm / take-off / land, offboard velocity NED + yaw, and a mission flown
in AUTO (MISSION). The tolerances are the ones that hold for the real autopilot and for ours,
so a difference between them shows as a failure here or in the personality's test. Each step
is judged by the motion telemetry shows; waits poll with generous wall-clock deadlines.
"""

from __future__ import annotations

import contextlib
import fcntl
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.exceptions import MavsdkError  # noqa: E402
from mavsdk.plugins.action import Action, ActionError  # noqa: E402
from mavsdk.plugins.mission_raw import MissionRaw  # noqa: E402
from mavsdk.plugins.offboard import Offboard, VelocityNedYaw  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

from tests.tools.ack_results import INTERVAL_UNKNOWN_RESULT, UNKNOWN_ID_RESULT  # noqa: E402
from tests.tools.autopilots import (  # noqa: E402
    RealAutopilot,
    arducopter_binary,
    px4_tarball,
    running_arducopter,
    running_px4,
)
from tests.tools.mavsdk_client import (  # noqa: E402
    M_PER_DEG_LAT,
    Vehicle,
    angle_diff_deg,
    assert_autopilot_type,
    assert_mission_read_back,
    into_an_arming_mode,
    mission_items,
    wait_healthy,
)

pytestmark = [
    pytest.mark.real_autopilot,
    pytest.mark.flight,
    pytest.mark.slow,
    # Every module that boots PX4 SITL shares this group: xdist's loadgroup runs them on one
    # worker, one after the other, so two PX4s never fight over instance 0's fixed ports.
    pytest.mark.xdist_group("px4_sitl"),
]

ARDUCOPTER_HOME = (47.397742, 8.545594, 488.0)  # our SITL's home, given to ArduCopter
PX4_HOME_DEG = (45.4671, -73.7578)  # PX4 SIH's default (SIH_LOC_LAT0 / SIH_LOC_LON0)
PX4_BUSY_WAIT_S = 400.0  # another module's PX4 flight (xdist's other worker) ends by then
ARM_RETRY_S = 30.0  # PX4 refuses arming for its first seconds ("vertical velocity unstable")
VZ0_HOLD_M = {"ardupilot": 0.5, "px4": 1.2}  # altitude change allowed over a vz = 0 leg
#: the 2 m/s leg's speed at its 10 m mark: PX4 SIH read 1.69 m/s there once (ours 2.0)
SPEED_TOLERANCE_MPS = {"ardupilot": 0.3, "px4": 0.45}
#: east drift over the 10 m north leg (yawing to east on the way), and the landing's distance
#: from where the vehicle stopped: PX4 SIH drifted < 1 m in one run and 2.9 m in another on
#: this loaded machine (its simulation runs on the wall clock), and landed 1.2 m off once
CROSS_DRIFT_M = {"ardupilot": 1.0, "px4": 3.5}


def ask_for_telemetry(v: Vehicle) -> None:
    """Set the stream rates, as a MAVSDK user of ArduPilot must: the real ArduCopter sends no
    telemetry on a link until asked (SET_MESSAGE_INTERVAL); PX4 streams anyway."""
    t = v.telemetry
    for set_rate in (t.set_rate_position, t.set_rate_home, t.set_rate_velocity_ned,
                     t.set_rate_position_velocity_ned, t.set_rate_gps_info,
                     t.set_rate_landed_state, t.set_rate_attitude_euler, t.set_rate_battery,
                     t.set_rate_health):
        deadline = time.monotonic() + 20.0
        while True:
            try:
                set_rate(10.0)
                break
            except MavsdkError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)


def arm(v: Vehicle) -> None:
    """Arm, retrying while a real autopilot's pre-arm checks still settle."""
    deadline = time.monotonic() + ARM_RETRY_S
    while True:
        try:
            v.action.arm()
            break
        except ActionError:
            if time.monotonic() > deadline:
                raise
            time.sleep(1.0)
    v.wait("armed", v.telemetry.armed)


@pytest.fixture(scope="module", params=["ardupilot", "px4"])
def real(request: pytest.FixtureRequest) -> Iterator[Vehicle]:
    if request.param == "ardupilot":
        if arducopter_binary() is None:
            pytest.skip("ArduCopter SITL binary absent (../shared/bin/arducopter)")
        running = running_arducopter(ARDUCOPTER_HOME)
    else:
        if px4_tarball() is None:
            pytest.skip("PX4 SITL tarball absent (../shared/bin/px4-sih-v1.15.4.tar.gz)")
        running = None
    with contextlib.ExitStack() as stack:
        ap = stack.enter_context(running) if running is not None else _px4_when_free(stack)
        yield from _mavsdk_on(ap)


def _px4_when_free(stack: contextlib.ExitStack) -> RealAutopilot:
    """PX4 instance 0 (the only one the harness's monitor reads), once no other PX4 holds it.

    PX4 refuses a second server of an instance, and the harness's clean-up after a failed
    start would run ``px4-shutdown`` on instance 0, stopping the other one: so probe the
    server's own lock (``/tmp/px4_lock-0``, a POSIX lock while a server runs) and wait first."""
    deadline = time.monotonic() + PX4_BUSY_WAIT_S
    while _px4_instance_busy(0):
        if time.monotonic() > deadline:
            pytest.fail(f"PX4 instance 0 still in use by another process after {PX4_BUSY_WAIT_S} s")
        time.sleep(2.0)
    return stack.enter_context(running_px4())


def _px4_instance_busy(instance: int) -> bool:
    lock = Path(f"/tmp/px4_lock-{instance}")
    if not lock.exists():
        return False
    with lock.open("r+b") as handle:
        try:
            fcntl.lockf(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # EAGAIN / EACCES: a server holds it
            return True
        fcntl.lockf(handle, fcntl.LOCK_UN)
    return False


@dataclass
class RealVehicle(Vehicle):
    """MAVSDK's view of a real autopilot, and the harness's own pymavlink monitor of it."""

    ap: RealAutopilot


def _mavsdk_on(ap: RealAutopilot) -> Iterator[Vehicle]:
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        url = ap.ground_url.replace("udpin:", "udpin://", 1)
        assert int(sdk.add_any_connection(url)) == 0  # SUCCESS
        system = sdk.first_autopilot(30.0)
        assert system is not None, f"MAVSDK discovered no autopilot on {url}"
        v = RealVehicle(ap.name, ap.process, sdk, Telemetry(system), Action(system),
                        Offboard(system), MissionRaw(system), Param(system), ap)
        ask_for_telemetry(v)
        wait_healthy(v)
        # PX4 can say healthy before its first GLOBAL_POSITION_INT reached MAVSDK (NaN)
        v.wait("a position", lambda: math.isfinite(v.telemetry.position().relative_altitude_m))
        yield v
    finally:
        sdk.destroy()


def test_discovery_and_telemetry_real(real: Vehicle) -> None:
    t = real.telemetry
    assert_autopilot_type(real)
    home = t.home()
    want = ARDUCOPTER_HOME[:2] if real.autopilot == "ardupilot" else PX4_HOME_DEG
    assert (home.latitude_deg, home.longitude_deg) == pytest.approx(want, abs=1e-4)
    assert t.position().relative_altitude_m == pytest.approx(0.0, abs=0.5)
    # MAVSDK says UNKNOWN until its first EXTENDED_SYS_STATE: on a busy machine that can
    # come after the position; wait for a landed state, then it must be on the ground.
    real.wait("a landed state", lambda: t.landed_state() != LandedState.UNKNOWN)
    assert t.landed_state() == LandedState.ON_GROUND
    assert not t.armed()
    assert t.gps_info().num_satellites >= 6


#: COMMAND_ACK results for message ids a real autopilot does not know, and for
#: PROTOCOL_VERSION (300): ArduPilot's handle_command_request_message answers FAILED for an id
#: it cannot map (it has no PROTOCOL_VERSION); PX4 DENIED for an id without a stream, and it
#: streams PROTOCOL_VERSION.
PROTOCOL_VERSION_RESULT = {"ardupilot": 4, "px4": 0}  # FAILED, ACCEPTED


def command_result(v: Vehicle, command: int, *params: float) -> int:
    """COMMAND_LONG to the autopilot over the harness's pymavlink link; the ACK's result."""
    assert isinstance(v, RealVehicle)
    monitor = v.ap.monitor
    args = (list(params) + [0.0] * 7)[:7]
    for _ in range(3):
        monitor.latest.pop("COMMAND_ACK", None)
        monitor.conn.mav.command_long_send(1, 1, command, 0, *args)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            ack = monitor.latest.get("COMMAND_ACK")
            if ack is not None and int(ack.command) == command:
                return int(ack.result)
            time.sleep(0.05)
    raise AssertionError(f"{v.autopilot}: no COMMAND_ACK for command {command}")


def test_request_message_answers_real(real: Vehicle, record_property) -> None:
    results = {
        "request_protocol_version": command_result(real, 512, 300),
        "request_unknown": command_result(real, 512, 9999),
        "interval_unknown": command_result(real, 511, 9999, 100_000),
        "request_autopilot_version": command_result(real, 512, 148),
    }
    record_property("command_results", results)
    assert results == {
        "request_protocol_version": PROTOCOL_VERSION_RESULT[real.autopilot],
        "request_unknown": UNKNOWN_ID_RESULT[real.autopilot],
        "interval_unknown": INTERVAL_UNKNOWN_RESULT[real.autopilot],
        "request_autopilot_version": 0,
    }


def test_params_read_and_write_real(real: Vehicle) -> None:
    p = real.param
    if real.autopilot == "ardupilot":
        assert p.get_param_float("GUID_TIMEOUT") == pytest.approx(3.0)
        p.set_param_int("RTL_ALT", 800)
        assert p.get_param_int("RTL_ALT") == 800
    else:
        assert p.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
        p.set_param_float("RTL_RETURN_ALT", 8.0)
        assert p.get_param_float("RTL_RETURN_ALT") == pytest.approx(8.0)


def test_mission_raw_upload_and_download_real(real: Vehicle) -> None:
    assert_mission_read_back(real)


def test_takeoff_offboard_velocity_and_land_real(real: Vehicle, record_property) -> None:
    t, a, o = real.telemetry, real.action, real.offboard
    a.set_takeoff_altitude(4.0)
    arm(real)
    a.takeoff()
    real.wait("at 4 m", lambda: t.position().relative_altitude_m > 3.7)
    real.wait("steady", lambda: abs(t.velocity_ned().down_m_s) < 0.15)
    assert t.position().relative_altitude_m == pytest.approx(4.0, abs=0.4)
    assert t.in_air()

    o.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, real.heading_deg()))
    o.start()
    real.wait("in OFFBOARD", lambda: t.flight_mode() == FlightMode.OFFBOARD)
    n0, e0, d0 = real.ned()
    o.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 90.0))
    real.wait("10 m north", lambda: real.ned()[0] - n0 > 10.0)
    real.wait("facing east", lambda: abs(angle_diff_deg(real.heading_deg(), 90.0)) < 5.0)
    n, e, d = real.ned()
    assert abs(e - e0) < CROSS_DRIFT_M[real.autopilot]  # north, not east
    # vz = 0: ArduCopter holds the altitude (its position target advances with the velocity);
    # PX4 flies a velocity-only setpoint without position feedback, so its height drifts with
    # the estimate (0.75 m in one 5 s leg measured on SIH)
    assert d == pytest.approx(d0, abs=VZ0_HOLD_M[real.autopilot])
    assert t.velocity_ned().north_m_s == pytest.approx(2.0, abs=SPEED_TOLERANCE_MPS[real.autopilot])
    record_property("velocity_ned", {"north_m": n - n0, "east_drift_m": e - e0,
                                     "down_change_m": d - d0, "heading_deg": real.heading_deg(),
                                     "v_north_mps": t.velocity_ned().north_m_s})
    o.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0))
    real.wait("stopped", lambda: math.hypot(t.velocity_ned().north_m_s,
                                            t.velocity_ned().east_m_s) < 0.2)
    n_land, e_land, _ = real.ned()
    o.stop()

    a.land()
    real.wait("landed and disarmed", lambda: not t.armed())
    n, e, _ = real.ned()
    # straight down (PX4 lands where LAND caught it; its velocity-only hold had drifted on)
    assert math.hypot(n - n_land, e - e_land) < CROSS_DRIFT_M[real.autopilot]
    real.wait("ON_GROUND (EXTENDED_SYS_STATE)",
              lambda: t.landed_state() == LandedState.ON_GROUND, timeout_s=10.0)


def test_mission_flown_in_auto_real(real: Vehicle, record_property) -> None:
    """The mission is laid out from the home at upload, and judged in metres from it (by
    latitude / longitude): ArduCopter keeps the first arming's home until it arms again,
    PX4 had moved home to where the previous flight landed (about 10 m north)."""
    t = real.telemetry
    home = t.home()
    real.mission.upload_mission(mission_items(real))
    into_an_arming_mode(real)
    arm(real)
    real.mission.start_mission()  # ArduPilot: AUTO + MISSION_START; PX4: AUTO.MISSION
    real.wait("in AUTO / MISSION", lambda: t.flight_mode() == FlightMode.MISSION)
    m_per_deg_lon = M_PER_DEG_LAT * math.cos(math.radians(home.latitude_deg))
    top = [0.0]
    track: list[tuple[float, float]] = []

    def from_home() -> tuple[float, float]:
        p = t.position()
        return ((p.latitude_deg - home.latitude_deg) * M_PER_DEG_LAT,
                (p.longitude_deg - home.longitude_deg) * m_per_deg_lon)

    def landed() -> bool:
        top[0] = max(top[0], t.position().relative_altitude_m)
        track.append(from_home())
        return not t.armed()

    real.wait("flown and landed", landed, timeout_s=150.0)
    n, e = from_home()
    near_wp1_m = min(math.hypot(tn - 12.0, te) for tn, te in track)
    record_property("mission", {"top_m": top[0], "closest_to_wp1_m": near_wp1_m,
                                "landed_from_home_m": (n, e)})
    assert top[0] == pytest.approx(5.0, abs=0.6)
    assert near_wp1_m < 1.5  # over (12 N, 0 E) on the way
    assert max(te for _, te in track) == pytest.approx(6.0, abs=1.0)
    assert (n, e) == pytest.approx((12.0, 6.0), abs=1.5)  # NAV_LAND's point
    # on the ground (the local z of PX4 SIH drifts by metres over a minute: not compared)
    real.wait("ON_GROUND (EXTENDED_SYS_STATE)",
              lambda: t.landed_state() == LandedState.ON_GROUND, timeout_s=10.0)
