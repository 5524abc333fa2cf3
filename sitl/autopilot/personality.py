"""The two autopilot personalities: what differs between PX4 and ArduPilot Copter, one class each.

The core (``sitl.autopilot.core``) owns the flight state (armed, mode, phase) and asks its
personality every question whose answer depends on the autopilot. Nothing else in the SITL
branches on the autopilot.

Parameters each personality registers (names and defaults as the real autopilot's):

- ArduPilot: ``GUID_TIMEOUT`` 3 s (GUIDED velocity setpoints older than this are zeroed),
  ``SYSID_THISMAV`` 1, ``WPNAV_ACCEL`` 250 cm/s^2 and ``PSC_JERK_XY`` 5 m/s^3 (the GUIDED
  velocity shaping, ``sitl.control.shaping``, registered and applied when the vehicle's
  ``control.autopilot_shaping`` is true).
- PX4: ``COM_OF_LOSS_T`` 1 s (OFFBOARD left to AUTO.LOITER when setpoints stop this long),
  ``MIS_TAKEOFF_ALT`` 2.5 m (take-off altitude when MAV_CMD_NAV_TAKEOFF param7 is NaN),
  ``MAV_SYS_ID`` 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.mavlink.modes import ARDUPILOT_MODES, PX4_MODES, FlightMode, ModeTable
from sitl.autopilot.auto import AutoProfile
from sitl.autopilot.guided import SetpointRules
from sitl.control.shaping import ShapingLimits


class Phase(Enum):
    """Where the vehicle is in its flight (EXTENDED_SYS_STATE.landed_state)."""

    ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
    TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
    IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
    LANDING = mavlink.MAV_LANDED_STATE_LANDING


class StreamLossAction(Enum):
    """What the autopilot does when companion setpoints stop in GUIDED / OFFBOARD."""

    ZERO_VELOCITY = "zero_velocity"  # ArduPilot: stay in GUIDED, velocity set to zero
    SWITCH_TO_HOLD = "switch_to_hold"  # PX4: leave OFFBOARD for AUTO.LOITER


@dataclass(frozen=True)
class ParamSpec:
    """A parameter the personality registers: name, default, MAV_PARAM_TYPE, range."""

    name: str
    default: float
    param_type: int
    min_value: float
    max_value: float


@dataclass(frozen=True)
class ModeRequest:
    """A decision about a requested mode: ``result`` is a MAV_RESULT; ``reason`` for STATUSTEXT."""

    result: int
    reason: str = ""


@dataclass(frozen=True)
class FlightView:
    """What a personality may look at to decide: the core's state, read-only."""

    armed: bool
    mode: FlightMode
    phase: Phase
    stream_active: bool  # a valid companion setpoint received within the stream timeout


