"""Companion position targets as PX4 and ArduPilot Copter read them: one decoder per message.

A SET_POSITION_TARGET_LOCAL_NED or SET_POSITION_TARGET_GLOBAL_INT becomes a
:class:`CompanionSetpoint` in the paper frame (ENU, z up, heading CCW from east), or a refusal
reason. The rules are the autopilots' own receive handlers (PX4 1.14/1.15
``MavlinkReceiver::handle_message_set_position_target_local_ned`` / ``_global_int``; ArduCopter
4.5/4.6 ``GCS_MAVLINK_Copter::handle_message_set_position_target_local_ned`` / ``_global_int``
and ``ModeGuided::set_yaw_state``):

ArduPilot
    A group (position bits 0-2, velocity 3-5, acceleration 6-8) is ignored when any of its bits
    is set. Accepted: position; velocity; position + velocity (an acceleration given with
    them is a feed-forward this SITL does not model). Frames LOCAL_NED (from the origin =
    home), LOCAL_OFFSET_NED (position from where the vehicle is), BODY_NED and
    BODY_OFFSET_NED (position and velocity forward/right/down of the current heading, the
    position from where the vehicle is, the yaw relative to the current heading). Global:
    GLOBAL(_INT) AMSL, GLOBAL_RELATIVE_ALT(_INT) above home, GLOBAL_TERRAIN_ALT(_INT) above
    the (flat) ground; velocity NED. Yaw ignored and yaw rate ignored: the heading follows the
    direction of travel (``WP_YAW_BEHAVIOR`` 2, look at the next waypoint) when it is faster
    than 0.5 m/s, else it is held. Refused (ArduPilot's ``mode_guided.init(true)``: the
    vehicle stops where it is): any other frame, no position and no velocity, acceleration
    only, force with an acceleration, a bad latitude / longitude.
PX4
    Each field is used unless its bit is set. Frames LOCAL_NED and BODY_NED (velocity
    forward/right/down of the current heading; a position there is dropped, as PX4 sets it
    NaN; the yaw stays absolute); global GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT,
    GLOBAL_TERRAIN_ALT_INT. Yaw and yaw rate both ignored: the heading is held. Refused (PX4
    logs and drops the message; the previous setpoint stays, the stream is not fed): any
    other frame, nothing usable ("invalid"), force with an acceleration.

Both: the horizontal pair (x, y / vx, vy) must be given together, each axis needs a position
or a velocity, an acceleration-only target is refused as not emulated, and a non-finite
position or velocity in a used field is refused (never guessed). A NaN yaw or yaw rate means
"not set" (PX4's rule; MAVSDK sends yaw NaN for "no yaw", and the real ArduCopter 4.6.2 held
its heading for it): with neither left, the heading is held.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav import frames
from geoavoid_mav.mavlink.messages import TYPE_MASK_VELOCITY_YAW_RATE
from sitl.sensors.nav import NavState
from sitl.world import SimWorld


class SetpointRules(Enum):
    """Whose receive rules decode a position target."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


_X, _Y, _Z = 0x001, 0x002, 0x004
_VX, _VY, _VZ = 0x008, 0x010, 0x020
_ACC = 0x040 | 0x080 | 0x100
_FORCE = 0x200
_YAW = 0x400
_YAW_RATE = 0x800
LOOK_AHEAD_MIN_SPEED_MPS = 0.5  # ArduPilot turns to the travel direction above 5 % of 10 m/s


@dataclass(frozen=True)
class CompanionSetpoint:
    """An accepted companion setpoint, paper frame: m, m/s ENU (z up), heading CCW from east.

    ``vx_mps`` .. ``omega_rad_s`` are the velocity and yaw-rate (feed-forward) parts, 0 where
    the message gave none; ``x_m``/``y_m`` (both or neither) and ``z_m`` (above home) the
    position target, ``psi_rad`` the heading target (None: none). ``velocity``: the message
    carried a velocity (ArduPilot's GUID_TIMEOUT zeroes it; a position alone never times out).
    """

    time_boot_ms: int
    received_step: int
    vx_mps: float
    vy_mps: float
    vz_mps: float
    omega_rad_s: float
    x_m: float | None = None
    y_m: float | None = None
    z_m: float | None = None
    psi_rad: float | None = None
    velocity: bool = True

    @property
    def velocity_yaw_rate(self) -> bool:
        """Velocity and yaw rate only: the companion's contract setpoint (0x05C7)."""
        return self.x_m is None and self.z_m is None and self.psi_rad is None

    @property
    def has_position(self) -> bool:
        return self.x_m is not None or self.z_m is not None


