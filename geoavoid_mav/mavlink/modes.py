"""Flight-mode tables of the two autopilots and the packing of HEARTBEAT.custom_mode.

ArduPilot Copter puts its mode number straight into ``custom_mode``. PX4 packs
``custom_mode`` as ``main_mode << 16 | sub_mode << 24`` (bytes 2 and 3 of the little-endian
uint32; bytes 0 and 1 are reserved zero). MAV_CMD_DO_SET_MODE takes param1 = base mode with
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (1), param2 = the ArduPilot mode number or the PX4 main mode,
param3 = the PX4 sub mode (AUTO only).

:class:`FlightMode` is the autopilot-neutral name the service and the SITL reason with; the two
:class:`ModeTable` objects translate it to and from each autopilot's numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, IntEnum

from pymavlink.dialects.v20 import ardupilotmega as _mav

MAV_AUTOPILOT_PX4 = _mav.MAV_AUTOPILOT_PX4
MAV_AUTOPILOT_ARDUPILOTMEGA = _mav.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = _mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_SAFETY_ARMED = _mav.MAV_MODE_FLAG_SAFETY_ARMED


class ArduCopterMode(IntEnum):
    """ArduPilot Copter ``custom_mode`` numbers (the subset the project uses)."""

    STABILIZE = 0
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9
    BRAKE = 17


class Px4MainMode(IntEnum):
    """PX4 main modes (``custom_mode`` bits 16-23)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class Px4AutoSubMode(IntEnum):
    """PX4 AUTO sub modes (``custom_mode`` bits 24-31); 0 for every other main mode."""

    NONE = 0
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


class FlightMode(Enum):
    """Autopilot-neutral flight modes."""

    MANUAL = "manual"  # STABILIZE / MANUAL, STABILIZED, ACRO: no position control
    ALTITUDE = "altitude"  # ALT_HOLD / ALTCTL
    HOLD = "hold"  # LOITER / AUTO.LOITER, POSCTL: hold position
    BRAKE = "brake"  # BRAKE (ArduPilot only): stop and hold
    GUIDED = "guided"  # GUIDED / OFFBOARD: companion setpoints
    TAKEOFF = "takeoff"  # AUTO.TAKEOFF (PX4; ArduPilot takes off inside GUIDED)
    MISSION = "mission"  # AUTO / AUTO.MISSION
    RTL = "rtl"
    LAND = "land"  # LAND / AUTO.LAND
    READY = "ready"  # AUTO.READY (PX4)
    UNKNOWN = "unknown"


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """Pack a PX4 main and sub mode into HEARTBEAT.custom_mode."""
    return (int(main_mode) & 0xFF) << 16 | (int(sub_mode) & 0xFF) << 24


def px4_unpack_custom_mode(custom_mode: int) -> tuple[int, int]:
    """HEARTBEAT.custom_mode -> (main_mode, sub_mode) as PX4 packs them."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


@dataclass(frozen=True)
class ModeTable:
    """One autopilot's mode numbers, both ways.

    ``to_custom`` maps each mode the autopilot has to its ``custom_mode`` word; ``names`` maps
    the word to the name the autopilot's own tools show (``GUIDED``, ``AUTO.LOITER``).
    """

    autopilot: int
    to_custom: dict[FlightMode, int]
    names: dict[int, str]

    def custom_mode(self, mode: FlightMode) -> int:
        """The ``custom_mode`` word for a mode (KeyError when this autopilot lacks it)."""
        return self.to_custom[mode]

    def flight_mode(self, custom_mode: int) -> FlightMode:
        """The neutral mode of a heartbeat's ``custom_mode`` (UNKNOWN when not in the table)."""
        for mode, word in self.to_custom.items():
            if word == int(custom_mode):
                return mode
        return FlightMode.UNKNOWN

    def name(self, custom_mode: int) -> str:
        """The autopilot's own name for a ``custom_mode`` word, or ``MODE(<n>)``."""
        return self.names.get(int(custom_mode), f"MODE({int(custom_mode)})")

    def set_mode_params(self, mode: FlightMode) -> tuple[float, float, float]:
        """(param1, param2, param3) of MAV_CMD_DO_SET_MODE that selects ``mode``."""
        word = self.custom_mode(mode)
        if self.autopilot == MAV_AUTOPILOT_PX4:
            main_mode, sub_mode = px4_unpack_custom_mode(word)
            return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main_mode), float(sub_mode)
        return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(word), 0.0

    def custom_mode_from_set_mode(self, param2: float, param3: float) -> int | None:
        """The ``custom_mode`` word MAV_CMD_DO_SET_MODE asks for, or None when it is not a mode.

        PX4 takes param2 = main mode and param3 = sub mode (only AUTO has sub modes; AUTO with
        no sub mode, or a NaN one, is taken as AUTO.LOITER, the conservative choice).
        ArduPilot takes param2 = the mode number.
        """
        if not math.isfinite(param2):
            return None
        if self.autopilot == MAV_AUTOPILOT_PX4:
            main_mode = int(param2)
            has_sub = main_mode == Px4MainMode.AUTO and math.isfinite(param3)
            sub_mode = int(param3) if has_sub else 0
            if main_mode == Px4MainMode.AUTO and sub_mode == 0:
                sub_mode = Px4AutoSubMode.LOITER
            word = px4_custom_mode(main_mode, sub_mode)
        else:
            word = int(param2)
        return word if word in self.names else None