class Personality(Protocol):
    """The autopilot-specific rules."""

    name: str
    autopilot: int  # HEARTBEAT.autopilot
    modes: ModeTable
    initial_mode: FlightMode
    stream_timeout_param: str  # the parameter holding the setpoint-stream timeout, seconds
    stream_loss_action: StreamLossAction
    mission_home_item: bool  # ArduPilot keeps seq 0 = home
    bytewise_param_encoding: bool  # PX4 PARAM_ENCODE_BYTEWISE, ArduPilot C cast
    takeoff_mode: FlightMode | None  # the mode shown while taking off (None: unchanged)
    mode_after_takeoff: FlightMode | None  # None: stay in the mode the take-off ran in
    setpoints_lift_off: bool  # velocity setpoints with a climb lift an armed vehicle off
    guided_needs_stream: bool  # GUIDED (OFFBOARD) is only entered / armed in with setpoints
    flight_sw_version: int  # AUTOPILOT_VERSION.flight_sw_version: major.minor.patch.type bytes
    setpoint_rules: SetpointRules  # how position targets are decoded (sitl.autopilot.guided)
    refusal_stops: bool  # a refused setpoint in GUIDED stops the vehicle (ArduPilot)
    position_targets_expire: bool  # a position target alone ends with the stream (PX4)
    auto: AutoProfile  # AUTO / MISSION and RTL speeds, the end of a mission
    rtl_alt_param: str  # the return altitude's parameter
    rtl_alt_scale: float  # ... times this is metres (ArduPilot's RTL_ALT is in cm)
    mission_start_needs_command: bool  # ArduPilot: AUTO lifts off only after MISSION_START
    arms_in_mission: bool  # PX4 arms in AUTO.MISSION (and takes off); ArduPilot refuses
    pilot_throttle_modes: frozenset[FlightMode]  # follow the RC throttle (none: descend)
    no_rc_descent_mps: float  # the descent there with the throttle at its minimum
    disarm_delay_param: str  # armed on the ground and idle this long (s): disarm
    landed_disarm_s: float  # a landing touched down this long ago (s): disarm
    request_unknown_result: int  # MAV_RESULT of REQUEST_MESSAGE for a message it cannot send
    interval_unknown_result: int  # ... and of SET_MESSAGE_INTERVAL for one it cannot stream

    def params(self) -> tuple[ParamSpec, ...]:
        """Parameters the core registers with the parameter server."""
        ...

    def check_mode(self, mode: FlightMode, view: FlightView) -> ModeRequest:
        """May the vehicle enter ``mode`` now?"""
        ...

    def check_takeoff(self, view: FlightView) -> ModeRequest:
        """May the vehicle take off now?"""
        ...

    def takeoff_altitude_m(
        self, param7: float, home_alt_m: float, default_alt_m: float
    ) -> tuple[float, str]:
        """Relative take-off altitude from MAV_CMD_NAV_TAKEOFF param7, and a warning or ''."""
        ...

    def shaping_params(self) -> tuple[ParamSpec, ...]:
        """The parameters of :meth:`velocity_shaping`, registered when the shaping is on."""
        ...

    def velocity_shaping(self, param: Callable[[str], float]) -> ShapingLimits | None:
        """The kinematic limits a GUIDED velocity is shaped with (None: not shaped), from
        the parameters (``param`` reads one)."""
        ...

    def accepts_setpoints(self, view: FlightView) -> bool:
        """Are velocity setpoints applied in this state (else only counted toward the stream)?"""
        ...


_EMULATED_IN_AIR = frozenset({FlightMode.GUIDED, FlightMode.HOLD, FlightMode.BRAKE,
                              FlightMode.LAND})
_GROUND_ONLY = frozenset({FlightMode.MANUAL, FlightMode.ALTITUDE, FlightMode.READY})


def _common_mode_check(mode: FlightMode, view: FlightView) -> ModeRequest | None:
    if mode in _GROUND_ONLY and view.phase is not Phase.ON_GROUND:
        return ModeRequest(
            mavlink.MAV_RESULT_DENIED, f"{mode.name} needs a pilot; refused in flight"
        )
    return None


