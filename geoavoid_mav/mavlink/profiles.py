"""Every PX4 / ArduPilot difference the client side knows, one class per autopilot.

Picked from HEARTBEAT.autopilot (:func:`profile_for_autopilot`) or by name
(:func:`profile_by_name`, ``px4`` / ``ardupilot``). Mode numbers and the custom_mode packing
come from :mod:`geoavoid_mav.mavlink.modes`; this module says which modes and commands each
autopilot wants for each step of a flight:

==========================  ===========================================  ===========================
step                        PX4                                          ArduPilot Copter
==========================  ===========================================  ===========================
before arming               nothing                                      DO_SET_MODE GUIDED (1, 4)
arm                         COMPONENT_ARM_DISARM param1 = 1              same
take off                    NAV_TAKEOFF, param7 = AMSL altitude (home    NAV_TAKEOFF, param7 =
                            AMSL + h) or NaN = MIS_TAKEOFF_ALT           relative altitude h
companion control           stream setpoints >= 1 s, then DO_SET_MODE    already GUIDED
                            (1, 6) OFFBOARD
hold                        DO_SET_MODE (1, 4, 3) AUTO.LOITER            DO_SET_MODE BRAKE (1, 17)
                                                                         (LOITER (1, 5) needs RC)
land                        DO_SET_MODE (1, 4, 6) AUTO.LAND              DO_SET_MODE LAND (1, 9)
mission seq 0               first item                                   home
velocity response tau       (1 + MPC_XY_VEL_D_ACC) / MPC_XY_VEL_P_ACC    WPNAV_ACCEL / PSC_JERK_XY
                            (0.67 s by default)                          (0.5 s by default)
==========================  ===========================================  ===========================

A mode counts only when a HEARTBEAT's custom_mode shows it (never because a command was
ACKed): :meth:`AutopilotProfile.is_offboard` and :meth:`AutopilotProfile.is_hold` read the
heartbeat, and refuse one that is not from this autopilot or lacks
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Protocol, cast

from geoavoid_mav.errors import ConfigError, LinkError
from geoavoid_mav.mavlink.command_spec import CommandSpec
from geoavoid_mav.mavlink.messages import AUTOPILOT_COMPONENT_ID, SYSTEM_ID, mavlink
from geoavoid_mav.mavlink.modes import (
    ARDUPILOT_MODES,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_AUTOPILOT_PX4,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    PX4_MODES,
    FlightMode,
    ModeTable,
    is_armed,
)
from geoavoid_mav.mavlink.typed import Heartbeat, Message

Target = tuple[int, int]
_AUTOPILOT = (SYSTEM_ID, AUTOPILOT_COMPONENT_ID)


class ShapingLaw(Enum):
    """How an autopilot's parameters set the time constant of its velocity-setpoint response."""

    #: ArduCopter 4.6 GUIDED: AC_PosControl's ``shape_vel_accel_xy`` corrects the velocity
    #: error with gain ``jerk / accel``, so tau = accel / jerk (WPNAV_ACCEL / PSC_JERK_XY).
    ACCEL_OVER_JERK = "accel/jerk"
    #: PX4 1.15 OFFBOARD velocity: PositionControl's velocity PID asks
    #: ``a = P (v_sp - v) + I - D dv/dt`` (D on the measured acceleration), a first-order
    #: answer ``(1 + D) dv/dt = P (v_sp - v)``, so tau = (1 + D) / P
    #: (MPC_XY_VEL_P_ACC, MPC_XY_VEL_D_ACC; 1.2 / 1.8 = 0.67 s by default).
    VELOCITY_PD = "(1+D)/P"


