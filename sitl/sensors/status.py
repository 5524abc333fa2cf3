"""The messages ground stations and SDKs look for beyond navigation: time, battery, IMU, RC,
and the setpoint in force (all from the truth; noise-free by design).

PROTOCOL_VERSION (300) is not sent: pymavlink's dialects do not define it, and ArduPilot does
not send it either (a REQUEST_MESSAGE for it is DENIED).

``t_us`` is the SITL's simulation clock. Body axes on the wire are FRD; the vehicle state is the
paper frame (ENU, FLU body, psi CCW from east), converted through ``geoavoid_mav.frames``.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav import frames
from geoavoid_mav.mavlink.messages import time_boot_ms
from sitl.control.setpoints import Land, PositionHold, Setpoint, Trajectory, VelocityYawRate
from sitl.sensors.nav import NavState
from sitl.world import SimWorld

#: SYSTEM_TIME's Unix time at SITL boot: the SITL has no real clock of its own (only the runner
#: reads the wall clock, and only to pace), so every run starts on 2026-01-01 00:00:00 UTC.
BOOT_UNIX_US = 1_767_225_600 * 1_000_000
BATTERY_VOLTAGE_MV = 16_800  # a full 4S pack, as SYS_STATUS reports
EARTH_FIELD_NED_GAUSS = (0.21, 0.01, 0.43)  # about Zurich, where the default home is
SEA_LEVEL_HPA = 1013.25
TEMPERATURE_DEGC = 20.0
UINT16_MAX = 0xFFFF

_NO_POSITION = 0x0007
_NO_VELOCITY = 0x0038
_NO_ACCEL = 0x01C0
_NO_YAW = 0x0400
_NO_YAW_RATE = 0x0800


def system_time(t_us: int) -> mavlink.MAVLink_system_time_message:
    """SYSTEM_TIME: the fixed boot epoch plus the simulated clock."""
    return mavlink.MAVLink_system_time_message(BOOT_UNIX_US + int(t_us), time_boot_ms(t_us))


def battery_status() -> mavlink.MAVLink_battery_status_message:
    """BATTERY_STATUS: a full pack that never drains (the model has no battery), as SYS_STATUS."""
    cells = [BATTERY_VOLTAGE_MV] + [UINT16_MAX] * 9  # the total in [0], the rest unknown
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 0x7FFF, cells,
        -1, -1, -1, 100)


def _pressure_hpa(alt_amsl_m: float) -> float:
    """ISA troposphere: the static pressure at an altitude."""
    return SEA_LEVEL_HPA * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


def _body_frd(s: NavState, specific_force_flu: tuple[float, float, float]) -> tuple[
        tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    """(accelerometer m/s^2, gyro rad/s, magnetometer gauss), FRD body axes."""
    fx, fy, fz = specific_force_flu
    # an accelerometer at rest reads -g along FRD z: the specific force (FLU, +g up) mirrored
    accel = (fx, -fy, -fz)
    gyro = (s.phi_dot_rad_s, -s.theta_dot_rad_s, frames.yawrate_ned_from_omega_enu(s.psi_dot_rad_s))
    yaw = frames.yaw_ned_from_psi_enu(s.psi_rad)
    c, sn = math.cos(yaw), math.sin(yaw)
    n, e, d = EARTH_FIELD_NED_GAUSS
    mag = (c * n + sn * e, -sn * n + c * e, d)  # rotated by the heading only (level vehicle)
    return accel, gyro, mag


def scaled_imu(t_us: int, s: NavState, specific_force_flu: tuple[float, float, float]
               ) -> mavlink.MAVLink_scaled_imu_message:
    """SCALED_IMU: mg, mrad/s, mgauss (FRD), temperature cdegC."""
    accel, gyro, mag = _body_frd(s, specific_force_flu)
    g = 9.80665
    return mavlink.MAVLink_scaled_imu_message(
        time_boot_ms(t_us), *(round(a / g * 1000.0) for a in accel),
        *(round(w * 1000.0) for w in gyro), *(round(m * 1000.0) for m in mag),
        round(TEMPERATURE_DEGC * 100.0))


def highres_imu(t_us: int, world: SimWorld, s: NavState,
                specific_force_flu: tuple[float, float, float]
                ) -> mavlink.MAVLink_highres_imu_message:
    """HIGHRES_IMU: m/s^2, rad/s, gauss (FRD), ISA pressure and altitude, all fields fresh."""
    accel, gyro, mag = _body_frd(s, specific_force_flu)
    alt = world.home_alt_m + s.z_m
    return mavlink.MAVLink_highres_imu_message(
        int(t_us), *accel, *gyro, *mag, _pressure_hpa(alt), 0.0, alt, TEMPERATURE_DEGC,
        0x1FFF)  # bits 0-12: every field updated


def rc_channels(t_us: int) -> mavlink.MAVLink_rc_channels_message:
    """RC_CHANNELS: no transmitter is connected: no channels, every value unused, RSSI unknown."""
    return mavlink.MAVLink_rc_channels_message(time_boot_ms(t_us), 0, *([UINT16_MAX] * 18), 255)


def position_target_local_ned(t_us: int, command: Setpoint
                              ) -> mavlink.MAVLink_position_target_local_ned_message:
    """POSITION_TARGET_LOCAL_NED: the set-point the inner loops fly now, in LOCAL_NED, its
    type_mask saying which fields are in force (everything ignored: motors stopped)."""
    mask = _NO_ACCEL
    pos = vel = (0.0, 0.0, 0.0)
    yaw = yaw_rate = 0.0
    if isinstance(command, VelocityYawRate):
        vz = command.vz_mps if command.vz_mps is not None else 0.0
        vel = frames.ned_from_enu(command.vx_mps, command.vy_mps, vz)
        if command.hold_altitude_m is not None:  # the altitude is held: say where
            pos = (0.0, 0.0, -command.hold_altitude_m)
            mask |= 0x0003 | _NO_YAW
        else:
            mask |= _NO_POSITION | _NO_YAW
        yaw_rate = frames.yawrate_ned_from_omega_enu(command.yaw_rate_rad_s)
    elif isinstance(command, PositionHold | Land):
        z = command.z_m if isinstance(command, PositionHold) else 0.0
        pos = frames.ned_from_enu(command.x_m, command.y_m, z)
        yaw = frames.yaw_ned_from_psi_enu(command.psi_rad)
        if isinstance(command, Land):  # over a point, descending at the landing rate
            vel = (0.0, 0.0, command.descent_rate_mps)
            mask |= 0x0004 | 0x0018 | _NO_YAW_RATE
        else:
            mask |= _NO_VELOCITY | _NO_YAW_RATE
    elif isinstance(command, Trajectory):
        x = command.x_m if command.x_m is not None else 0.0
        y = command.y_m if command.y_m is not None else 0.0
        pos = frames.ned_from_enu(x, y, command.z_m if command.z_m is not None else 0.0)
        vel = frames.ned_from_enu(command.vx_mps, command.vy_mps, command.vz_mps)
        if command.x_m is None:
            mask |= 0x0003
        if command.z_m is None:
            mask |= 0x0004
        if command.psi_rad is None:
            mask |= _NO_YAW
        else:
            yaw = frames.yaw_ned_from_psi_enu(command.psi_rad)
        yaw_rate = frames.yawrate_ned_from_omega_enu(command.yaw_rate_rad_s)
    else:  # Idle (motors stopped) or an attitude hold: no position target in force
        mask = 0x0FFF
    return mavlink.MAVLink_position_target_local_ned_message(
        time_boot_ms(t_us), mavlink.MAV_FRAME_LOCAL_NED, mask, *pos, *vel, 0.0, 0.0, 0.0,
        yaw, yaw_rate)