class ArduPilotPersonality:
    """ArduPilot Copter 4.x as seen over MAVLink."""

    name = "ardupilot"
    autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    modes = ARDUPILOT_MODES
    initial_mode = FlightMode.MANUAL  # STABILIZE
    stream_timeout_param = "GUID_TIMEOUT"
    stream_loss_action = StreamLossAction.ZERO_VELOCITY
    mission_home_item = True
    bytewise_param_encoding = False
    takeoff_mode = None  # ArduPilot takes off inside GUIDED
    mode_after_takeoff = None
    setpoints_lift_off = False  # ArduPilot needs MAV_CMD_NAV_TAKEOFF
    guided_needs_stream = False
    flight_sw_version = (4 << 24) | (5 << 16) | (0 << 8) | 255  # 4.5.0 official
    setpoint_rules = SetpointRules.ARDUPILOT
    refusal_stops = True  # ArduCopter answers a bad target with mode_guided.init(true)
    position_targets_expire = False  # GUID_TIMEOUT zeroes velocities; a destination stays
    # WPNAV_SPEED 10 m/s, WPNAV_SPEED_UP 2.5, WPNAV_SPEED_DN 1.5; WPNAV_RADIUS for every item
    auto = AutoProfile(10.0, 2.5, 1.5, hold_at_end=True, radius_from_item=False)
    rtl_alt_param = "RTL_ALT"
    rtl_alt_scale = 0.01
    mission_start_needs_command = True  # no RC throttle: auto_armed only by MISSION_START
    arms_in_mission = False
    # LOITER and ALT_HOLD take the climb rate from the throttle stick (POSHOLD too; it is not
    # emulated); at its minimum that is -PILOT_SPEED_DN (0: PILOT_SPEED_UP, 250 cm/s)
    pilot_throttle_modes = frozenset({FlightMode.HOLD, FlightMode.ALTITUDE})
    no_rc_descent_mps = 2.5
    disarm_delay_param = "DISARM_DELAY"
    # LAND disarms once the land detector holds land_complete: LAND_DETECTOR_TRIGGER_SEC (1 s)
    # of landed conditions, then ModeLand::run disarms at once
    landed_disarm_s = 1.0
    # GCS_MAVLINK::handle_command_request_message: no ap_message for the id -> FAILED; the
    # real 4.6.2 answers SET_MESSAGE_INTERVAL for an unknown id DENIED
    request_unknown_result = mavlink.MAV_RESULT_FAILED
    interval_unknown_result = mavlink.MAV_RESULT_DENIED

    def params(self) -> tuple[ParamSpec, ...]:
        return (
            ParamSpec("GUID_TIMEOUT", 3.0, mavlink.MAV_PARAM_TYPE_REAL32, 0.1, 5.0),
            ParamSpec("SYSID_THISMAV", 1, mavlink.MAV_PARAM_TYPE_INT16, 1, 255),
            ParamSpec("RTL_ALT", 1500, mavlink.MAV_PARAM_TYPE_INT32, 30, 300000),
            ParamSpec("DISARM_DELAY", 10, mavlink.MAV_PARAM_TYPE_INT8, 0, 127),
        )

    def shaping_params(self) -> tuple[ParamSpec, ...]:
        # AC_PosControl's GUIDED velocity shaping (ArduCopter 4.6.2 defaults and ranges)
        return (
            ParamSpec("WPNAV_ACCEL", 250.0, mavlink.MAV_PARAM_TYPE_REAL32, 50.0, 500.0),
            ParamSpec("PSC_JERK_XY", 5.0, mavlink.MAV_PARAM_TYPE_REAL32, 1.0, 20.0),
        )

    def check_mode(self, mode: FlightMode, view: FlightView) -> ModeRequest:
        refused = _common_mode_check(mode, view)
        if refused is not None:
            return refused
        if mode is FlightMode.TAKEOFF:
            return ModeRequest(mavlink.MAV_RESULT_DENIED, "no TAKEOFF mode on ArduPilot")
        return ModeRequest(mavlink.MAV_RESULT_ACCEPTED)

    def check_takeoff(self, view: FlightView) -> ModeRequest:
        if view.mode is not FlightMode.GUIDED:
            return ModeRequest(mavlink.MAV_RESULT_FAILED, "Takeoff: switch to GUIDED first")
        if not view.armed:
            return ModeRequest(mavlink.MAV_RESULT_FAILED, "Takeoff: arm first")
        return ModeRequest(mavlink.MAV_RESULT_ACCEPTED)

    def takeoff_altitude_m(
        self, param7: float, home_alt_m: float, default_alt_m: float  # noqa: ARG002
    ) -> tuple[float, str]:
        # ArduPilot: param7 is the altitude above home.
        if not math.isfinite(param7):
            return default_alt_m, "Takeoff: param7 NaN; using default altitude"
        return param7, ""

    def velocity_shaping(self, param: Callable[[str], float]) -> ShapingLimits | None:
        # AC_PosControl::input_vel_accel_xy: WPNAV_ACCEL (cm/s^2) and PSC_JERK_XY (m/s^3)
        return ShapingLimits(param("WPNAV_ACCEL") / 100.0, param("PSC_JERK_XY"))

    def accepts_setpoints(self, view: FlightView) -> bool:
        return view.armed and view.mode is FlightMode.GUIDED and view.phase is Phase.IN_AIR