@dataclass(frozen=True)
class ResponseParams:
    """The two autopilot parameters that shape its answer to a companion's velocity setpoint.

    ``first`` / ``second`` are read before a flight and turned into one time constant by
    ``law`` (:class:`ShapingLaw`): ArduCopter's acceleration limit (WPNAV_ACCEL, cm/s/s) and
    jerk limit (PSC_JERK_XY, m/s/s/s); PX4's velocity-loop P and D gains. ``first_scale``
    converts the first parameter's unit (WPNAV_ACCEL cm/s/s -> m/s/s).
    """

    law: ShapingLaw
    first: str
    second: str
    first_scale: float = 1.0

    @property
    def names(self) -> tuple[str, str]:
        """The parameters to read, in the order :meth:`shaping_time_constant_s` takes them."""
        return (self.first, self.second)

    def shaping_time_constant_s(self, first: float, second: float) -> float:
        """The response time constant in seconds; NaN for values that do not make one."""
        a = first * self.first_scale
        b = second
        if not (math.isfinite(a) and math.isfinite(b)):
            return math.nan
        if self.law is ShapingLaw.ACCEL_OVER_JERK:
            return a / b if a > 0.0 and b > 0.0 else math.nan
        # VELOCITY_PD: a = P, b = D (D >= 0; a negative D would be an unstable loop).
        return (1.0 + b) / a if a > 0.0 and b >= 0.0 else math.nan


class AutopilotProfile(Protocol):
    """What differs between autopilots, as the service and the CLI need it.

    Attributes:
        name: ``px4`` or ``ardupilot`` (the ``--autopilot`` spelling).
        autopilot: MAV_AUTOPILOT of the heartbeat.
        modes: the mode table of :mod:`~geoavoid_mav.mavlink.modes`.
        mode_before_arm: GUIDED must be entered on the ground before arming (ArduPilot).
        stream_before_offboard_s: seconds setpoints must stream before the offboard request
            (PX4 refuses OFFBOARD otherwise; 0 for ArduPilot).
        home_item_at_seq0: mission item 0 is the home position (ArduPilot), not a waypoint.
        hold_mode: the mode :meth:`hold` asks for.
        offboard_loss_param: the autopilot parameter that says how long (seconds) the last
            offboard / GUIDED setpoint is flown once the stream stops (PX4 COM_OF_LOSS_T,
            default 1 s, then its failsafe mode; ArduPilot GUID_TIMEOUT, default 3 s, then the
            velocity is zeroed); the service checks it before a flight.
        waypoint_params_kept: the NAV_WAYPOINT params the autopilot stores (ArduCopter keeps
            only param1, the delay: AP_Mission drops param2-4 outside ArduPlane; PX4 drops
            param3), so the read-back does not expect the others back.
        response: the parameters of its velocity-setpoint shaping, read before a flight so
            the service leads it (None: not known for this autopilot; GA_LEAD_T alone).
    """

    name: str
    autopilot: int
    modes: ModeTable
    mode_before_arm: bool
    stream_before_offboard_s: float
    home_item_at_seq0: bool
    hold_mode: FlightMode
    offboard_loss_param: str
    waypoint_params_kept: tuple[str, ...]
    response: ResponseParams | None

    def flight_mode(self, heartbeat: Message) -> FlightMode: ...
    def mode_name(self, heartbeat: Message) -> str: ...
    def is_armed(self, heartbeat: Message) -> bool: ...
    def is_offboard(self, heartbeat: Message) -> bool: ...
    def is_hold(self, heartbeat: Message) -> bool: ...
    def set_mode(self, mode: FlightMode, target: Target = _AUTOPILOT) -> CommandSpec: ...
    def arm(self, target: Target = _AUTOPILOT) -> tuple[CommandSpec, ...]: ...
    def disarm(self, target: Target = _AUTOPILOT) -> tuple[CommandSpec, ...]: ...
    def takeoff(
        self, altitude_m: float, home_alt_amsl_m: float | None = None, target: Target = _AUTOPILOT
    ) -> tuple[CommandSpec, ...]: ...
    def enter_offboard(self, target: Target = _AUTOPILOT) -> tuple[CommandSpec, ...]: ...
    def hold(self, target: Target = _AUTOPILOT) -> tuple[CommandSpec, ...]: ...
    def land(self, target: Target = _AUTOPILOT) -> tuple[CommandSpec, ...]: ...


