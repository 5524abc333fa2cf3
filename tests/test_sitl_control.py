"""Inner control of the SITL vehicle: PID, mixer, and the cascade's measured responses."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from geoavoid_mav import frames
from geoavoid_mav.errors import ConfigError
from geoavoid_mav.util.ops import SCALAR_OPS
from sitl.control.batch import BatchVehicles, batch_target
from sitl.control.cascade import attitude_from_u, make_mixer, u_from_attitude
from sitl.control.params import ControlParams, validate_control
from sitl.control.pid import Pid, PidGains
from sitl.control.setpoints import AttitudeHold, Land, PositionHold, VelocityYawRate
from sitl.dynamics.model import make_rotor_forces
from sitl.dynamics.params import AirframeParams
from sitl.dynamics.wind import BatchGustProcess
from sitl.vehicle import SimVehicle, VehicleParams

PARAMS = VehicleParams()
AIR = PARAMS.airframe


def step_response(vx_mps: float, vy_mps: float, duration_s: float = 4.0) -> dict[str, float]:
    """Fly a velocity step from hover at 5 m; measure along the commanded direction."""
    v = SimVehicle(PARAMS, (0.0, 0.0), 0.3, start_z_m=5.0)
    v.command(VelocityYawRate(vx_mps, vy_mps, hold_altitude_m=5.0))
    target = math.hypot(vx_mps, vy_mps)
    ux, uy = vx_mps / target, vy_mps / target
    settle_s, peak, cross, z_dev, t90 = 0.0, 0.0, 0.0, 0.0, math.inf
    while v.t_s < duration_s - 1e-9:
        v.advance(0.002)
        s = v.state
        along = s.vx_mps * ux + s.vy_mps * uy
        peak = max(peak, along)
        cross = max(cross, abs(-s.vx_mps * uy + s.vy_mps * ux))
        z_dev = max(z_dev, abs(s.z_m - 5.0))
        if abs(along - target) > 0.05 * target:
            settle_s = v.t_s
        if along >= 0.9 * target:
            t90 = min(t90, v.t_s)
    return {"settle_s": settle_s, "overshoot": peak / target - 1.0, "cross_mps": cross,
            "z_dev_m": z_dev, "t90_s": t90, "final_mps": along}


@pytest.mark.parametrize(
    ("vx", "vy"), [(0.0, 2.0), (2.0, 0.0), (math.sqrt(2.0), math.sqrt(2.0))],
    ids=["north", "east", "diagonal"],
)
def test_velocity_step_settles_in_about_a_second_without_overshoot(vx: float, vy: float) -> None:
    r = step_response(vx, vy)
    # Measured (docs/sitl-physics.md): settle 0.63 s, overshoot 2.9 %, t90 0.55 s.
    assert 0.4 < r["settle_s"] <= 1.5
    assert r["overshoot"] <= 0.10
    assert r["t90_s"] < 0.8
    assert r["final_mps"] == pytest.approx(2.0, rel=0.02)
    assert r["cross_mps"] < 0.05
    assert r["z_dev_m"] < 0.05


def test_tilt_saturated_step_recovers_without_windup() -> None:
    """10 m/s asks for more than the 35 deg tilt gives; the integrators must not wind up."""
    r = step_response(10.0, 0.0, duration_s=8.0)
    assert r["overshoot"] <= 0.02
    assert r["t90_s"] < 2.5  # back-calculation anti-windup measured 3.9 s here; clamping 1.7 s
    assert r["final_mps"] == pytest.approx(10.0, rel=0.01)
    assert r["z_dev_m"] < 0.05


def test_yaw_rate_is_tracked_quickly_without_drift() -> None:
    v = SimVehicle(PARAMS, (1.0, 2.0), 0.3, start_z_m=5.0)
    v.command(VelocityYawRate(0.0, 0.0, hold_altitude_m=5.0, yaw_rate_rad_s=0.5))
    reached_s, peak, drift = math.inf, 0.0, 0.0
    while v.t_s < 3.0 - 1e-9:
        v.advance(0.002)
        s = v.state
        if abs(s.psi_dot_rad_s - 0.5) <= 0.05:
            reached_s = min(reached_s, v.t_s)
        peak = max(peak, s.psi_dot_rad_s)
        drift = max(drift, math.hypot(s.x_m - 1.0, s.y_m - 2.0), abs(s.z_m - 5.0))
    assert reached_s < 0.5  # measured 0.18 s
    assert peak < 0.55
    assert v.state.psi_dot_rad_s == pytest.approx(0.5, abs=0.01)
    assert drift < 0.01
    # Heading advanced by the integral of the rate: 0.3 + 0.5 * (3 - lag).
    assert (v.state.psi_rad - 0.3) == pytest.approx(1.5 - 0.5 * 0.15, abs=0.08)


def test_mixer_inverts_eq2_and_keeps_torques_when_saturated() -> None:
    mix = make_mixer(AIR, SCALAR_OPS)
    forces = make_rotor_forces(AIR)
    wanted = (12.0, 0.15, -0.2, 0.03)
    got = forces(mix(*wanted))
    assert got == pytest.approx(wanted, rel=1e-9)
    # Full thrust plus a roll torque: collective gives way, the roll torque survives.
    u1_max = 4.0 * AIR.thrust_coeff_n_s2 * AIR.motor_max_rad_s**2
    w = mix(u1_max, 0.3, 0.0, 0.0)
    assert max(w) == pytest.approx(AIR.motor_max_rad_s)
    u1, u2, _, _ = forces(w)
    assert u2 == pytest.approx(0.3, rel=1e-9)
    assert u1 < u1_max
    w = mix(0.0, 0.0, 0.0, 0.0)
    assert w == pytest.approx((AIR.motor_min_rad_s,) * 4)
    # Near full thrust a big yaw torque gives way: thrust and roll are kept, yaw is cut.
    u1 = 0.9 * u1_max
    u1_got, u2_got, _, u4_got = forces(mix(u1, 0.1, 0.0, 0.2))
    assert (u1_got, u2_got) == pytest.approx((u1, 0.1), rel=1e-9)
    assert 0.0 < u4_got < 0.2
    # With room to spare, the same yaw torque is delivered in full.
    assert forces(mix(0.5 * u1_max, 0.1, 0.0, 0.2))[3] == pytest.approx(0.2, rel=1e-9)


def test_pid_derivative_on_measurement_and_conditional_integration() -> None:
    pid = Pid(PidGains(kp=2.0, ki=1.0, kd=0.5, i_limit=0.8), out_limit=3.0, dt_s=0.01,
              ops=SCALAR_OPS)
    # A set-point step gives no derivative kick: only P (and the first integral increment).
    assert pid.update(1.0, 0.0) == pytest.approx(2.0)
    assert pid.integral == pytest.approx(0.01)
    # A measurement moving at 1 unit/s gives -kd * 1 of derivative action.
    out = pid.update(1.0 - 0.01, 0.01)
    assert out == pytest.approx(2.0 * 0.99 + 0.01 - 0.5 * 1.0, abs=1e-9)
    # The integral clamps at i_limit.
    for _ in range(1000):
        pid.update(0.5, 0.01)
    assert pid.integral == pytest.approx(0.8)
    # Saturated in the direction of the error: the integral freezes.
    sat = Pid(PidGains(kp=2.0, ki=1.0, i_limit=100.0), out_limit=1.0, dt_s=0.01, ops=SCALAR_OPS)
    for _ in range(500):
        assert sat.update(5.0, 0.0) == 1.0
    assert sat.integral == 0.0
    for _ in range(10):  # the error reverses: integrating resumes at once
        sat.update(-0.1, 0.0)
    assert sat.integral == pytest.approx(-0.01)
    sat.reset()
    assert sat.integral == 0.0
    with pytest.raises(ConfigError, match="dt_s"):
        Pid(PidGains(kp=1.0), out_limit=1.0, dt_s=0.0, ops=SCALAR_OPS)


def test_batch_cascade_matches_the_scalar_vehicle() -> None:
    rng = np.random.default_rng(5)
    setpoints = [
        VelocityYawRate(float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3)),
                        hold_altitude_m=float(rng.uniform(2, 8)),
                        yaw_rate_rad_s=float(rng.uniform(-1, 1)))
        for _ in range(8)
    ]
    setpoints += [PositionHold(3.0, 4.0, 6.0, 1.0), Land(0.0, 0.0, 0.5),
                  AttitudeHold(0.1, -0.1, 5.0, 0.3), VelocityYawRate(1.0, -1.0, vz_mps=0.8)]
    vehicles = []
    for i, sp in enumerate(setpoints):
        v = SimVehicle(PARAMS, (float(i), 0.0), 0.1 * i, start_z_m=1.0 + 0.5 * i)
        v.command(sp)
        vehicles.append(v)
    start = np.array([v.state.to_tuple() for v in vehicles])
    batch = BatchVehicles(AIR, PARAMS.control, start, batch_target(setpoints, PARAMS.control))
    for v in vehicles:
        v.advance(2.0)
    batch.advance(2.0)
    scalar = np.array([v.state.to_tuple() for v in vehicles])
    diff = scalar - batch.state
    diff[:, 8] = frames.wrap_pi(diff[:, 8])  # the vehicle's state wraps psi, the batch's not
    assert np.max(np.abs(diff)) < 1e-9
    assert np.max(np.abs(scalar[:, :3] - start[:, :3])) > 1.0  # they flew
    assert batch.t_s == vehicles[0].t_s == 2.0


def test_rates_must_be_integer_ratios() -> None:
    with pytest.raises(ConfigError, match="control_rate_hz"):
        SimVehicle(PARAMS, (0.0, 0.0), 0.0, physics_rate_hz=1000, control_rate_hz=300)
    with pytest.raises(ConfigError, match="physics_rate_hz"):
        SimVehicle(PARAMS, (0.0, 0.0), 0.0, physics_rate_hz=999.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="control_rate_hz"):
        BatchVehicles(AIR, PARAMS.control, np.zeros((2, 16)),
                      batch_target([Land(0, 0, 0)] * 2, PARAMS.control), 1000, 400)
    SimVehicle(PARAMS, (0.0, 0.0), 0.0, physics_rate_hz=1000, control_rate_hz=250)


def test_bad_gains_name_the_field() -> None:
    bad = msgspec.structs.replace(
        ControlParams(), vel_xy=PidGains(kp=-1.0), max_tilt_deg=95.0
    )
    with pytest.raises(ConfigError) as err:
        validate_control(bad)
    assert err.value.problems == (
        "control.vel_xy.kp: must be a finite number >= 0, got -1.0",
        "control.max_tilt_deg: must be in (0, 80) degrees, got 95.0",
    )
    assert AirframeParams() == AIR


def test_batch_vehicles_hold_position_in_gusts_and_drift_without_the_loop() -> None:
    n = 50
    w = AIR.hover_motor_rad_s
    states = np.zeros((n, 16))
    states[:, 2] = 5.0
    states[:, 12:] = w
    half = n // 2
    setpoints = [PositionHold(0.0, 0.0, 5.0, 0.0)] * half + [AttitudeHold(0.0, 0.0, 5.0)] * half
    mean = np.tile([3.0, 0.0], (n, 1))
    gusts = BatchGustProcess(mean, 1.0, 1.0, 1.0 / 500, seed=9)
    batch = BatchVehicles(AIR, PARAMS.control, states, batch_target(setpoints, PARAMS.control),
                          gusts=gusts)
    batch.advance(4.0)
    s = batch.state
    held = np.hypot(s[:half, 0], s[:half, 1])
    assert held.max() < 0.5
    assert held.min() > 1e-3  # the gusts moved every one of them, each differently
    tau = AIR.mass_kg / AIR.drag_xy_n_s_m
    drift = 3.0 * (4.0 - tau * (1.0 - math.exp(-4.0 / tau)))  # 5.0 m for the mean wind alone
    assert s[half:, 0].mean() == pytest.approx(drift, rel=0.1)
    assert np.all(np.abs(s[:, 2] - 5.0) < 0.05)


def test_motor_saturated_climb_recovers_without_overshoot() -> None:
    """Motors capped at 1.2x hover (thrust-to-weight 1.44): a 3 m/s climb saturates them."""
    weak_air = msgspec.structs.replace(AIR, motor_max_rad_s=1.2 * AIR.hover_motor_rad_s)
    weak = msgspec.structs.replace(PARAMS, airframe=weak_air)
    v = SimVehicle(weak, (0.0, 0.0), 0.0, start_z_m=5.0)
    v.command(VelocityYawRate(0.0, 0.0, vz_mps=3.0, yaw_rate_rad_s=1.0))
    saturated_s, peak, t90 = 0.0, 0.0, math.inf
    while v.t_s < 4.0 - 1e-9:
        v.advance(0.01)
        s = v.state
        if max(v.motor_command_rad_s) >= weak_air.motor_max_rad_s - 1e-9:
            saturated_s += 0.01
        peak = max(peak, s.vz_mps)
        if s.vz_mps >= 2.7:
            t90 = min(t90, v.t_s)
    assert saturated_s > 0.3  # really saturated
    assert peak <= 3.0 * 1.03
    assert t90 < 1.5
    assert v.state.vz_mps == pytest.approx(3.0, rel=0.01)
    assert v.state.psi_dot_rad_s == pytest.approx(1.0, rel=0.02)  # yaw kept its authority


def test_eq4_inverts_eq3() -> None:
    rng = np.random.default_rng(2)
    for phi, theta, psi in rng.uniform((-0.6, -0.6, -math.pi), (0.6, 0.6, math.pi), (200, 3)):
        ux, uy = u_from_attitude(phi, theta, psi, SCALAR_OPS)
        phi_r, theta_r = attitude_from_u(ux, uy, math.sin(psi), math.cos(psi), SCALAR_OPS)
        assert (phi_r, theta_r) == pytest.approx((phi, theta), abs=1e-12)
    # Facing north (psi = pi/2), thrust toward +x (east) is a roll to the right.
    phi_r, theta_r = attitude_from_u(0.2, 0.0, 1.0, 0.0, SCALAR_OPS)
    assert phi_r == pytest.approx(math.asin(0.2))
    assert theta_r == pytest.approx(0.0)
    phi_r, _ = attitude_from_u(3.0, 0.0, 1.0, 0.0, SCALAR_OPS)  # infeasible: clipped, not NaN
    assert phi_r == pytest.approx(math.pi / 2)
