"""Our ArduPilot personality answers a GUIDED velocity step as real ArduCopter 4.6.2 does.

One scripted command sequence, flown over real UDP with pymavlink against our SITL (``geoavoid
sitl --autopilot ardupilot``) and against the real ArduCopter SITL binary (skipped, saying so,
when ``../shared/bin/arducopter`` is absent): GUIDED, arm, take off to 5 m, hold 2 s, then a
companion velocity 2 m/s north (SET_POSITION_TARGET_LOCAL_NED, velocity + yaw rate 0, the
service's type mask) at 10 Hz for 4 s, then zero velocity for 4 s, then a yaw rate of 0.5 rad/s
(clockwise) at rest for 3 s. Everything is timed on the autopilot's clock
(LOCAL_POSITION_NED.time_boot_ms), so the machine's load does not matter.

Figures of one response: ``t90_s`` the time from the first command to 90 % of the step
(1.8 m/s north), ``north_3s_m`` the distance covered 3 s after it, ``stop_m`` the distance
covered after the zero command, the whole north(t) curve, ``yaw_rate_rad_s`` the yaw rate
reached (ATTITUDE.yawspeed, mean of the last second) and ``yaw_t90_s`` the time to 90 % of it.

Tolerances (the real response is the reference):
- ``t90_s`` within 0.3 s;
- the north(t) curves within 0.4 m of each other over the 8 s (the position error);
- ``north_3s_m`` within 0.4 m;
- ``yaw_rate_rad_s`` within 0.05 rad/s, ``yaw_t90_s`` within 0.25 s.

Measured (2026-12-18, two real runs): real t90 1.45-1.50 s, 4.16-4.26 m at 3 s, 1.79-1.89 m to
stop, yaw 0.507 rad/s reached in 0.45 s; ours shaped 1.35-1.40 s, 4.26-4.36 m, 1.69-1.79 m,
curve error 0.13-0.14 m, yaw 0.508 rad/s in 0.30 s; ours unshaped (the default vehicle, as
before the shaping) 0.60-0.65 s, 5.32-5.44 m, 0.59-0.72 m, curve error 1.17 m. The test flies
the unshaped one too and checks it falls outside the tolerances, so the comparison can tell
the two apart.
"""

from __future__ import annotations

import itertools
import math
import os
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.messages import TYPE_MASK_VELOCITY_YAW_RATE
from sitl.control.setpoints import VelocityYawRate
from sitl.control.shaping import ShapingLimits, VelocityShaper
from tests.tools.autopilots import (
    PREARM_BIT,
    arducopter_binary,
    px4_tarball,
    run_px4_shutdown,
    running_arducopter,
)
from tests.tools.net import free_udp_port
from tests.tools.processes import REPO_ROOT, Process, geoavoid

HOME = (47.397742, 8.545594, 488.0)
VEHICLE = REPO_ROOT / "configs" / "vehicles" / "quad_table1.yaml"
STEP_MPS = 2.0
STEP_S = 4.0
STOP_S = 4.0
ALT_M = 5.0
YAW_RATE_RAD_S = 0.5
YAW_S = 3.0
WALL_TIMEOUT_S = 180.0  # a loaded 2-core machine; the flight itself is judged in sim time
T90_TOL_S = 0.3
CURVE_TOL_M = 0.4
NORTH_3S_TOL_M = 0.4
YAW_RATE_TOL_RAD_S = 0.05
YAW_T90_TOL_S = 0.25
#: Real ArduCopter 4.6.2 SITL (speed-up 3), this sequence, 2026-12-18: the reference when the
#: binary is absent. Its defaults: WPNAV_ACCEL 250 cm/s^2, PSC_JERK_XY 5 m/s^3.
RECORDED_REAL = {"t90_s": 1.45, "north_3s_m": 4.262, "stop_m": 1.786, "yaw_rate_rad_s": 0.507,
                 "yaw_t90_s": 0.45}