@dataclass(frozen=True)
class _Fields:
    """The used fields of one message, NED, None where ignored."""

    north_m: float | None
    east_m: float | None
    down_m: float | None
    vn_mps: float | None
    ve_mps: float | None
    vd_mps: float | None
    yaw_rad: float | None
    yaw_rate_rad_s: float | None
    acceleration: bool
    yaw_nan: bool = False  # a yaw or yaw rate given as NaN: "not set", the heading held


class _Frame(Enum):
    ABSOLUTE = "absolute"  # LOCAL_NED or a converted global position
    OFFSET = "offset"  # position from the vehicle, axes NED
    BODY = "body"  # position from the vehicle and velocity along the heading


_LOCAL_FRAMES: dict[SetpointRules, dict[int, _Frame]] = {
    SetpointRules.ARDUPILOT: {
        mavlink.MAV_FRAME_LOCAL_NED: _Frame.ABSOLUTE,
        mavlink.MAV_FRAME_LOCAL_OFFSET_NED: _Frame.OFFSET,
        mavlink.MAV_FRAME_BODY_NED: _Frame.BODY,
        mavlink.MAV_FRAME_BODY_OFFSET_NED: _Frame.BODY,
    },
    SetpointRules.PX4: {
        mavlink.MAV_FRAME_LOCAL_NED: _Frame.ABSOLUTE,
        mavlink.MAV_FRAME_BODY_NED: _Frame.BODY,
    },
}

# Global frames -> does the altitude count from home (True) or from mean sea level (False).
# The world is flat at the home altitude, so terrain altitude is altitude above home.
_GLOBAL_FRAMES: dict[SetpointRules, dict[int, bool]] = {
    SetpointRules.ARDUPILOT: {
        mavlink.MAV_FRAME_GLOBAL: False, mavlink.MAV_FRAME_GLOBAL_INT: False,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: True,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: True,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT: True,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: True,
    },
    SetpointRules.PX4: {
        mavlink.MAV_FRAME_GLOBAL_INT: False,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: True,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: True,
    },
}


def _used(mask: int, bit: int, value: float) -> float | None:
    return None if mask & bit else float(value)


def _fields(rules: SetpointRules, mask: int, pos: tuple[float, float, float],
            vel: tuple[float, float, float], yaw: float, yaw_rate: float) -> _Fields | str:
    """The used fields under each autopilot's mask rules, or a refusal reason."""
    if rules is SetpointRules.ARDUPILOT:
        # ArduPilot: any bit of a group set ignores the whole group
        pos_mask = _X | _Y | _Z if mask & (_X | _Y | _Z) else 0
        vel_mask = _VX | _VY | _VZ if mask & (_VX | _VY | _VZ) else 0
        acc = not mask & _ACC
    else:
        pos_mask, vel_mask = mask & (_X | _Y | _Z), mask & (_VX | _VY | _VZ)
        acc = (mask & _ACC) != _ACC
    m = pos_mask | vel_mask | (mask & (_YAW | _YAW_RATE))
    f = _Fields(_used(m, _X, pos[0]), _used(m, _Y, pos[1]), _used(m, _Z, pos[2]),
                _used(m, _VX, vel[0]), _used(m, _VY, vel[1]), _used(m, _VZ, vel[2]),
                _used(m, _YAW, yaw), _used(m, _YAW_RATE, yaw_rate), acc)
    if not all(math.isfinite(v) for v in (f.yaw_rad, f.yaw_rate_rad_s) if v is not None):
        # MAVSDK sends yaw NaN (bit clear) for "no yaw": PX4 reads NaN as unset, and the real
        # ArduCopter 4.6.2 held its heading for it (measured with MAVSDK's set_velocity_ned)
        f = replace(f, yaw_rad=f.yaw_rad if f.yaw_rad is not None and math.isfinite(f.yaw_rad)
                    else None,
                    yaw_rate_rad_s=f.yaw_rate_rad_s if f.yaw_rate_rad_s is not None
                    and math.isfinite(f.yaw_rate_rad_s) else None, yaw_nan=True)
    values = (f.north_m, f.east_m, f.down_m, f.vn_mps, f.ve_mps, f.vd_mps, f.yaw_rad,
              f.yaw_rate_rad_s)
    if not all(math.isfinite(v) for v in values if v is not None):
        return "non-finite value"
    if acc and mask & _FORCE:
        return "force not supported"
    has_pos = f.north_m is not None or f.east_m is not None or f.down_m is not None
    has_vel = f.vn_mps is not None or f.ve_mps is not None or f.vd_mps is not None
    if not has_pos and not has_vel:
        return "acceleration only (not emulated)" if acc else "no position or velocity"
    if rules is SetpointRules.ARDUPILOT and has_pos and not has_vel and acc:
        return "position + acceleration"  # ArduCopter's else-branch: "input is not valid"
    if (f.north_m is None) != (f.east_m is None) or (f.vn_mps is None) != (f.ve_mps is None):
        return f"type_mask 0x{mask:04X}: x and y apart"
    if f.north_m is None and f.vn_mps is None:
        return f"type_mask 0x{mask:04X}: no horizontal target"
    if f.down_m is None and f.vd_mps is None:
        return f"type_mask 0x{mask:04X}: no vertical target"
    return f


