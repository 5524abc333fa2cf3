"""AUTO (ArduPilot) / AUTO.MISSION (PX4) and RTL: the uploaded mission flown item by item.

:class:`MissionFlight` is a pure state machine: each control step it is given the vehicle
state and the simulated time and answers with the inner-loop set-point and what happened
(an item reached, a landing to start, the mission's end). The core owns the modes and the
landing; the mission server (``sitl.autopilot.mission_server``) owns the items, the current
seq and the MISSION_CURRENT / MISSION_ITEM_REACHED messages.

Items (global frames: GLOBAL AMSL, GLOBAL_RELATIVE_ALT(_INT) and GLOBAL_TERRAIN_ALT(_INT)
above home, the world being flat; latitude / longitude 0, or NaN altitude: where the vehicle
is):

- NAV_TAKEOFF: climb over where it is to the item's altitude (above home);
- NAV_WAYPOINT: fly there at the cruise speed facing the leg, reached within the acceptance
  radius (param2 on PX4 when > 0, else 2 m: ``WPNAV_RADIUS`` / ``NAV_ACC_RAD``) and 1 m in
  altitude, then hold param1 seconds;
- NAV_LOITER_TIME: go there and hold param1 seconds; NAV_LOITER_UNLIM: go there and hold;
- NAV_LAND: go there at the current altitude, then land (the core lands and disarms);
- NAV_RETURN_TO_LAUNCH: the RTL below;
- DO_CHANGE_SPEED: param2 m/s (> 0) the cruise speed from now on;
- DO_JUMP: to item param1, param2 times (-1: for ever); other DO_ items are passed over.

MISSION_ITEM_REACHED is sent for each NAV item reached (as both autopilots do), not for DO_
items. After the last item: ArduPilot holds where it is, still in AUTO; PX4 switches to
AUTO.LOITER. RTL: climb to the return altitude (``RTL_ALT`` cm / ``RTL_RETURN_ALT`` m) if
lower, fly home at the cruise speed, land.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav import frames
from geoavoid_mav.mavlink.mission_items import MissionItem
from sitl.control.setpoints import PositionHold
from sitl.sensors.nav import NavState
from sitl.world import SimWorld

ACCEPT_RADIUS_M = 2.0  # ArduPilot WPNAV_RADIUS 200 cm, PX4 NAV_ACC_RAD 2 m
ACCEPT_ALT_M = 1.0
FACE_LEG_MIN_M = 2.0  # closer than this the heading is kept (no spinning over the point)
_RELATIVE_FRAMES = frozenset({
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
_NAV_GOTO = frozenset({mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME,
                       mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LAND})


class Event(Enum):
    """What one step of the mission asks of the core."""

    NONE = "none"
    LAND = "land"  # land at the set-point's point (NAV_LAND, the end of an RTL)
    RTL = "rtl"  # NAV_RETURN_TO_LAUNCH: the core flies a ReturnFlight
    DONE = "done"  # the last item is done


@dataclass(frozen=True)
class MissionStep:
    """One step's answer: the set-point to fly (None: hold where it is) and an event."""

    setpoint: PositionHold | None
    event: Event = Event.NONE
    reached_seq: int | None = None  # a NAV item reached this step (MISSION_ITEM_REACHED)
    current_seq: int | None = None  # the item now current, when it changed this step


@dataclass(frozen=True)
class AutoProfile:
    """Speeds of the automatic modes (the personality's defaults)."""

    cruise_speed_mps: float  # ArduPilot WPNAV_SPEED 10 m/s, PX4 MPC_XY_CRUISE 5 m/s
    climb_rate_mps: float
    descent_rate_mps: float
    hold_at_end: bool  # ArduPilot: hold in AUTO after the last item; PX4: AUTO.LOITER
    radius_from_item: bool  # PX4 takes NAV_WAYPOINT param2 as the acceptance radius


