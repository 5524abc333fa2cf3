"""SimVehicle: what the autopilot emulation drives (hover, take-off, land, idle, wind, I/O)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from geoavoid_mav.errors import ConfigError
from sitl.vehicle import (
    DEFAULT_VEHICLE_FILE,
    AttitudeHold,
    Idle,
    PositionHold,
    SimVehicle,
    VehicleParams,
    VelocityYawRate,
    WindModel,
    land_setpoint,
    load_vehicle_params,
    takeoff_setpoint,
)

PARAMS = VehicleParams()
G = PARAMS.airframe.g_mps2
REPO = Path(__file__).resolve().parents[1]


def test_bundled_vehicle_file_is_table1_with_the_tuned_gains() -> None:
    params = load_vehicle_params(DEFAULT_VEHICLE_FILE)
    assert params == PARAMS
    a = params.airframe
    assert (a.mass_kg, a.ixx_kg_m2, a.iyy_kg_m2, a.izz_kg_m2, a.g_mps2) == (
        1.12, 0.0119, 0.0119, 0.0223, 9.81)
    assert (a.thrust_coeff_n_s2, a.torque_coeff_n_m_s2, a.radius_m) == (
        7.73213e-6, 1.27513e-7, 0.35)


def test_bad_vehicle_file_names_the_field_and_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nairframe:\n  mass_kg: -1.0\ncontrol:\n  max_tilt_deg: 90\n")
    with pytest.raises(ConfigError) as err:
        load_vehicle_params(bad)
    assert err.value.problems == (
        f"{bad}:3: airframe.mass_kg: must be a finite number > 0, got -1.0",
        f"{bad}:5: control.max_tilt_deg: must be in (0, 80) degrees, got 90.0",
    )
    bad.write_text("airframe:\n  mass: 1.0\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml:2: airframe\.mass: unknown key"):
        load_vehicle_params(bad)


def test_hover_holds_altitude_in_still_air_and_in_gusts() -> None:
    still = SimVehicle(PARAMS, (1.0, -2.0), 0.4, start_z_m=5.0)
    gusty = SimVehicle(PARAMS, (1.0, -2.0), 0.4, start_z_m=5.0, seed=11,
                       wind=WindModel(3.0, -2.0, gust_std_mps=1.0, gust_time_constant_s=1.0))
    worst = {id(still): (0.0, 0.0), id(gusty): (0.0, 0.0)}
    for _ in range(500):
        for v in (still, gusty):
            v.advance(0.02)
            s = v.state
            dz, dxy = worst[id(v)]
            worst[id(v)] = (max(dz, abs(s.z_m - 5.0)), max(dxy, math.hypot(s.x_m - 1, s.y_m + 2)))
    assert still.t_s == pytest.approx(10.0, abs=1e-12)
    assert worst[id(still)][0] < 1e-6
    assert worst[id(still)][1] < 1e-6
    assert worst[id(gusty)][0] < 0.05
    assert worst[id(gusty)][1] < 0.5
    assert worst[id(gusty)][1] > 0.01  # the gusts really pushed it
    # The hover thrust holds the weight: the accelerometer reads +g along body z.
    fx, fy, fz = still.specific_force_body_mps2
    assert (abs(fx), abs(fy), fz) == (pytest.approx(0, abs=1e-9), pytest.approx(0, abs=1e-9),
                                      pytest.approx(G, rel=1e-9))


def test_disarmed_on_the_ground_stays_there() -> None:
    v = SimVehicle(PARAMS, (3.0, 4.0), 1.0)
    assert isinstance(v.setpoint, Idle)
    assert v.on_ground
    v.advance(5.0)
    s = v.state
    assert (s.x_m, s.y_m, s.z_m, s.vz_mps, s.psi_rad) == (3.0, 4.0, 0.0, 0.0, 1.0)
    assert s.motor_rad_s == (0.0, 0.0, 0.0, 0.0)
    assert v.accel_enu_mps2 == (0.0, 0.0, 0.0)
    assert v.specific_force_body_mps2[2] == pytest.approx(G)


def test_takeoff_climbs_at_the_limited_rate_then_holds() -> None:
    v = SimVehicle(PARAMS, (3.0, 4.0), 1.0)
    v.command(takeoff_setpoint(v.state, altitude_m=5.0, climb_rate_mps=1.0))
    peak_climb, drift, accel_up = 0.0, 0.0, 0.0
    while v.t_s < 10.0 - 1e-9:
        v.advance(0.01)
        s = v.state
        peak_climb = max(peak_climb, s.vz_mps)
        drift = max(drift, math.hypot(s.x_m - 3.0, s.y_m - 4.0))
        if v.t_s <= 0.3:
            accel_up = max(accel_up, v.accel_enu_mps2[2])
        if v.t_s == pytest.approx(3.0):
            assert 2.6 < s.z_m < 3.0  # about 1 m/s after a 0.15 s spin-up
    assert 1.0 <= peak_climb < 1.06
    assert accel_up > 1.0
    assert v.state.z_m == pytest.approx(5.0, abs=0.02)
    assert drift < 1e-6
    assert v.state.psi_rad == pytest.approx(1.0, abs=1e-9)


def test_land_descends_at_the_rate_touches_down_and_disarms() -> None:
    v = SimVehicle(PARAMS, (0.0, 0.0), 0.0, start_z_m=3.0)
    v.command(land_setpoint(v.state, descent_rate_mps=0.7))
    v.advance(2.0)
    assert v.state.vz_mps == pytest.approx(-0.7, abs=0.03)
    touchdown = None
    while v.t_s < 8.0 - 1e-9:
        v.advance(0.01)
        if touchdown is None and v.on_ground:
            touchdown = v.t_s
    assert touchdown == pytest.approx(3.0 / 0.7 + 0.2, abs=0.3)
    assert v.state.z_m == 0.0
    v.command(Idle())
    v.advance(0.5)
    assert max(v.state.motor_rad_s) < 1.0
    assert v.on_ground


def test_disarmed_in_the_air_falls_and_stops_at_the_ground() -> None:
    v = SimVehicle(PARAMS, (0.0, 0.0), 0.0, start_z_m=20.0)
    v.command(Idle())
    v.advance(1.0)
    # Motors spin down in ~25 ms, then it falls; drag 0.25 N s/m slows it a little.
    assert 14.9 < v.state.z_m < 15.7
    assert v.accel_enu_mps2[2] == pytest.approx(-G + 0.25 * 8.7 / 1.12, abs=0.1)
    assert abs(v.specific_force_body_mps2[2]) < 2.5  # free fall: the accelerometer reads ~0
    v.advance(3.0)
    assert (v.state.z_m, v.state.vz_mps) == (0.0, 0.0)
    assert v.on_ground
    v.advance(1.0)
    assert v.state.z_m == 0.0


def test_wind_pushes_a_level_vehicle_downwind_as_drag_predicts() -> None:
    v = SimVehicle(PARAMS, (0.0, 0.0), 0.0, start_z_m=5.0, wind=WindModel(3.0, 0.0))
    v.command(AttitudeHold(0.0, 0.0, hold_altitude_m=5.0))
    v.advance(10.0)
    tau = PARAMS.airframe.mass_kg / PARAMS.airframe.drag_xy_n_s_m  # 4.48 s
    x = 3.0 * (10.0 - tau * (1.0 - math.exp(-10.0 / tau)))
    assert v.state.x_m == pytest.approx(x, rel=1e-3)  # 18.0 m
    assert v.state.vx_mps == pytest.approx(3.0 * (1.0 - math.exp(-10.0 / tau)), rel=1e-3)
    assert abs(v.state.y_m) < 1e-6
    assert v.state.z_m == pytest.approx(5.0, abs=0.01)
    # The position hold, by contrast, leans into the same wind and stays.
    held = SimVehicle(PARAMS, (0.0, 0.0), 0.0, start_z_m=5.0, wind=WindModel(3.0, 0.0))
    held.advance(10.0)
    assert abs(held.state.x_m) < 0.05
    assert held.state.theta_rad < -0.05  # pitched into the wind (nose up facing east)


def test_inputs_are_checked() -> None:
    v = SimVehicle(PARAMS, (0.0, 0.0), 0.0)
    for bad in (0.0015, -0.001, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="whole number"):
            v.advance(bad)
    with pytest.raises(ConfigError, match="start_xy_m"):
        SimVehicle(PARAMS, (0.0, 0.0, 1.0), 0.0)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="vx_mps"):
        VelocityYawRate(float("nan"), 0.0, vz_mps=0.0)
    with pytest.raises(ConfigError, match="exactly one"):
        VelocityYawRate(1.0, 0.0, vz_mps=0.0, hold_altitude_m=3.0)
    with pytest.raises(ConfigError, match="exactly one"):
        VelocityYawRate(1.0, 0.0)
    with pytest.raises(ConfigError, match="max_climb_mps"):
        PositionHold(0.0, 0.0, 1.0, 0.0, max_climb_mps=0.0)
    with pytest.raises(ConfigError, match="command"):
        v.command("takeoff")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="start_z_m"):
        SimVehicle(PARAMS, (0.0, 0.0), 0.0, start_z_m=-1.0)
    with pytest.raises(ConfigError, match=r"start_xy_m\[1\]"):
        SimVehicle(PARAMS, (0.0, math.inf), 0.0)
    v.advance(0.0)
    assert v.t_s == 0.0


def test_setpoints_are_saturated_to_the_vehicle_limits() -> None:
    v = SimVehicle(PARAMS, (0.0, 0.0), 0.0, start_z_m=20.0)
    v.command(VelocityYawRate(0.0, 50.0, vz_mps=-30.0, yaw_rate_rad_s=40.0))
    v.advance(6.0)
    c = PARAMS.control
    assert v.state.vy_mps == pytest.approx(c.max_speed_xy_mps, rel=0.02)
    assert v.state.vz_mps == pytest.approx(-c.max_descent_mps, rel=0.02)
    assert v.state.psi_dot_rad_s == pytest.approx(c.max_yaw_rate_rad_s, rel=0.02)
    assert abs(v.state.phi_rad) <= math.radians(c.max_tilt_deg) + 1e-6


def test_bench_script_prints_one_json_object() -> None:
    out = subprocess.run(
        [sys.executable, str(REPO / "bench" / "bench_sitl_physics.py"), "--tiny"],
        capture_output=True, text=True, timeout=120, check=True,
    )
    result = json.loads(out.stdout)
    assert result["bench"] == "sitl_physics"
    # Shape and sanity only: speed targets live in the bench, not in a test on a shared machine.
    keys = {"scalar_rk4_step_us", "scalar_control_update_us", "batch_rk4_step_us",
            "batch_vehicle_steps_per_s", "batch_closed_loop_vehicle_steps_per_s",
            "simvehicle_realtime_factor", "simvehicle_realtime_factor_control_1khz"}
    assert keys <= set(result)
    assert keys == set(result["cpu"])
    assert set(result["batch_rk4_step_us"]) == {"1", "100", "10000"}
    for figures in (result, result["cpu"]):
        assert figures["scalar_rk4_step_us"] > 0.0
        assert figures["batch_vehicle_steps_per_s"]["10000"] > 0.0
        assert figures["simvehicle_realtime_factor"] > 0.0


def test_armed_on_the_ground_nothing_moves_or_winds_up() -> None:
    v = SimVehicle(PARAMS, (2.0, 1.0), 0.5)
    v.command(VelocityYawRate(3.0, 2.0, vz_mps=0.0, yaw_rate_rad_s=1.0))
    v.advance(3.0)
    s = v.state
    assert (s.x_m, s.y_m, s.z_m, s.psi_rad, s.phi_rad, s.theta_rad) == (2.0, 1.0, 0.0, 0.5, 0, 0)
    assert min(s.motor_rad_s) > 0.0  # armed: spinning
    v.command(VelocityYawRate(0.0, 0.0, vz_mps=1.5, yaw_rate_rad_s=1.0))
    peak_rate, peak_tilt = 0.0, 0.0
    for _ in range(300):
        v.advance(0.01)
        peak_rate = max(peak_rate, v.state.psi_dot_rad_s)
        peak_tilt = max(peak_tilt, abs(v.state.phi_rad), abs(v.state.theta_rad))
    assert peak_rate < 1.05  # no integrator wound on the ground kicks the lift-off
    assert peak_tilt < 0.01
    assert v.state.z_m > 3.0


def test_accelerometer_in_steady_flight_reads_gravity_in_body_axes() -> None:
    v = SimVehicle(PARAMS, (0.0, 0.0), 0.0, start_z_m=5.0)
    v.command(VelocityYawRate(2.0, 0.0, hold_altitude_m=5.0))  # forward, east
    v.advance(12.0)
    s = v.state
    assert max(abs(a) for a in v.accel_enu_mps2) < 0.01
    # Drag 0.5 N at 2 m/s is held by a nose-down pitch of atan(0.5 / (m g)) = 2.6 deg.
    assert s.theta_rad == pytest.approx(math.atan(0.25 * 2.0 / (1.12 * G)), abs=0.002)
    fx, fy, fz = v.specific_force_body_mps2
    sth, cth = math.sin(s.theta_rad), math.cos(s.theta_rad)
    sphi, cphi = math.sin(s.phi_rad), math.cos(s.phi_rad)
    assert (fx, fy, fz) == pytest.approx((-G * sth, G * cth * sphi, G * cth * cphi), abs=0.01)
    assert fx < -0.4  # the accelerometer sees the tilt


def test_position_hold_brakes_from_cruise() -> None:
    """The autopilot's brake/hold: a PositionHold at the current point while flying 2 m/s."""
    v = SimVehicle(PARAMS, (0.0, 0.0), 0.0, start_z_m=5.0)
    v.command(VelocityYawRate(2.0, 0.0, hold_altitude_m=5.0))
    v.advance(5.0)
    s = v.state
    v.command(PositionHold(s.x_m, s.y_m, 5.0, s.psi_rad))
    past, settled_s = 0.0, 0.0
    while v.t_s < 11.0 - 1e-9:
        v.advance(0.01)
        d = v.state.x_m - s.x_m
        past = max(past, d)
        if abs(d) > 0.05:
            settled_s = v.t_s - 5.0
    assert 0.3 < past < 0.8  # measured 0.59 m
    assert settled_s < 2.5  # measured 1.85 s
    assert abs(v.state.y_m - s.y_m) < 0.01