SHAPING_DEFAULTS = {"WPNAV_ACCEL": 250.0, "PSC_JERK_XY": 5.0}


@dataclass(frozen=True)
class Response:
    """The answer to the scripted step: (t_s from the first command, north_m, vn_mps) rows."""

    rows: tuple[tuple[float, float, float], ...]
    yaw_rows: tuple[tuple[float, float], ...] = ()  # (t_s from the yaw command, yaw rate)

    @property
    def yaw_rate_reached_rad_s(self) -> float:
        """The mean yaw rate over the last second of the yaw-rate step."""
        last = [r for t, r in self.yaw_rows if t >= YAW_S - 1.0]
        return sum(last) / len(last)

    @property
    def yaw_t90_s(self) -> float:
        return next((t for t, r in self.yaw_rows if r >= 0.9 * YAW_RATE_RAD_S), math.inf)

    @property
    def t90_s(self) -> float:
        return next((t for t, _n, v in self.rows if v >= 0.9 * STEP_MPS), math.inf)

    def north_at(self, t_s: float) -> float:
        """North (m, from where the step began) at ``t_s``, linearly interpolated."""
        rows = self.rows
        for (t0, n0, _), (t1, n1, _) in itertools.pairwise(rows):
            if t0 <= t_s <= t1:
                return n0 + (n1 - n0) * (t_s - t0) / max(t1 - t0, 1e-9)
        raise ValueError(f"no sample around t = {t_s} s")

    @property
    def north_3s_m(self) -> float:
        return self.north_at(3.0)

    @property
    def stop_m(self) -> float:
        return self.north_at(STEP_S + STOP_S - 0.1) - self.north_at(STEP_S)

    def summary(self) -> dict[str, float]:
        return {"t90_s": round(self.t90_s, 3), "north_3s_m": round(self.north_3s_m, 3),
                "stop_m": round(self.stop_m, 3),
                "yaw_rate_rad_s": round(self.yaw_rate_reached_rad_s, 3),
                "yaw_t90_s": round(self.yaw_t90_s, 3)}


def curve_error_m(a: Response, b: Response) -> float:
    """The largest north difference of two responses over the scripted sequence (0.1 s grid)."""
    grid = [0.1 * k for k in range(int((STEP_S + STOP_S - 0.2) / 0.1))]
    return max(abs(a.north_at(t) - b.north_at(t)) for t in grid)