class _CommonProfile:
    """Behaviour both autopilots share; subclasses set the class attributes."""

    name: str
    autopilot: int
    modes: ModeTable
    mode_before_arm: bool
    stream_before_offboard_s: float
    home_item_at_seq0: bool
    hold_mode: FlightMode
    offboard_loss_param: str
    waypoint_params_kept: tuple[str, ...]
    response: ResponseParams | None
    #: Modes :meth:`is_hold` accepts (all hold position with no companion input).
    hold_modes: frozenset[FlightMode]

    def _custom_mode(self, heartbeat: Message) -> int | None:
        """custom_mode of a heartbeat from this autopilot type with custom modes enabled."""
        if heartbeat.get_type() != "HEARTBEAT":
            return None
        heartbeat = cast(Heartbeat, heartbeat)  # its type name was checked just above
        if int(heartbeat.autopilot) != self.autopilot:
            return None
        if not int(heartbeat.base_mode) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return int(heartbeat.custom_mode)

    def flight_mode(self, heartbeat: Message) -> FlightMode:
        """The neutral mode the heartbeat shows (UNKNOWN if it is not this autopilot's)."""
        word = self._custom_mode(heartbeat)
        return FlightMode.UNKNOWN if word is None else self.modes.flight_mode(word)

    def mode_name(self, heartbeat: Message) -> str:
        """The autopilot's own name of the mode (``GUIDED``, ``AUTO.LOITER``)."""
        word = self._custom_mode(heartbeat)
        return "UNKNOWN" if word is None else self.modes.name(word)

    def is_armed(self, heartbeat: Message) -> bool:
        # cast: the type name is checked first (the `and` reads base_mode only for a HEARTBEAT)
        return heartbeat.get_type() == "HEARTBEAT" and is_armed(
            int(cast(Heartbeat, heartbeat).base_mode)
        )

    def is_offboard(self, heartbeat: Message) -> bool:
        """PX4 OFFBOARD / ArduPilot GUIDED, as the heartbeat shows it."""
        return self.flight_mode(heartbeat) is FlightMode.GUIDED

    def is_hold(self, heartbeat: Message) -> bool:
        """A position-holding mode of this autopilot, as the heartbeat shows it."""
        return self.flight_mode(heartbeat) in self.hold_modes

    def set_mode(self, mode: FlightMode, target: Target = _AUTOPILOT) -> CommandSpec:
        """MAV_CMD_DO_SET_MODE for ``mode``; ConfigError if this autopilot lacks it."""
        try:
            params = self.modes.set_mode_params(mode)
        except KeyError:
            raise ConfigError(f"mode {mode.value}: {self.name} has no such mode") from None
        return CommandSpec.of(mavlink.MAV_CMD_DO_SET_MODE, params, target)

    def arm(self, target: Target = _AUTOPILOT) -> tuple[CommandSpec, ...]:
        return (CommandSpec.of(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), target),)

    def disarm(self, target: Target = _AUTOPILOT) -> tuple[CommandSpec, ...]:
        return (CommandSpec.of(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,), target),)

    def enter_offboard(self, target: Target = _AUTOPILOT) -> tuple[CommandSpec, ...]:
        return (self.set_mode(FlightMode.GUIDED, target),)

    def hold(self, target: Target = _AUTOPILOT) -> tuple[CommandSpec, ...]:
        return (self.set_mode(self.hold_mode, target),)

    def land(self, target: Target = _AUTOPILOT) -> tuple[CommandSpec, ...]:
        return (self.set_mode(FlightMode.LAND, target),)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def _check_altitude(altitude_m: float) -> None:
    if not math.isfinite(altitude_m) or altitude_m <= 0.0:
        raise ConfigError(f"altitude_m: {altitude_m} is not a take-off altitude > 0")