class MissionFlight:
    """Flies the mission items from ``start`` on (see the module docstring)."""

    def __init__(self, items: tuple[MissionItem, ...], start: int, first: int,
                 world: SimWorld, profile: AutoProfile, state: NavState) -> None:
        self.items = items
        self.first = first  # the first flyable seq (ArduPilot 1: seq 0 is home)
        self.world = world
        self.profile = profile
        self.speed_mps = profile.cruise_speed_mps
        self.index = start
        self._jumps_left: dict[int, int] = {}
        self._arrived_s: float | None = None
        self._target: PositionHold | None = None
        self._last: PositionHold | None = None  # held after the last item
        self._psi = float(state.psi_rad)
        self.finished = False

    def goto(self, seq: int) -> None:
        """Make ``seq`` the item flown next (DO_SET_MISSION_CURRENT, MISSION_SET_CURRENT)."""
        self.index = seq
        self._arrived_s = None
        self._target = None
        self.finished = False

    def step(self, state: NavState, t_s: float) -> MissionStep:
        changed: int | None = None
        for _ in range(len(self.items) + 1):  # DO_ items take no time; a DO_JUMP loop ends
            if self.finished or self.index >= len(self.items):
                if not self.finished:
                    self.finished = True
                    return MissionStep(self._last, Event.DONE)
                return MissionStep(self._last)
            item = self.items[self.index]
            if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
                if math.isfinite(item.param2) and item.param2 > 0.0:
                    self.speed_mps = float(item.param2)
                changed = self._advance()
                continue
            if item.command == mavlink.MAV_CMD_DO_JUMP:
                changed = self._jump(item)
                continue
            if item.command not in _NAV_GOTO | {mavlink.MAV_CMD_NAV_TAKEOFF,
                                                  mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH}:
                changed = self._advance()  # a DO_ / CONDITION_ item: nothing to fly here
                continue
            break
        return self._fly(item, state, t_s, changed)

    def _fly(self, item: MissionItem, state: NavState, t_s: float,
             changed: int | None) -> MissionStep:
        if self._target is None:
            self._target = self._target_of(item, state)
        target = self._last = self._target
        if item.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return MissionStep(target, Event.RTL, reached_seq=item.seq, current_seq=changed)
        if item.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            if state.z_m >= target.z_m - 0.2:
                return self._reached(item, state, t_s)
            return MissionStep(target, current_seq=changed)
        dist = math.hypot(target.x_m - state.x_m, target.y_m - state.y_m)
        radius = ACCEPT_RADIUS_M
        if (self.profile.radius_from_item and item.command == mavlink.MAV_CMD_NAV_WAYPOINT
                and math.isfinite(item.param2) and item.param2 > 0.0):
            radius = float(item.param2)
        far = dist > radius or abs(target.z_m - state.z_m) > ACCEPT_ALT_M
        if far and self._arrived_s is None:
            return MissionStep(target, current_seq=changed)
        if item.command == mavlink.MAV_CMD_NAV_LAND:
            return MissionStep(target, Event.LAND, current_seq=changed)
        if item.command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            return MissionStep(target, current_seq=changed)
        if self._arrived_s is None:
            self._arrived_s = t_s
        hold_s = item.param1 if math.isfinite(item.param1) and item.param1 > 0 else 0.0
        if t_s - self._arrived_s + 1e-9 < hold_s:
            return MissionStep(target, current_seq=changed)
        return self._reached(item, state, t_s)

    def _reached(self, item: MissionItem, state: NavState, t_s: float) -> MissionStep:
        held = self._target
        self._advance()
        nxt = self.step(state, t_s)
        return MissionStep(nxt.setpoint or held, nxt.event, reached_seq=item.seq,
                           current_seq=self.index)

    def _advance(self) -> int:
        self.index += 1
        self._arrived_s = None
        self._target = None
        return self.index

    def _jump(self, item: MissionItem) -> int:
        seq = item.seq
        if seq not in self._jumps_left:
            self._jumps_left[seq] = int(item.param2) if math.isfinite(item.param2) else 0
        left = self._jumps_left[seq]
        target = int(item.param1) if math.isfinite(item.param1) else -1
        if left == 0 or not self.first <= target < len(self.items):
            return self._advance()
        if left > 0:
            self._jumps_left[seq] = left - 1
        self.goto(target)
        return self.index

    def _target_of(self, item: MissionItem, state: NavState) -> PositionHold:
        """The item's point, ENU above home; missing coordinates: where the vehicle is."""
        x_m, y_m, z_m = float(state.x_m), float(state.y_m), float(state.z_m)
        w = self.world
        if item.x != 0 or item.y != 0:
            alt_amsl = w.home_alt_m + (z_m if not math.isfinite(item.z) else 0.0)
            north, east, _ = frames.local_ned_from_geodetic(
                item.x / 1e7, item.y / 1e7, alt_amsl, w.home_lat_deg, w.home_lon_deg,
                w.home_alt_m)
            x_m, y_m, _ = frames.enu_from_ned(north, east, 0.0)
        if math.isfinite(item.z) and item.command != mavlink.MAV_CMD_NAV_LAND:
            if item.frame in _RELATIVE_FRAMES:
                z_m = float(item.z)
            elif item.frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT):
                z_m = float(item.z) - w.home_alt_m
        if item.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            x_m, y_m = float(state.x_m), float(state.y_m)
            z_m = max(z_m, 1.0)
        dx, dy = x_m - state.x_m, y_m - state.y_m
        if math.hypot(dx, dy) > FACE_LEG_MIN_M:
            self._psi = math.atan2(dy, dx)  # both autopilots face the next waypoint
        return PositionHold(x_m, y_m, max(z_m, 0.0), self._psi,
                            max_speed_mps=self.speed_mps,
                            max_climb_mps=self.profile.climb_rate_mps,
                            max_descent_mps=self.profile.descent_rate_mps)


class RtlPhase(Enum):
    CLIMB = "climb"
    RETURN = "return"
    LAND = "land"


class ReturnFlight:
    """RTL: climb to the return altitude if lower, fly home at the cruise speed, then land."""

    def __init__(self, state: NavState, return_alt_m: float, profile: AutoProfile) -> None:
        self.alt_m = max(float(state.z_m), return_alt_m)
        self.profile = profile
        self.phase = RtlPhase.CLIMB
        self._x, self._y, self._psi = float(state.x_m), float(state.y_m), float(state.psi_rad)
        if math.hypot(self._x, self._y) > FACE_LEG_MIN_M:
            self._psi = math.atan2(-self._y, -self._x)

    def step(self, state: NavState) -> MissionStep:
        p = self.profile
        if self.phase is RtlPhase.CLIMB:
            if state.z_m >= self.alt_m - 0.3:
                self.phase = RtlPhase.RETURN
            else:
                return MissionStep(PositionHold(self._x, self._y, self.alt_m, self._psi,
                                                max_climb_mps=p.climb_rate_mps))
        home = PositionHold(0.0, 0.0, self.alt_m, self._psi, max_speed_mps=p.cruise_speed_mps,
                            max_climb_mps=p.climb_rate_mps, max_descent_mps=p.descent_rate_mps)
        if self.phase is RtlPhase.RETURN and math.hypot(state.x_m, state.y_m) <= 0.5 \
                and math.hypot(state.vx_mps, state.vy_mps) < 0.5:
            self.phase = RtlPhase.LAND
        if self.phase is RtlPhase.LAND:
            return MissionStep(home, Event.LAND)
        return MissionStep(home)


__all__ = ["AutoProfile", "Event", "MissionFlight", "MissionStep", "ReturnFlight"]