class Driver:
    """A companion on one MAVLink link: commands and the autopilot's LOCAL_POSITION_NED."""

    def __init__(self, url: str) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=190,
                                               dialect="ardupilotmega")
        self.deadline = time.monotonic() + WALL_TIMEOUT_S
        self.lpn: mavlink.MAVLink_local_position_ned_message | None = None
        self.global_alt_m: float | None = None  # AMSL, from GLOBAL_POSITION_INT
        self.yaw_rate_rad_s = 0.0  # ATTITUDE.yawspeed (NED: clockwise positive)

    def _recv(self) -> mavlink.MAVLink_message | None:
        if time.monotonic() > self.deadline:
            raise AssertionError("scripted flight: wall-clock deadline passed")
        msg = self.conn.recv_match(blocking=True, timeout=0.5)
        if msg is not None and msg.get_type() == "LOCAL_POSITION_NED":
            self.lpn = msg
        if msg is not None and msg.get_type() == "ATTITUDE":
            self.yaw_rate_rad_s = float(msg.yawspeed)
        if msg is not None and msg.get_type() == "GLOBAL_POSITION_INT":
            self.global_alt_m = msg.alt / 1000.0
        return msg

    def wait_heartbeat(self) -> None:
        while True:
            msg = self._recv()
            if msg is not None and msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.target = (msg.get_srcSystem(), 1)
                return

    def command(self, cmd: int, *params: float, retries: int = 20) -> int:
        result = -1
        for _ in range(retries):
            p = [*params, *([0.0] * (7 - len(params)))]
            self.conn.mav.command_long_send(*self.target, cmd, 0, *p)
            sent = time.monotonic()
            while time.monotonic() - sent < 2.0:
                msg = self._recv()
                if msg is not None and msg.get_type() == "COMMAND_ACK" and msg.command == cmd:
                    result = int(msg.result)
                    break
            if result == mavlink.MAV_RESULT_ACCEPTED:
                return result
            time.sleep(1.0)
        return result

    def set_param(self, name: str, value: float) -> None:
        for _ in range(10):
            self.conn.mav.param_set_send(*self.target, name.encode(), value,
                                         mavlink.MAV_PARAM_TYPE_REAL32)
            sent = time.monotonic()
            while time.monotonic() - sent < 1.0:
                msg = self._recv()
                if (msg is not None and msg.get_type() == "PARAM_VALUE"
                        and msg.param_id == name and abs(msg.param_value - value) < 1e-6):
                    return
        raise AssertionError(f"PARAM_SET {name}={value} not confirmed")

    def get_param(self, name: str) -> float:
        for _ in range(10):
            self.conn.mav.param_request_read_send(*self.target, name.encode(), -1)
            sent = time.monotonic()
            while time.monotonic() - sent < 1.0:
                msg = self._recv()
                if msg is not None and msg.get_type() == "PARAM_VALUE" and msg.param_id == name:
                    return float(msg.param_value)
        raise AssertionError(f"PARAM_REQUEST_READ {name}: no answer")

    def next_lpn(self) -> mavlink.MAVLink_local_position_ned_message:
        last = self.lpn.time_boot_ms if self.lpn is not None else -1
        while self.lpn is None or self.lpn.time_boot_ms == last:
            self._recv()
        return self.lpn

    def velocity(self, vn_mps: float, yaw_rate_rad_s: float = 0.0) -> None:
        self.conn.mav.set_position_target_local_ned_send(
            0, *self.target, mavlink.MAV_FRAME_LOCAL_NED, TYPE_MASK_VELOCITY_YAW_RATE,
            0, 0, 0, vn_mps, 0, 0, 0, 0, 0, 0, yaw_rate_rad_s)

    def fly_step(self, autopilot: str = "ardupilot") -> Response:
        """Take off, enter GUIDED / OFFBOARD and fly the scripted step (module docstring)."""
        # 20 Hz position; our SITL already streams it, the real one needs asking
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 50_000)
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 50_000)
        z0 = self.next_lpn().z
        if autopilot == "ardupilot":
            assert self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4) == 0
            assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, retries=40) == 0
            assert self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, ALT_M) == 0
        else:
            self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 200_000)
            while self.global_alt_m is None:
                self._recv()
            assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, retries=40) == 0
            nan = math.nan
            # PX4: param7 is AMSL
            assert self.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan,
                                self.global_alt_m + ALT_M) == 0
        while self.next_lpn().z > z0 - (ALT_M - 0.3):
            pass
        settle_until = self.next_lpn().time_boot_ms + 3000
        offboard = autopilot != "px4"
        last_sent_ms = -10_000
        while (lpn := self.next_lpn()).time_boot_ms < settle_until or not offboard:
            if lpn.time_boot_ms - last_sent_ms >= 100:
                self.velocity(0.0)  # PX4 enters OFFBOARD only on a live stream
                last_sent_ms = lpn.time_boot_ms
            if not offboard and lpn.time_boot_ms > settle_until - 2000:
                offboard = self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, retries=1) == 0
                settle_until = max(settle_until, self.next_lpn().time_boot_ms + 2000)
        start = self.next_lpn()
        t0_ms, n0 = start.time_boot_ms, start.x
        self.velocity(STEP_MPS)  # t = 0: the first command
        rows: list[tuple[float, float, float]] = [(0.0, 0.0, start.vx)]
        last_sent_ms = t0_ms
        while True:
            lpn = self.next_lpn()
            t_s = (lpn.time_boot_ms - t0_ms) / 1000.0
            if t_s > STEP_S + STOP_S:
                break
            if lpn.time_boot_ms - last_sent_ms >= 100:  # 10 Hz on the autopilot's clock
                self.velocity(STEP_MPS if t_s < STEP_S else 0.0)
                last_sent_ms = lpn.time_boot_ms
            rows.append((t_s, lpn.x - n0, lpn.vx))
        # then a yaw-rate step at rest: YAW_RATE_RAD_S clockwise for YAW_S
        yaw_rows: list[tuple[float, float]] = []
        t1_ms = self.next_lpn().time_boot_ms
        last_sent_ms = -10_000
        while (lpn := self.next_lpn()).time_boot_ms - t1_ms <= YAW_S * 1000:
            if lpn.time_boot_ms - last_sent_ms >= 100:
                self.velocity(0.0, YAW_RATE_RAD_S)
                last_sent_ms = lpn.time_boot_ms
            yaw_rows.append(((lpn.time_boot_ms - t1_ms) / 1000.0, self.yaw_rate_rad_s))
        for _ in range(5):
            self.velocity(0.0, 0.0)
        return Response(tuple(rows), tuple(yaw_rows))

    def close(self) -> None:
        self.conn.close()