ARDUPILOT_MODES = ModeTable(
    autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    to_custom={
        FlightMode.MANUAL: ArduCopterMode.STABILIZE,
        FlightMode.ALTITUDE: ArduCopterMode.ALT_HOLD,
        FlightMode.MISSION: ArduCopterMode.AUTO,
        FlightMode.GUIDED: ArduCopterMode.GUIDED,
        FlightMode.HOLD: ArduCopterMode.LOITER,
        FlightMode.RTL: ArduCopterMode.RTL,
        FlightMode.LAND: ArduCopterMode.LAND,
        FlightMode.BRAKE: ArduCopterMode.BRAKE,
    },
    names={int(mode): mode.name for mode in ArduCopterMode},
)

_PX4_WORDS: dict[str, int] = {
    **{
        main.name: px4_custom_mode(main)
        for main in Px4MainMode
        if main != Px4MainMode.AUTO
    },
    **{
        f"AUTO.{sub.name}": px4_custom_mode(Px4MainMode.AUTO, sub)
        for sub in Px4AutoSubMode
        if sub != Px4AutoSubMode.NONE
    },
}

PX4_MODES = ModeTable(
    autopilot=MAV_AUTOPILOT_PX4,
    to_custom={
        FlightMode.MANUAL: _PX4_WORDS["MANUAL"],
        FlightMode.ALTITUDE: _PX4_WORDS["ALTCTL"],
        FlightMode.HOLD: _PX4_WORDS["AUTO.LOITER"],
        FlightMode.GUIDED: _PX4_WORDS["OFFBOARD"],
        FlightMode.TAKEOFF: _PX4_WORDS["AUTO.TAKEOFF"],
        FlightMode.MISSION: _PX4_WORDS["AUTO.MISSION"],
        FlightMode.RTL: _PX4_WORDS["AUTO.RTL"],
        FlightMode.LAND: _PX4_WORDS["AUTO.LAND"],
        FlightMode.READY: _PX4_WORDS["AUTO.READY"],
    },
    names={word: name for name, word in _PX4_WORDS.items()},
)


def mode_table(autopilot: int) -> ModeTable:
    """The table for HEARTBEAT.autopilot (PX4 or ArduPilot); other autopilots are refused."""
    if autopilot == MAV_AUTOPILOT_PX4:
        return PX4_MODES
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ARDUPILOT_MODES
    raise ValueError(f"HEARTBEAT.autopilot {autopilot}: neither PX4 (12) nor ArduPilot (3)")


def is_armed(base_mode: int) -> bool:
    """HEARTBEAT.base_mode has MAV_MODE_FLAG_SAFETY_ARMED."""
    return bool(int(base_mode) & MAV_MODE_FLAG_SAFETY_ARMED)
