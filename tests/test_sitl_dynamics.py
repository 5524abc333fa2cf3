"""Physics of the SITL vehicle: Eq. (1)-(2), RK4, ground, wind; scalar vs batch agreement."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from geoavoid_mav import frames
from geoavoid_mav.errors import ConfigError
from geoavoid_mav.util.ops import NUMPY_OPS, SCALAR_OPS
from sitl.dynamics.batch import BatchDynamics
from sitl.dynamics.model import (
    make_derivative,
    make_ground_contact,
    make_rk4_step,
    make_rotor_forces,
)
from sitl.dynamics.params import AirframeParams, validate_airframe
from sitl.dynamics.state import STATE_SIZE, VehicleState, hover_state
from sitl.dynamics.wind import BatchGustProcess, GustProcess, WindModel

AIR = AirframeParams()
STILL = (0.0, 0.0, 0.0)


def test_table1_hover_speed_and_eq2_layout() -> None:
    assert AIR.hover_motor_rad_s == pytest.approx(596.024, abs=1e-3)
    forces = make_rotor_forces(AIR)
    w = AIR.hover_motor_rad_s
    u1, u2, u3, u4 = forces((w, w, w, w))
    assert u1 == pytest.approx(AIR.mass_kg * AIR.g_mps2, rel=1e-12)
    assert (u2, u3, u4) == (0.0, 0.0, 0.0)
    # Motor 4 (left, +y) faster: positive roll torque about +x (forward), scaled by l*b.
    _, u2, _, _ = forces((w, w, w, w + 10.0))
    assert u2 == pytest.approx(AIR.arm_length_m * AIR.thrust_coeff_n_s2 * ((w + 10) ** 2 - w**2))
    # Motor 3 (back, -x) faster: positive pitch torque (nose down).
    _, _, u3, _ = forces((w, w, w + 10.0, w))
    assert u3 > 0.0
    # Motors 1 and 3 faster: positive (counter-clockwise) yaw torque, d times the W^2 surplus.
    _, _, _, u4 = forces((w + 10.0, w, w + 10.0, w))
    assert u4 == pytest.approx(AIR.torque_coeff_n_m_s2 * 2 * ((w + 10) ** 2 - w**2))


def test_hover_is_an_equilibrium_and_tilt_accelerates_the_right_way() -> None:
    deriv = make_derivative(AIR, SCALAR_OPS)
    w = AIR.hover_motor_rad_s
    d = deriv(hover_state(1.0, 2.0, 5.0, 0.7, w), (w,) * 4, STILL)
    assert max(abs(v) for v in d) < 1e-12
    tilted = list(hover_state(0.0, 0.0, 5.0, math.pi / 2, w))  # facing north
    tilted[7] = 0.1  # pitch nose down
    d = deriv(tuple(tilted), (w,) * 4, STILL)
    assert d[4] == pytest.approx(AIR.g_mps2 * math.sin(0.1), rel=1e-9)  # forward = north
    assert abs(d[3]) < 1e-12
    rolled = list(hover_state(0.0, 0.0, 5.0, 0.0, w))  # facing east
    rolled[6] = 0.1  # right side down
    d = deriv(tuple(rolled), (w,) * 4, STILL)
    assert d[4] == pytest.approx(-AIR.g_mps2 * math.sin(0.1), rel=1e-9)  # right of east = south


def test_free_fall_matches_the_analytic_solution_with_and_without_drag() -> None:
    for drag in (0.0, 0.25):
        air = msgspec.structs.replace(AIR, drag_xy_n_s_m=drag, drag_z_n_s_m=drag)
        step = make_rk4_step(air, SCALAR_OPS, 1e-3)
        s = (0.0, 0.0, 100.0) + (0.0,) * 13
        for _ in range(3000):
            s = step(s, (0.0,) * 4, STILL)
        t, g = 3.0, air.g_mps2
        if drag == 0.0:
            z, vz = 100.0 - 0.5 * g * t * t, -g * t
        else:
            k = drag / air.mass_kg
            vz = -(g / k) * (1.0 - math.exp(-k * t))
            z = 100.0 - (g / k) * t + (g / k**2) * (1.0 - math.exp(-k * t))
        assert s[2] == pytest.approx(z, abs=1e-9)
        assert s[5] == pytest.approx(vz, abs=1e-9)
    assert abs(s[2] - (100.0 - 0.5 * 9.81 * 9.0)) > 0.5  # drag made a real difference


def test_wind_drag_accelerates_a_level_vehicle_downwind() -> None:
    deriv = make_derivative(AIR, SCALAR_OPS)
    w = AIR.hover_motor_rad_s
    d = deriv(hover_state(0.0, 0.0, 5.0, 0.3, w), (w,) * 4, (3.0, -1.0, 0.0))
    assert d[3] == pytest.approx(AIR.drag_xy_n_s_m * 3.0 / AIR.mass_kg, rel=1e-12)
    assert d[4] == pytest.approx(-AIR.drag_xy_n_s_m * 1.0 / AIR.mass_kg, rel=1e-12)


def test_rk4_is_fourth_order_and_1khz_is_accurate() -> None:
    """The fixed step is justified by measurement: 1 kHz is within 1e-8 m of 8 kHz after 2 s."""
    rng = np.random.default_rng(7)
    w = AIR.hover_motor_rad_s
    s0 = hover_state(0.0, 0.0, 50.0, 0.2, w)
    cmds = [tuple(w + rng.uniform(-40.0, 40.0, 4)) for _ in range(20)]  # 0.1 s each

    def run(rate: int) -> tuple[float, ...]:
        step = make_rk4_step(AIR, SCALAR_OPS, 1.0 / rate)
        s = s0
        for cmd in cmds:
            for _ in range(rate // 10):
                s = step(s, cmd, STILL)
        return s

    ref = np.array(run(8000))
    err = [float(np.max(np.abs(np.array(run(rate))[:3] - ref[:3]))) for rate in (250, 500, 1000)]
    assert err[2] < 1e-8
    assert err[0] / err[1] == pytest.approx(16.0, rel=0.35)  # fourth order
    assert err[1] / err[2] == pytest.approx(16.0, rel=0.35)


def test_scalar_and_batch_paths_agree_after_1000_steps() -> None:
    rng = np.random.default_rng(42)
    n = 40
    w = AIR.hover_motor_rad_s
    states = np.zeros((n, STATE_SIZE))
    states[:, 0:2] = rng.uniform(-20, 20, (n, 2))
    states[:, 2] = rng.uniform(5, 30, n)
    states[:, 2][:5] = 0.0  # five on the ground: the contact must agree too
    states[:, 3:6] = rng.uniform(-3, 3, (n, 3))
    states[:, 6:8] = rng.uniform(-0.4, 0.4, (n, 2))
    states[:, 8] = rng.uniform(-math.pi, math.pi, n)
    states[:, 9:12] = rng.uniform(-1, 1, (n, 3))
    states[:, 12:16] = w + rng.uniform(-100, 100, (n, 4))
    cmds = w + rng.uniform(-150, 150, (1000, n, 4))
    cmds[:, :5, :] = 0.3 * w  # the grounded ones stay down
    wind = rng.uniform(-4, 4, (n, 3))
    wind[:, 2] = 0.0

    batch = BatchDynamics(AIR, states, physics_rate_hz=1000)
    batch.set_wind(wind)
    for k in range(1000):
        batch.step(tuple(np.ascontiguousarray(cmds[k, :, j]) for j in range(4)))

    step = make_rk4_step(AIR, SCALAR_OPS, 1e-3)
    ground = make_ground_contact(SCALAR_OPS)
    scalar = np.zeros_like(states)
    for i in range(n):
        s = tuple(float(v) for v in states[i])
        wi = tuple(float(v) for v in wind[i])
        for k in range(1000):
            new = step(s, tuple(float(v) for v in cmds[k, i]), wi)
            s = ground(new, s) if new[2] <= 0.0 else new
        scalar[i] = s
    assert np.max(np.abs(scalar - batch.state)) < 1e-9
    assert np.all(batch.state[:5, 2] == 0.0)  # on the ground, not below it
    assert np.all(batch.state[5:, 2] != states[5:, 2])  # the rest really moved


def test_ground_contact_stops_the_vehicle_and_lets_it_lift_off() -> None:
    ground = make_ground_contact(SCALAR_OPS)
    before = (1.0, 2.0, 0.001, 0.5, -0.2, -3.0, 0.1, -0.1, 0.4, 1.0, 1.0, 1.0, 5.0, 5.0, 5.0, 5.0)
    below = (1.1, 2.1, -0.01, 0.5, -0.2, -3.0, 0.1, -0.1, 0.5, 1.0, 1.0, 1.0, 5.0, 5.0, 5.0, 5.0)
    s = ground(below, before)
    assert s[:12] == (1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.4, 0.0, 0.0, 0.0)
    rising = (0.0, 0.0, 0.0, 0.0, 0.0, 0.2) + (0.0,) * 10
    assert ground(rising, rising)[5] == 0.2
    assert ground(before, below) == before  # above the ground: untouched
    step = make_rk4_step(AIR, SCALAR_OPS, 1e-3)
    s = (0.0,) * STATE_SIZE
    for _ in range(400):  # 1.2x hover speed from rest on the ground: lifts off
        s = ground(step(s, (1.2 * AIR.hover_motor_rad_s,) * 4, STILL), s)
    assert 0.2 < s[2] < 0.5 * 0.44 * AIR.g_mps2 * 0.4**2  # net 0.44 g once spun up
    # A yaw torque on the ground does not turn the vehicle (the gear holds it).
    w = AIR.hover_motor_rad_s
    s = (0.0,) * STATE_SIZE
    for _ in range(1000):
        s = ground(step(s, (0.8 * w, 0.2 * w, 0.8 * w, 0.2 * w), STILL), s)
    assert tuple(s[:12]) == (0.0,) * 12


def test_vehicle_state_round_trip_and_attitude_mapping_to_ned() -> None:
    s = tuple(float(i) / 10.0 for i in range(STATE_SIZE))
    state = VehicleState.from_tuple(s)
    assert state.to_tuple() == s
    assert VehicleState.from_tuple((*s[:8], 4.0, *s[9:])).psi_rad == pytest.approx(4 - 2 * math.pi)
    # frames.attitude_ned_from_paper must describe the same rotation as Eq. (1)'s Z-Y-X set.
    phi, theta, psi = 0.3, -0.2, 2.1
    sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    spsi, cpsi = math.sin(psi), math.cos(psi)
    r_enu_flu = np.array([
        [cpsi * cth, cpsi * sth * sphi - spsi * cphi, cpsi * sth * cphi + spsi * sphi],
        [spsi * cth, spsi * sth * sphi + cpsi * cphi, spsi * sth * cphi - cpsi * sphi],
        [-sth, cth * sphi, cth * cphi],
    ])
    roll, pitch, yaw = frames.attitude_ned_from_paper(phi, theta, psi)

    def rz(a: float) -> np.ndarray:
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    def ry(a: float) -> np.ndarray:
        return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])

    def rx(a: float) -> np.ndarray:
        return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])

    ned_from_enu = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    flu_from_frd = np.diag([1, -1, -1])
    assert np.allclose(ned_from_enu @ r_enu_flu @ flu_from_frd, rz(yaw) @ ry(pitch) @ rx(roll))
    assert np.allclose(r_enu_flu, rz(psi) @ ry(theta) @ rx(phi))


def test_numpy_backend_is_used_for_batch_only() -> None:
    deriv = make_derivative(AIR, NUMPY_OPS)
    w = AIR.hover_motor_rad_s
    s = tuple(np.full(3, v) for v in hover_state(0, 0, 5, 0, w))
    d = deriv(s, tuple(np.full(3, w) for _ in range(4)), tuple(np.zeros(3) for _ in range(3)))
    assert all(isinstance(v, np.ndarray) and v.shape == (3,) for v in d)


def test_gusts_have_the_configured_statistics_and_follow_the_seed() -> None:
    wind = WindModel(2.0, -1.0, gust_std_mps=0.8, gust_time_constant_s=0.5)
    proc = GustProcess(wind, 0.01, seed=3)
    samples = np.array([proc.advance() for _ in range(100_000)])
    assert samples[:, 0].mean() == pytest.approx(2.0, abs=0.05)
    assert samples[:, 1].mean() == pytest.approx(-1.0, abs=0.05)
    assert samples[:, 0].std() == pytest.approx(0.8, rel=0.05)
    lag = round(0.5 / 0.01)  # correlation at one time constant is 1/e
    x = samples[:, 0] - samples[:, 0].mean()
    corr = float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))
    assert corr == pytest.approx(math.exp(-1.0), abs=0.06)
    again = GustProcess(wind, 0.01, seed=3)
    assert again.advance() == tuple(samples[0])
    assert GustProcess(wind, 0.01, seed=4).advance() != tuple(samples[0])


def test_bad_airframe_values_name_the_field() -> None:
    with pytest.raises(ConfigError) as err:
        validate_airframe(msgspec.structs.replace(AIR, mass_kg=-1.0))
    assert "airframe.mass_kg" in str(err.value)
    with pytest.raises(ConfigError) as err:
        validate_airframe(msgspec.structs.replace(AIR, motor_max_rad_s=600.0))
    assert "airframe.motor_max_rad_s" in str(err.value)
    with pytest.raises(ConfigError) as err:
        validate_airframe(msgspec.structs.replace(AIR, drag_xy_n_s_m=float("nan"), izz_kg_m2=0.0))
    assert len(err.value.problems) == 2
    with pytest.raises(ConfigError, match=r"wind\.gust_std_mps"):
        WindModel(gust_std_mps=-1.0)
    with pytest.raises(ConfigError, match=r"states\[1\]"):
        BatchDynamics(AIR, np.array([[0.0] * 16, [float("nan")] * 16]))
    with pytest.raises(ConfigError, match="shape"):
        BatchDynamics(AIR, np.zeros((3, 12)))


def test_batch_gusts_have_the_same_statistics() -> None:
    mean = np.tile([2.0, -1.0], (200, 1))
    mean[0] = (-3.0, 4.0)
    gusts = BatchGustProcess(mean, gust_std_mps=0.8, gust_time_constant_s=0.5, dt_s=0.01,
                             seed=3)
    samples = np.array([gusts.advance() for _ in range(3000)])  # (time, axis, vehicle)
    assert samples.shape == (3000, 3, 200)
    assert samples[:, 0, 1:].mean() == pytest.approx(2.0, abs=0.03)
    assert samples[:, 1, 1:].mean() == pytest.approx(-1.0, abs=0.03)
    assert samples[:, 0, 0].mean() == pytest.approx(-3.0, abs=0.5)
    assert samples[:, 0, 1:].std() == pytest.approx(0.8, rel=0.03)
    assert np.all(samples[:, 2, :] == 0.0)
    again = BatchGustProcess(mean, 0.8, 0.5, 0.01, seed=3)
    assert np.array_equal(again.advance()[0], samples[0, 0])
    with pytest.raises(ConfigError, match="mean_enu_mps"):
        BatchGustProcess(np.zeros((3, 3)), 0.8, 0.5, 0.01, seed=3)


def test_torque_free_rotation_conserves_energy_and_angular_momentum() -> None:
    """Eq. (1)'s rotational rows are Euler's equations: with no torque, both invariants hold.

    Distinct inertias, so every gyroscopic coupling term (and its sign) takes part.
    """
    air = msgspec.structs.replace(AIR, ixx_kg_m2=0.01, iyy_kg_m2=0.02, izz_kg_m2=0.035)
    step = make_rk4_step(air, SCALAR_OPS, 1e-3)
    w = air.hover_motor_rad_s  # equal motors: thrust, but no torque
    s = list(hover_state(0.0, 0.0, 100.0, 0.0, w))
    s[9:12] = [1.5, -2.0, 3.0]
    inertia = (air.ixx_kg_m2, air.iyy_kg_m2, air.izz_kg_m2)

    def invariants(state: list[float]) -> tuple[float, float]:
        rates = state[9:12]
        energy = sum(i * r * r for i, r in zip(inertia, rates, strict=True)) / 2
        momentum = sum((i * r) ** 2 for i, r in zip(inertia, rates, strict=True))
        return energy, momentum

    e0, l0 = invariants(s)
    start_rates = s[9:12]
    for _ in range(2000):
        s = step(s, (w,) * 4, STILL)
    e1, l1 = invariants(s)
    assert e1 == pytest.approx(e0, rel=1e-9)
    assert l1 == pytest.approx(l0, rel=1e-9)
    assert max(abs(a - b) for a, b in zip(s[9:12], start_rates, strict=True)) > 0.5  # it tumbled