@contextmanager
def our_sitl(autopilot: str, shaped: bool) -> Iterator[Driver]:
    """``geoavoid sitl`` on the bundled vehicle, its ``control.autopilot_shaping`` as asked."""
    vehicle = yaml.safe_load(VEHICLE.read_text(encoding="utf-8"))
    vehicle["control"]["autopilot_shaping"] = shaped
    with tempfile.TemporaryDirectory(prefix="response-") as tmp:
        path = Path(tmp) / "vehicle.yaml"
        path.write_text(yaml.safe_dump(vehicle), encoding="utf-8")
        port = free_udp_port()
        proc = geoavoid("sitl", "--autopilot", autopilot, "--vehicle", str(path),
                        "--speedup", "2", "--out", f"udpout:127.0.0.1:{port}")
        driver = Driver(f"udpin:127.0.0.1:{port}")
        try:
            driver.wait_heartbeat()
            yield driver
        finally:
            driver.close()
            proc.stop()


def fly_ours(shaped: bool, autopilot: str = "ardupilot") -> Response:
    with our_sitl(autopilot, shaped) as driver:
        if shaped:  # the shaping's parameters are registered, with ArduCopter's defaults
            driver.wait_heartbeat()
            assert {name: driver.get_param(name) for name in SHAPING_DEFAULTS} == (
                SHAPING_DEFAULTS)
        return driver.fly_step(autopilot)


@dataclass(frozen=True)
class RealFlight:
    """The real autopilot's answer and its shaping parameters as it reported them."""

    response: Response
    params: dict[str, float]


@pytest.fixture(scope="module")
def real_arducopter() -> RealFlight:
    if arducopter_binary() is None:
        pytest.skip("ArduCopter SITL not found at ../shared/bin/arducopter (or $ARDUCOPTER_SITL)")
    with running_arducopter(HOME, speedup=3) as ap:
        driver = Driver(ap.ground_url)
        try:
            driver.wait_heartbeat()
            params = {name: driver.get_param(name) for name in SHAPING_DEFAULTS}
            response = driver.fly_step()
        finally:
            driver.close()
    return RealFlight(response, params)


class ResponseMismatchError(AssertionError):
    """Our response is outside a tolerance of the real one (not a failure of the rig)."""


def _assert_close(ours: Response, real: dict[str, float], curve_m: float | None) -> None:
    got = ours.summary()
    checks = [
        ("t90_s", T90_TOL_S), ("north_3s_m", NORTH_3S_TOL_M),
        ("yaw_rate_rad_s", YAW_RATE_TOL_RAD_S), ("yaw_t90_s", YAW_T90_TOL_S),
    ]
    off = [f"{name} {got[name]} vs real {real[name]} (tolerance {tol})"
           for name, tol in checks if not abs(got[name] - real[name]) <= tol]
    if curve_m is not None and not curve_m <= CURVE_TOL_M:
        off.append(f"track error {curve_m:.3f} m (tolerance {CURVE_TOL_M})")
    if off:
        raise ResponseMismatchError("; ".join(off))