class Px4Profile(_CommonProfile):
    """PX4: arm, AUTO.TAKEOFF, then OFFBOARD once setpoints have streamed for 1 s."""

    name = "px4"
    autopilot = MAV_AUTOPILOT_PX4
    modes = PX4_MODES
    mode_before_arm = False
    stream_before_offboard_s = 1.0
    home_item_at_seq0 = False
    hold_mode = FlightMode.HOLD
    hold_modes = frozenset({FlightMode.HOLD})
    offboard_loss_param = "COM_OF_LOSS_T"
    # PX4 1.15.4 keeps a NAV_WAYPOINT's hold time (param1), acceptance radius (param2) and yaw
    # (param4), not param3: example 2's fillet radius 1.5 m was read back 0.
    waypoint_params_kept: tuple[str, ...] = ("param1", "param2", "param4")
    # OFFBOARD velocity goes straight to mc_pos_control (no flight-task smoothing): its
    # velocity PID is the response (ShapingLaw.VELOCITY_PD).
    response: ResponseParams | None = ResponseParams(
        ShapingLaw.VELOCITY_PD, "MPC_XY_VEL_P_ACC", "MPC_XY_VEL_D_ACC"
    )

    def takeoff(
        self, altitude_m: float, home_alt_amsl_m: float | None = None, target: Target = _AUTOPILOT
    ) -> tuple[CommandSpec, ...]:
        """NAV_TAKEOFF: PX4 reads param7 as AMSL; without a home altitude NaN = MIS_TAKEOFF_ALT."""
        _check_altitude(altitude_m)
        nan = math.nan
        alt = nan if home_alt_amsl_m is None else home_alt_amsl_m + altitude_m
        params = (nan, 0.0, 0.0, nan, nan, nan, alt)
        return (CommandSpec.of(mavlink.MAV_CMD_NAV_TAKEOFF, params, target),)


class ArduPilotProfile(_CommonProfile):
    """ArduPilot Copter: GUIDED on the ground, arm, NAV_TAKEOFF to a relative altitude."""

    name = "ardupilot"
    autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA
    modes = ARDUPILOT_MODES
    mode_before_arm = True
    stream_before_offboard_s = 0.0
    home_item_at_seq0 = True
    hold_modes = frozenset({FlightMode.HOLD, FlightMode.BRAKE})
    offboard_loss_param = "GUID_TIMEOUT"
    waypoint_params_kept: tuple[str, ...] = ("param1",)
    response: ResponseParams | None = ResponseParams(
        ShapingLaw.ACCEL_OVER_JERK, "WPNAV_ACCEL", "PSC_JERK_XY", 0.01
    )

    def __init__(self, hold_mode: FlightMode = FlightMode.BRAKE) -> None:
        """``hold_mode`` BRAKE by default: it holds position and altitude with no pilot.
        LOITER follows the RC throttle, and with no transmitter the throttle sits at its
        minimum, so a real ArduCopter in LOITER sinks to the ground (about 2.5 m/s)."""
        if hold_mode not in self.hold_modes:
            raise ConfigError(f"hold_mode: {hold_mode.value} is neither LOITER nor BRAKE")
        self.hold_mode = hold_mode

    def takeoff(
        self, altitude_m: float, home_alt_amsl_m: float | None = None, target: Target = _AUTOPILOT
    ) -> tuple[CommandSpec, ...]:
        """NAV_TAKEOFF param7 = altitude above home (ArduPilot ignores the home altitude)."""
        del home_alt_amsl_m  # ArduPilot's take-off altitude is relative
        _check_altitude(altitude_m)
        params = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(altitude_m))
        return (CommandSpec.of(mavlink.MAV_CMD_NAV_TAKEOFF, params, target),)

    def __repr__(self) -> str:
        return f"ArduPilotProfile(hold_mode={self.hold_mode})"


PROFILE_NAMES: tuple[str, ...] = ("px4", "ardupilot")


def profile_for_autopilot(autopilot: int) -> AutopilotProfile:
    """The profile of HEARTBEAT.autopilot; LinkError for an autopilot this project cannot fly."""
    if int(autopilot) == MAV_AUTOPILOT_PX4:
        return Px4Profile()
    if int(autopilot) == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduPilotProfile()
    raise LinkError(
        f"HEARTBEAT.autopilot {int(autopilot)}: neither PX4 ({MAV_AUTOPILOT_PX4}) nor "
        f"ArduPilot ({MAV_AUTOPILOT_ARDUPILOTMEGA})"
    )


def profile_by_name(name: str) -> AutopilotProfile:
    """``px4`` or ``ardupilot`` (ConfigError naming the value otherwise)."""
    if name == "px4":
        return Px4Profile()
    if name == "ardupilot":
        return ArduPilotProfile()
    raise ConfigError(f"autopilot: {name!r} is not one of {', '.join(PROFILE_NAMES)}")