def _setpoint(rules: SetpointRules, frame: _Frame, f: _Fields, state: NavState,
              stamp_ms: int, step: int) -> CompanionSetpoint:
    """The fields placed in the world (frame), the yaw rules applied, converted to ENU."""
    yaw_now = frames.yaw_ned_from_psi_enu(state.psi_rad)
    c, s = math.cos(yaw_now), math.sin(yaw_now)
    north_now, east_now, down_now = frames.ned_from_enu(state.x_m, state.y_m, state.z_m)
    north, east, down = f.north_m, f.east_m, f.down_m
    vn, ve = f.vn_mps, f.ve_mps
    if frame is _Frame.BODY:
        if north is not None and east is not None:
            north, east = c * north - s * east, s * north + c * east
        if vn is not None and ve is not None:
            vn, ve = c * vn - s * ve, s * vn + c * ve
    if frame in (_Frame.BODY, _Frame.OFFSET):
        if north is not None and east is not None:
            north, east = north + north_now, east + east_now
        if down is not None:
            down += down_now
    yaw = f.yaw_rad
    if yaw is not None and frame is _Frame.BODY and rules is SetpointRules.ARDUPILOT:
        yaw += yaw_now  # ArduPilot: a body-frame yaw is relative to the current heading
    x, y, z = frames.enu_from_ned(north or 0.0, east or 0.0, down or 0.0)
    vx, vy, vz = frames.enu_from_ned(vn or 0.0, ve or 0.0, f.vd_mps or 0.0)
    omega = 0.0 if f.yaw_rate_rad_s is None else frames.omega_enu_from_yawrate_ned(
        f.yaw_rate_rad_s)
    psi = None if yaw is None else frames.wrap_pi(frames.psi_enu_from_yaw_ned(yaw))
    if yaw is None and f.yaw_rate_rad_s is None and f.yaw_nan:
        psi = float(frames.wrap_pi(state.psi_rad))
    elif yaw is None and f.yaw_rate_rad_s is None:
        psi = _default_heading(rules, state, x if north is not None else None,
                               y if east is not None else None, vx, vy)
    return CompanionSetpoint(
        stamp_ms, step, vx, vy, vz, omega,
        x_m=x if north is not None else None, y_m=y if east is not None else None,
        z_m=z if down is not None else None, psi_rad=psi, velocity=vn is not None)