class Px4Personality:
    """PX4 1.14+ multicopter as seen over MAVLink."""

    name = "px4"
    autopilot = mavlink.MAV_AUTOPILOT_PX4
    modes = PX4_MODES
    initial_mode = FlightMode.HOLD  # AUTO.LOITER, PX4's default with a position estimate
    stream_timeout_param = "COM_OF_LOSS_T"
    stream_loss_action = StreamLossAction.SWITCH_TO_HOLD
    mission_home_item = False
    bytewise_param_encoding = True
    takeoff_mode = FlightMode.TAKEOFF
    mode_after_takeoff = FlightMode.HOLD
    setpoints_lift_off = True  # OFFBOARD with a climb setpoint takes off
    guided_needs_stream = True
    flight_sw_version = (1 << 24) | (14 << 16) | (0 << 8) | 255  # 1.14.0 release
    setpoint_rules = SetpointRules.PX4
    refusal_stops = False  # PX4 logs and drops the message; the last setpoint stays
    position_targets_expire = True  # COM_OF_LOSS_T applies to every offboard setpoint
    # MPC_XY_CRUISE 5 m/s, MPC_Z_V_AUTO_UP 3, MPC_Z_V_AUTO_DN 1.5; NAV_ACC_RAD or param2
    auto = AutoProfile(5.0, 3.0, 1.5, hold_at_end=False, radius_from_item=True)
    rtl_alt_param = "RTL_RETURN_ALT"
    rtl_alt_scale = 1.0
    mission_start_needs_command = False
    arms_in_mission = True
    pilot_throttle_modes: frozenset[FlightMode] = frozenset()  # AUTO.LOITER needs no RC
    no_rc_descent_mps = 0.0
    disarm_delay_param = "COM_DISARM_PRFLT"
    # the land detector's landed state, then COM_DISARM_LAND (default 2 s) before disarming
    landed_disarm_s = 2.0
    # MavlinkReceiver: REQUEST_MESSAGE without a stream for the id -> DENIED; the real 1.15.4
    # answers SET_MESSAGE_INTERVAL for an unknown id FAILED
    request_unknown_result = mavlink.MAV_RESULT_DENIED
    interval_unknown_result = mavlink.MAV_RESULT_FAILED

    def params(self) -> tuple[ParamSpec, ...]:
        return (
            ParamSpec("COM_OF_LOSS_T", 1.0, mavlink.MAV_PARAM_TYPE_REAL32, 0.0, 60.0),
            ParamSpec("MIS_TAKEOFF_ALT", 2.5, mavlink.MAV_PARAM_TYPE_REAL32, 1.0, 100.0),
            ParamSpec("MAV_SYS_ID", 1, mavlink.MAV_PARAM_TYPE_INT32, 1, 255),
            ParamSpec("RTL_RETURN_ALT", 60.0, mavlink.MAV_PARAM_TYPE_REAL32, 0.0, 150.0),
            ParamSpec("COM_DISARM_PRFLT", 10.0, mavlink.MAV_PARAM_TYPE_REAL32, -1.0, 20.0),
        )

    def check_mode(self, mode: FlightMode, view: FlightView) -> ModeRequest:
        refused = _common_mode_check(mode, view)
        if refused is not None:
            return refused
        if mode is FlightMode.BRAKE:
            return ModeRequest(mavlink.MAV_RESULT_DENIED, "no BRAKE mode on PX4")
        if mode is FlightMode.GUIDED and self.guided_needs_stream and not view.stream_active:
            # PX4 enters OFFBOARD only while the setpoint stream is alive
            return ModeRequest(
                mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "OFFBOARD: no setpoint stream"
            )
        if mode is FlightMode.TAKEOFF:
            return self.check_takeoff(view)
        return ModeRequest(mavlink.MAV_RESULT_ACCEPTED)

    def check_takeoff(self, view: FlightView) -> ModeRequest:
        if not view.armed:
            return ModeRequest(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "Takeoff: arm first")
        return ModeRequest(mavlink.MAV_RESULT_ACCEPTED)

    def takeoff_altitude_m(
        self, param7: float, home_alt_m: float, default_alt_m: float
    ) -> tuple[float, str]:
        # PX4: param7 is AMSL; NaN means MIS_TAKEOFF_ALT above home.
        if not math.isfinite(param7):
            return default_alt_m, ""
        relative = param7 - home_alt_m
        if relative < 1.0:
            # STATUSTEXT holds 50 characters
            return default_alt_m, "Takeoff: param7 is AMSL; using MIS_TAKEOFF_ALT"
        return relative, ""

    def shaping_params(self) -> tuple[ParamSpec, ...]:
        return ()

    def velocity_shaping(self, param: Callable[[str], float]) -> ShapingLimits | None:  # noqa: ARG002
        # not modelled: PX4 1.15 OFFBOARD hands a velocity to its velocity PID unshaped
        # (MPC_XY_VEL_P_ACC 1.8 /s), which our cascade's velocity loop stands in for
        return None

    def accepts_setpoints(self, view: FlightView) -> bool:
        return view.armed and view.mode is FlightMode.GUIDED


PERSONALITIES: dict[str, type[ArduPilotPersonality] | type[Px4Personality]] = {
    "ardupilot": ArduPilotPersonality,
    "px4": Px4Personality,
}