@pytest.mark.unit
def test_shaper_holds_arducopter_limits() -> None:
    """The shaping alone: a 2 m/s step never exceeds WPNAV_ACCEL or PSC_JERK_XY, reaches 90 %
    in the time a jerk-limited ramp needs, and settles without overshoot."""
    dt = 0.01
    limits = ShapingLimits(2.5, 5.0)
    shaper = VelocityShaper(limits, dt)
    shaper.reset(0.0, 0.0, 0.0, 0.0)
    command = VelocityYawRate(0.0, STEP_MPS, hold_altitude_m=5.0)
    prev_a, prev_v, t90, peak, path_m = 0.0, 0.0, None, 0.0, 0.0
    for k in range(1, 600):
        out = shaper.step(command)
        a = math.hypot(out.ax_mps2, out.ay_mps2)
        assert a <= limits.accel_max_mps2 + 1e-9
        assert abs(a - prev_a) <= limits.jerk_max_mps3 * dt + 1e-9
        assert out.vx_mps == 0.0
        assert out.z_m == 5.0
        assert out.vy_mps >= prev_v - 1e-9  # monotone: no ringing
        peak = max(peak, out.vy_mps)
        if t90 is None and out.vy_mps >= 0.9 * STEP_MPS:
            t90 = k * dt
        path_m += 0.5 * (prev_v + out.vy_mps) * dt
        prev_a, prev_v = a, out.vy_mps
    assert t90 is not None
    # Bounds: the fastest jerk-limited ramp (0.5 s to 2.5 m/s^2, then 2.5 m/s^2 on) needs
    # 0.97 s; the unshaped personality's vehicle took 0.65 s; the real vehicle 1.5 s.
    assert 0.97 <= t90 <= 1.55, t90
    assert peak <= STEP_MPS * 1.001
    assert abs(prev_v - STEP_MPS) < 1e-3
    assert abs(out.y_m - path_m) < 0.01  # the position is the integrated velocity


@pytest.fixture(scope="module")
def ours_shaped() -> Response:
    return fly_ours(shaped=True)


@pytest.fixture(scope="module")
def ours_unshaped() -> Response:
    return fly_ours(shaped=False)


@pytest.mark.integration
def test_our_arducopter_answers_as_recorded_real_one(
    ours_shaped: Response, ours_unshaped: Response
) -> None:
    """Ours with the shaping against the recorded real figures; without it (the default
    vehicle) the same figures fall outside the tolerance."""
    print(f"\nours shaped {ours_shaped.summary()}, unshaped {ours_unshaped.summary()}, "
          f"recorded real {RECORDED_REAL}")
    _assert_close(ours_shaped, RECORDED_REAL, None)
    assert RECORDED_REAL["t90_s"] - ours_unshaped.t90_s > T90_TOL_S, ours_unshaped.summary()


@pytest.mark.integration
@pytest.mark.real_autopilot
@pytest.mark.slow
def test_our_arducopter_answers_as_real_arducopter(
    real_arducopter: RealFlight, ours_shaped: Response, ours_unshaped: Response
) -> None:
    assert real_arducopter.params == SHAPING_DEFAULTS  # our personality registers these
    real = real_arducopter.response
    curve = curve_error_m(ours_shaped, real)
    print(f"\nreal {real.summary()}, ours {ours_shaped.summary()}, curve error {curve:.3f} m")
    _assert_close(ours_shaped, real.summary(), curve)
    # and the comparison tells an unshaped response apart
    assert curve_error_m(ours_unshaped, real) > CURVE_TOL_M


PX4_INSTANCE = 7  # not 0: other flights use instance 0's fixed ports
PX4_SPEEDUP = 2