def _default_heading(rules: SetpointRules, state: NavState, x_m: float | None,
                     y_m: float | None, vx_mps: float, vy_mps: float) -> float | None:
    """The heading when the message sets neither yaw nor yaw rate."""
    if rules is SetpointRules.ARDUPILOT:
        # WP_YAW_BEHAVIOR 2: face the direction of travel (the velocity, else the target)
        if math.hypot(vx_mps, vy_mps) > LOOK_AHEAD_MIN_SPEED_MPS:
            return math.atan2(vy_mps, vx_mps)
        if x_m is not None and y_m is not None:
            dx, dy = x_m - state.x_m, y_m - state.y_m
            if math.hypot(dx, dy) > LOOK_AHEAD_MIN_SPEED_MPS:
                return math.atan2(dy, dx)
    # PX4, and a slow ArduPilot target: hold the heading
    return float(frames.wrap_pi(state.psi_rad))


def _velocity_yaw_rate(msg: mavlink.MAVLink_message, frame: _Frame, state: NavState,
                       step: int) -> CompanionSetpoint | str:
    """0x05C7 in LOCAL_NED or a body frame: what the generic decoding gives, without its cost
    (both autopilots read it alike: velocity, rotated by the heading in a body frame)."""
    vn, ve, vd, rate = float(msg.vx), float(msg.vy), float(msg.vz), float(msg.yaw_rate)
    if not (math.isfinite(vn) and math.isfinite(ve) and math.isfinite(vd)):
        return "non-finite value"
    if frame is _Frame.BODY:
        yaw = frames.yaw_ned_from_psi_enu(state.psi_rad)
        c, s = math.cos(yaw), math.sin(yaw)
        vn, ve = c * vn - s * ve, s * vn + c * ve
    vx, vy, vz = frames.enu_from_ned(vn, ve, vd)
    return CompanionSetpoint(int(msg.time_boot_ms), step, vx, vy, vz,
                             frames.omega_enu_from_yawrate_ned(rate))


def decode_local_ned(msg: mavlink.MAVLink_message, rules: SetpointRules, state: NavState,
                     step: int) -> CompanionSetpoint | str:
    """SET_POSITION_TARGET_LOCAL_NED -> a setpoint, or why it is refused."""
    frame = _LOCAL_FRAMES[rules].get(int(msg.coordinate_frame))
    if frame is None:
        return f"coordinate_frame {int(msg.coordinate_frame)}"
    mask = int(msg.type_mask)
    if (mask == TYPE_MASK_VELOCITY_YAW_RATE and frame is not _Frame.OFFSET
            and math.isfinite(msg.yaw_rate)):
        return _velocity_yaw_rate(msg, frame, state, step)  # the service's, every period
    if frame is _Frame.BODY and rules is SetpointRules.PX4:
        mask |= _X | _Y | _Z  # PX4 sets a body-frame position NaN: velocity only
    f = _fields(rules, mask, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), msg.yaw,
                msg.yaw_rate)
    if isinstance(f, str):
        return f
    return _setpoint(rules, frame, f, state, int(msg.time_boot_ms), step)


def decode_global_int(msg: mavlink.MAVLink_message, rules: SetpointRules, state: NavState,
                      world: SimWorld, step: int) -> CompanionSetpoint | str:
    """SET_POSITION_TARGET_GLOBAL_INT -> a setpoint (local through ``frames``), or a reason."""
    above_home = _GLOBAL_FRAMES[rules].get(int(msg.coordinate_frame))
    if above_home is None:
        return f"coordinate_frame {int(msg.coordinate_frame)}"
    lat_deg, lon_deg = int(msg.lat_int) / 1e7, int(msg.lon_int) / 1e7
    mask = int(msg.type_mask)
    if not mask & (_X | _Y) and not (abs(lat_deg) <= 90.0 and abs(lon_deg) <= 180.0):
        return "latitude / longitude out of range"
    alt_amsl_m = float(msg.alt) + (world.home_alt_m if above_home else 0.0)
    north, east, down = frames.local_ned_from_geodetic(
        lat_deg, lon_deg, alt_amsl_m, world.home_lat_deg, world.home_lon_deg, world.home_alt_m)
    f = _fields(rules, mask, (north, east, down), (msg.vx, msg.vy, msg.vz), msg.yaw,
                msg.yaw_rate)
    if isinstance(f, str):
        return f
    return _setpoint(rules, _Frame.ABSOLUTE, f, state, int(msg.time_boot_ms), step)


__all__ = ["CompanionSetpoint", "SetpointRules", "decode_global_int", "decode_local_ned"]