@contextmanager
def isolated_px4() -> Iterator[Driver]:
    """Real PX4 1.15.4 SIH, instance 7, its GCS link sent to a free port of ours.

    The harness's ``running_px4`` is for instance 0 (the service and the CLI know system 1);
    every PX4 instance's GCS link sends to 14550, where another flight's CLI may listen, so the
    temporary copy's ``px4-rc.mavlink`` gets an ``-o PORT`` on that link (the shipped package
    is not touched)."""
    tarball = px4_tarball()
    assert tarball is not None  # the caller skips first
    port = free_udp_port()
    with tempfile.TemporaryDirectory(prefix="px4-response-") as tmp:
        subprocess.run(["tar", "xzf", str(tarball), "-C", tmp], check=True)
        package = next(Path(tmp).glob("px4-sih-*"))
        rc = package / "etc" / "init.d-posix" / "px4-rc.mavlink"
        gcs = "mavlink start -x -u $udp_gcs_port_local -r 4000000 -f\n"
        text = rc.read_text(encoding="utf-8")
        assert gcs in text, "PX4's px4-rc.mavlink changed: no GCS link line to redirect"
        rc.write_text(text.replace(gcs, gcs[:-1] + f" -o {port}\n"), encoding="utf-8")
        workdir = Path(tmp) / "work"
        proc = Process([str(package / "run-sih.sh"), str(workdir), str(PX4_INSTANCE)],
                       env=dict(os.environ, PX4_SIM_SPEED_FACTOR=str(PX4_SPEEDUP)))
        driver = Driver(f"udpin:127.0.0.1:{port}")
        try:
            driver.wait_heartbeat()
            while True:  # PX4 reports its pre-arm checks in SYS_STATUS health
                msg = driver._recv()
                if (msg is not None and msg.get_type() == "SYS_STATUS"
                        and int(msg.onboard_control_sensors_health) & PREARM_BIT):
                    break
            yield driver
        finally:
            driver.close()
            run_px4_shutdown(workdir, package, PX4_INSTANCE)
            proc.stop()


@pytest.mark.integration
@pytest.mark.real_autopilot
@pytest.mark.slow
@pytest.mark.skipif(px4_tarball() is None, reason="PX4 SITL not found at "
                    "../shared/bin/px4-sih-v1.15.4.tar.gz (or $PX4_SITL_TARBALL)")
@pytest.mark.xdist_group("px4_sitl")  # one PX4 at a time (test_real_autopilot_px4.py)
@pytest.mark.xfail(
    strict=True, raises=ResponseMismatchError,
    reason="not matched yet: real PX4 SIH creeps to 1.63 m/s in 4 s (likely its velocity I "
    "gain against SIH's drag), ours reaches 1.8 m/s in 0.6 s",
)
def test_our_px4_answers_as_real_px4() -> None:
    """The same sequence in OFFBOARD; ours is the PX4 personality on the default vehicle.

    Measured (2026-12-18, two runs): real 1.34 m/s at 1 s, 1.63 m/s at 4 s (no 90 % within
    the step), 3.75-3.92 m at 3 s, 1.53-1.94 m to stop, yaw 0.46 rad/s reached, 90 % after
    1.25 s; ours t90 0.60 s, 5.44 m, 0.59 m, 0.51 rad/s in 0.30 s; track error 1.88-2.18 m.
    With PX4's velocity gains (MPC_XY_VEL_P/I/D_ACC 1.8 / 0.4 / 0.2) in our cascade: 4.74 m
    at 3 s, track error 1.22 m: most likely the SIH airframe, not a setpoint shaping."""
    with isolated_px4() as driver:
        real = driver.fly_step("px4")
    ours = fly_ours(shaped=False, autopilot="px4")
    curve = curve_error_m(ours, real)
    print(f"\nreal PX4 {real.summary()}, ours {ours.summary()}, curve error {curve:.3f} m")
    _assert_close(ours, real.summary(), curve)
