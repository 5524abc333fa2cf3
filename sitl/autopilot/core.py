"""The SITL autopilot core: arming, modes, take-off, land, setpoints, commands, telemetry.

One :class:`Autopilot` drives one vehicle (``sitl.vehicle.SimVehicle`` or anything with its
:class:`Vehicle` shape) on one simulation clock (:class:`sitl.autopilot.clock.SimClock`) behind
one personality (:mod:`sitl.autopilot.personality`). It does no I/O of its own: received
messages come in through :meth:`Autopilot.handle`, outgoing ones leave through the
:class:`Transport` it is given, and wall-clock pacing belongs to :mod:`sitl.autopilot.runner`.

One control step (:meth:`Autopilot.step`), ``dt = 1 / control_rate_hz`` of simulated time:

1. messages received since the last step have been handled (commands acted on at once);
2. the flight state (armed, mode, phase, setpoint stream) gives the inner-loop set-point;
3. the vehicle advances ``dt``; the clock advances one step;
4. periodic messages due at the new time are sent, stamped with it;
5. a truth row is written; the protocol servers tick.

Companion setpoints (SET_POSITION_TARGET_LOCAL_NED): type_mask 0x05C7 (velocity + yaw rate)
in MAV_FRAME_LOCAL_NED or MAV_FRAME_BODY_NED (velocity rotated by the current yaw, as both
autopilots do); any other mask or frame, or a non-finite field, is refused (counted, one
STATUSTEXT warning per reason). Accepted setpoints are saturated (``SetpointLimits``) and
converted to the paper frame through ``geoavoid_mav.frames``. A zero climb rate holds the
altitude at which it was first asked for, as both autopilots' position controllers do.

World time (the clock that moves obstacles, ``sitl.world.motion``) is summary.json's: 0 when
the vehicle starts tracking. The SITL learns that moment from the companion: its first
STATUSTEXT ``geoavoid: FLYING``, then the lockstep answer of the same tick (the answer goes
last and carries the answered LOCAL_POSITION_NED's time_boot_ms, the very time the service
counts tracking from). Until then the obstacles wait at their t = 0 places (the SITL cannot
know when tracking will start), so the encounter a world file writes happens as in the
kinematic model. In the pipelined lockstep that answer comes one period after the moment it
names: for that period a moving obstacle still waits, then it is on its line (docs/sitl.md).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.logsetup import get_logger
from geoavoid_mav.mavlink.messages import (
    AUTOPILOT_COMPONENT_ID,
    PHASE_ANSWER_NAME,
    SERVICE_COMPONENT_ID,
    SYSTEM_ID,
    statustext,
    time_boot_ms,
)
from geoavoid_mav.mavlink.modes import FlightMode
from geoavoid_mav.util.ops import SCALAR_OPS, Ops
from sitl.autopilot.auto import Event, MissionFlight, MissionStep, ReturnFlight
from sitl.autopilot.clock import MessageSchedule, SimClock
from sitl.autopilot.guided import CompanionSetpoint, decode_global_int, decode_local_ned
from sitl.autopilot.handlers import MessageHandler, MissionStore, ParameterRegistry, SendFn
from sitl.autopilot.personality import (
    FlightView,
    ModeRequest,
    Personality,
    Phase,
    StreamLossAction,
)
from sitl.autopilot.truth import TruthWriter
from sitl.control.setpoints import (
    Idle,
    Land,
    PositionHold,
    Setpoint,
    Trajectory,
    VelocityYawRate,
)
from sitl.control.shaping import ShapingLimits, VelocityShaper
from sitl.netem import FLYING_TEXT
from sitl.sensors import nav, status
from sitl.sensors.nav import NavState
from sitl.world import SimWorld

#: the SITL's logger (``geoavoid sitl: ...``), and the log level of each STATUSTEXT severity
_log = get_logger("sitl")
_LOG_LEVEL_OF_SEVERITY: dict[int, int] = {
    mavlink.MAV_SEVERITY_EMERGENCY: logging.CRITICAL,
    mavlink.MAV_SEVERITY_ALERT: logging.CRITICAL,
    mavlink.MAV_SEVERITY_CRITICAL: logging.CRITICAL,
    mavlink.MAV_SEVERITY_ERROR: logging.ERROR,
    mavlink.MAV_SEVERITY_WARNING: logging.WARNING,
    mavlink.MAV_SEVERITY_NOTICE: logging.INFO,
    mavlink.MAV_SEVERITY_INFO: logging.INFO,
    mavlink.MAV_SEVERITY_DEBUG: logging.DEBUG,
}
FORCE_DISARM_MAGIC = 21196.0  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in flight
IDLE = Idle()  # one instance: the vehicle is re-commanded only when the set-point changes
_VELOCITY_KINDS = (VelocityYawRate, Trajectory)  # a companion velocity stream in force


class Vehicle(Protocol):
    """What the core needs of the simulated vehicle (``sitl.vehicle.SimVehicle``)."""

    @property
    def state(self) -> Any: ...  # VehicleState: NavState fields, ENU paper frame

    @property
    def specific_force_body_mps2(self) -> tuple[float, float, float]: ...  # FLU, the IMU's

    @property
    def on_ground(self) -> bool: ...

    def command(self, setpoint: Setpoint) -> None: ...

    def advance(self, duration_s: float) -> None: ...


class Transport(Protocol):
    """Where the core's messages go: ``send`` to every endpoint, ``reply`` to one."""

    def send(self, msg: mavlink.MAVLink_message) -> None: ...

    def reply_to(self, link: int) -> SendFn: ...


@dataclass(frozen=True)
class SaturatedSetpoint:
    """A companion setpoint after :meth:`SetpointLimits.apply` (paper frame; floats, or (N,)
    arrays on the numpy backend)."""

    vx_mps: Any
    vy_mps: Any
    vz_mps: Any
    omega_rad_s: Any


@dataclass(frozen=True)
class SetpointLimits:
    """Saturation of companion setpoints (paper frame): every setpoint is clipped to these."""

    max_speed_xy_mps: float = 10.0
    max_climb_mps: float = 3.0
    max_descent_mps: float = 2.0
    max_yaw_rate_rad_s: float = 3.0

    def apply(
        self, vx: Any, vy: Any, vz: Any, omega: Any, *, ops: Ops = SCALAR_OPS
    ) -> SaturatedSetpoint:
        """The one saturation rule, for the SITL (floats) and the batch simulator (arrays):
        horizontal speed scaled down to max_speed_xy_mps, climb/descent and yaw rate clipped.
        Finite inputs (the SITL refuses non-finite fields before this)."""
        o = ops
        speed = o.hypot(vx, vy)
        scale = o.where(speed > self.max_speed_xy_mps,
                        self.max_speed_xy_mps / o.maximum(speed, 1e-300), 1.0)
        return SaturatedSetpoint(
            vx * scale,
            vy * scale,
            o.clip(vz, -self.max_descent_mps, self.max_climb_mps),
            o.clip(omega, -self.max_yaw_rate_rad_s, self.max_yaw_rate_rad_s),
        )


@dataclass(frozen=True)
class FlightProfile:
    """Take-off and landing as the emulated autopilots fly them."""

    climb_rate_mps: float = 1.5  # take-off climb
    takeoff_done_margin_m: float = 0.2  # take-off complete within this of the target
    descent_rate_mps: float = 0.7  # LAND
    max_arming_tilt_rad: float = math.radians(25.0)
    default_takeoff_alt_m: float = 2.5


@dataclass(frozen=True)
class FlightState:
    """The autopilot's flight state at one instant; replaced on every change, never mutated.

    ``hold_target``: the ENU point and heading held in HOLD / BRAKE / LAND, and by a take-off
    (metres, radians CCW from east). ``hold_altitude_m``: metres above home, latched while the
    companion's climb rate is zero. ``takeoff_alt_m``: metres above home, the current
    take-off's target. ``landed_steps``: control steps on the ground while landing.
    ``setpoint``: the last accepted companion setpoint (paper frame).
    """

    armed: bool = False
    mode: FlightMode = FlightMode.MANUAL
    phase: Phase = Phase.ON_GROUND
    setpoint: CompanionSetpoint | None = None
    hold_target: PositionHold | None = None
    hold_altitude_m: float | None = None
    takeoff_alt_m: float = 0.0
    landed_steps: int = 0


# Periodic messages and their default rates (Hz). Heartbeat and the navigation stream are the
# contract's; the rest are what the real autopilots send by default, roughly.
STREAM_IDS = {
    "HEARTBEAT": mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    "SYS_STATUS": mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    "EXTENDED_SYS_STATE": mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    "LOCAL_POSITION_NED": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
    "GLOBAL_POSITION_INT": mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    "GPS_RAW_INT": mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
    "HOME_POSITION": mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    "GPS_GLOBAL_ORIGIN": mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
    "OBSTACLE_DISTANCE": mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE,
    "DISTANCE_SENSOR": mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR,
    "VFR_HUD": mavlink.MAVLINK_MSG_ID_VFR_HUD,
    "SYSTEM_TIME": mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
    "BATTERY_STATUS": mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
    "SCALED_IMU": mavlink.MAVLINK_MSG_ID_SCALED_IMU,
    "HIGHRES_IMU": mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
    "POSITION_TARGET_LOCAL_NED": mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
    "RC_CHANNELS": mavlink.MAVLINK_MSG_ID_RC_CHANNELS,
}
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "LOCAL_POSITION_NED": 50.0,
    "ATTITUDE": 50.0,
    "GLOBAL_POSITION_INT": 10.0,
    "GPS_RAW_INT": 5.0,
    "HOME_POSITION": 1.0,
    "GPS_GLOBAL_ORIGIN": 1.0,
    "VFR_HUD": 4.0,
    # What clients look for, at low rates or only when asked (SET_MESSAGE_INTERVAL /
    # REQUEST_MESSAGE): each costs the SITL's step, the full stack's bottleneck.
    "SYSTEM_TIME": 1.0,
    "BATTERY_STATUS": 0.5,
    "SCALED_IMU": 0.0,
    "HIGHRES_IMU": 0.0,
    "POSITION_TARGET_LOCAL_NED": 0.0,
    "RC_CHANNELS": 0.0,
}

_SENSORS_PRESENT = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
)


class RangeSensor(Protocol):
    """The range sensor's message source (``sitl.sensors.obstacle``)."""

    def messages(
        self, t_us: int, state: Any, obstacles_xy: Sequence[tuple[float, float]]
    ) -> list[mavlink.MAVLink_message]: ...


class Autopilot:
    """The emulated autopilot. See the module docstring for the step; ``handle`` for input."""

    def __init__(
        self,
        personality: Personality,
        vehicle: Vehicle,
        world: SimWorld,
        clock: SimClock,
        transport: Transport,
        *,
        params: ParameterRegistry,
        handlers: Sequence[MessageHandler] = (),
        mission: MissionStore | None = None,
        range_sensor: RangeSensor | None = None,
        truth: TruthWriter | None = None,
        limits: SetpointLimits = SetpointLimits(),
        profile: FlightProfile = FlightProfile(),
        capability_flags: int = 0,
        max_motor_rad_s: float = 0.0,
        shaping: bool = False,
    ) -> None:
        self.personality = personality
        self.vehicle = vehicle
        self.world = world
        self.clock = clock
        self.transport = transport
        self.params = params
        self.handlers = list(handlers)
        self.mission = mission
        self._mission_flight: MissionFlight | None = None
        self._mission_seq_seen = -1  # the mission server's current seq as last followed
        self._return: ReturnFlight | None = None  # RTL, or a mission's RETURN_TO_LAUNCH
        self._auto_armed = False  # ArduPilot: MISSION_START (or a take-off) lets AUTO fly
        self._ground_idle_steps = 0  # armed on the ground, idle, this many steps (auto-disarm)
        self.range_sensor = range_sensor
        self.truth = truth
        self.limits = limits
        self.profile = profile
        self.capability_flags = capability_flags
        self.max_motor_rad_s = max_motor_rad_s  # for VFR_HUD.throttle (0: unknown)

        rates = {name: (hz, f"{name} rate") for name, hz in DEFAULT_RATES_HZ.items()}
        if range_sensor is not None:
            rates["OBSTACLE_DISTANCE"] = (world.sensor.rate_hz, "sensor.rate_hz")
            if world.sensor.distance_sensor:
                rates["DISTANCE_SENSOR"] = (world.sensor.rate_hz, "sensor.rate_hz")
        self.schedule = MessageSchedule(
            clock, {STREAM_IDS[name]: spec for name, spec in rates.items()}
        )
        self.shaping = shaping  # GUIDED velocity shaped as the real autopilot does
        for spec in personality.params() + (personality.shaping_params() if shaping else ()):
            params.register(spec.name, spec.default, param_type=spec.param_type,
                            min_value=spec.min_value, max_value=spec.max_value)

        self.flight = FlightState(mode=personality.initial_mode)
        self.last_command: Setpoint = IDLE
        # _guided_setpoint's last (companion setpoint, held altitude) and its VelocityYawRate
        self._guided_key: tuple[CompanionSetpoint, float | None] | None = None
        self._guided: VelocityYawRate | Trajectory | None = None
        # the limits are the personality's, set on every shaped step; these only start it
        self._shaper = VelocityShaper(ShapingLimits(2.5, 5.0), clock.step_us / 1e6)
        self.refused_setpoints = 0
        self.saturated_setpoints = 0
        self.lockstep_stamp_ms = -1  # largest time_boot_ms seen on a lockstep answer
        #: autopilot time [s] at which the companion started tracking (world time 0), or None
        self.track_start_s: float | None = None
        self._track_text_seen = False  # ``geoavoid: FLYING`` heard, its tick's answer not yet
        self._lockstep_given_up_ms = -1  # no waiting until an answer newer than this
        self.lockstep_timeouts = 0
        # The companion (component 191 of our system) answered a LOCAL_POSITION_NED with its
        # stamp: from then on every LOCAL_POSITION_NED waits for its answer, in every phase.
        self.companion_heard = False
        self._lpn_stamps: deque[int] = deque(maxlen=16)  # the latest LOCAL_POSITION_NED stamps
        self._warned: set[str] = set()
        self._last_cmd: dict[tuple[int, int, int], tuple[tuple[float, ...], int]] = {}
        self.command_acks = 0

    # --- the flight state ------------------------------------------------------------------

    def _set(self, **changes: Any) -> None:
        self.flight = replace(self.flight, **changes)

    @property
    def armed(self) -> bool:
        return self.flight.armed

    @property
    def mode(self) -> FlightMode:
        return self.flight.mode

    @property
    def phase(self) -> Phase:
        return self.flight.phase

    @property
    def setpoint(self) -> CompanionSetpoint | None:
        return self.flight.setpoint

    @property
    def hold_target(self) -> PositionHold | None:
        return self.flight.hold_target

    @property
    def hold_altitude_m(self) -> float | None:
        return self.flight.hold_altitude_m

    @property
    def takeoff_alt_m(self) -> float:
        return self.flight.takeoff_alt_m

    @property
    def landed_steps(self) -> int:
        return self.flight.landed_steps

    # --- time and views ------------------------------------------------------------------

    @property
    def t_us(self) -> int:
        return self.clock.t_us

    @property
    def t_s(self) -> float:
        return self.clock.t_s

    @property
    def world_t_s(self) -> float:
        """World time [s]: since tracking started, 0 before (module docstring)."""
        if self.track_start_s is None:
            return 0.0
        return max(self.clock.t_s - self.track_start_s, 0.0)

    def stream_timeout_s(self) -> float:
        return float(self.params.get(self.personality.stream_timeout_param))

    def stream_active(self) -> bool:
        """A valid companion setpoint arrived within the personality's stream timeout."""
        sp = self.setpoint
        if sp is None:
            return False
        age_s = (self.clock.step - sp.received_step) * self.clock.step_us / 1e6
        return age_s <= self.stream_timeout_s()

    def view(self) -> FlightView:
        return FlightView(self.armed, self.mode, self.phase, self.stream_active())

    def mode_name(self) -> str:
        return self.personality.modes.name(self.personality.modes.custom_mode(self.mode))

    # --- outgoing ------------------------------------------------------------------------

    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode is FlightMode.GUIDED:
            base_mode |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, self.personality.autopilot, base_mode,
            self.personality.modes.custom_mode(self.mode), status, 3,
        )

    def sys_status(self) -> mavlink.MAVLink_sys_status_message:
        present = _SENSORS_PRESENT | mavlink.MAV_SYS_STATUS_PREARM_CHECK
        if self.range_sensor is not None:
            present |= mavlink.MAV_SYS_STATUS_SENSOR_PROXIMITY
        # the pre-arm bit is healthy while an arming request would pass its checks (MAVSDK's
        # health.is_armable reads it)
        healthy = present if self._arm_refusal() == "" else (
            present & ~mavlink.MAV_SYS_STATUS_PREARM_CHECK)
        return mavlink.MAVLink_sys_status_message(
            present, present, healthy, 100, 16800, -1, 100, 0, 0, 0, 0, 0, 0
        )

    def autopilot_version(self) -> mavlink.MAVLink_autopilot_version_message:
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT  # legacy MISSION_ITEM is taken
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            # not: SET_ATTITUDE_TARGET (refused), FTP (NAK only), MISSION_FENCE / _RALLY
            | self.capability_flags
        )
        return mavlink.MAVLink_autopilot_version_message(
            caps, self.personality.flight_sw_version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
            0, 0, 0x47454F41564F4944,
        )

    def _message(self, msg_id: int) -> list[mavlink.MAVLink_message]:
        s: NavState = self.vehicle.state
        t_us = self.t_us
        ids = mavlink
        if msg_id == ids.MAVLINK_MSG_ID_HEARTBEAT:
            return [self.heartbeat()]
        if msg_id == ids.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            self._lpn_stamps.append(time_boot_ms(t_us))
            return [nav.local_position_ned(t_us, s)]
        if msg_id == ids.MAVLINK_MSG_ID_ATTITUDE:
            return [nav.attitude(t_us, s)]
        if msg_id == ids.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return [nav.global_position_int(t_us, self.world, s)]
        if msg_id == ids.MAVLINK_MSG_ID_GPS_RAW_INT:
            return [nav.gps_raw_int(t_us, self.world, s)]
        if msg_id == ids.MAVLINK_MSG_ID_HOME_POSITION:
            return [nav.home_position(t_us, self.world)]
        if msg_id == ids.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            return [nav.gps_global_origin(t_us, self.world)]
        if msg_id == ids.MAVLINK_MSG_ID_SYS_STATUS:
            return [self.sys_status()]
        if msg_id == ids.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return [mavlink.MAVLink_extended_sys_state_message(
                mavlink.MAV_VTOL_STATE_UNDEFINED, self.phase.value)]
        if msg_id == ids.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return [self.autopilot_version()]
        if msg_id == ids.MAVLINK_MSG_ID_VFR_HUD:
            return [nav.vfr_hud(self.world, s, self._throttle_pct())]
        if msg_id == ids.MAVLINK_MSG_ID_SYSTEM_TIME:
            return [status.system_time(t_us)]
        if msg_id == ids.MAVLINK_MSG_ID_BATTERY_STATUS:
            return [status.battery_status()]
        if msg_id == ids.MAVLINK_MSG_ID_SCALED_IMU:
            return [status.scaled_imu(t_us, s, self.vehicle.specific_force_body_mps2)]
        if msg_id == ids.MAVLINK_MSG_ID_HIGHRES_IMU:
            return [status.highres_imu(t_us, self.world, s,
                                       self.vehicle.specific_force_body_mps2)]
        if msg_id == ids.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
            return [status.position_target_local_ned(t_us, self.last_command)]
        if msg_id == ids.MAVLINK_MSG_ID_RC_CHANNELS:
            return [status.rc_channels(t_us)]
        if msg_id in (ids.MAVLINK_MSG_ID_OBSTACLE_DISTANCE, ids.MAVLINK_MSG_ID_DISTANCE_SENSOR):
            if self.range_sensor is None:
                return []
            where = self.world.obstacle_positions(self.world_t_s)
            msgs = self.range_sensor.messages(t_us, s, where)
            return [m for m in msgs if m.get_msgId() == msg_id]
        return []

    def _throttle_pct(self) -> int:
        """Mean rotor thrust as a percentage of full thrust (thrust goes as W^2, Eq. 2)."""
        w_max = self.max_motor_rad_s
        if w_max <= 0.0:
            return 0
        motors = self.vehicle.state.motor_rad_s
        return round(100.0 * sum(w * w for w in motors) / (4.0 * w_max * w_max))

    def can_send(self, msg_id: int) -> bool:
        if msg_id in (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,):
            return True
        if msg_id in (mavlink.MAVLINK_MSG_ID_OBSTACLE_DISTANCE,
                      mavlink.MAVLINK_MSG_ID_DISTANCE_SENSOR):
            return self.schedule.streamable(msg_id)
        return msg_id in STREAM_IDS.values()

    def warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self._say(text, mavlink.MAV_SEVERITY_WARNING)

    def _say(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """A STATUSTEXT to the clients and the same line in the SITL's log, at the level of
        its severity (the log's rate limit holds back a warning a client makes repeat)."""
        self.transport.send(statustext(text, severity))
        _log.log(_LOG_LEVEL_OF_SEVERITY.get(severity, logging.INFO), text.replace("%", "%%"))

    def _set_mode(self, mode: FlightMode) -> None:
        changed = mode is not self.mode
        self._set(mode=mode)
        if changed:
            self._mission_flight = None  # re-entered AUTO resumes at the server's current item
            self._return = ReturnFlight(self.vehicle.state, self._rtl_alt_m(),
                                        self.personality.auto) if mode is FlightMode.RTL else None
            if self.mission is not None:
                self.mission.set_active(mode is FlightMode.MISSION)
        if mode in (FlightMode.HOLD, FlightMode.BRAKE, FlightMode.LAND):
            self._set(hold_target=self._hold_here())
        if changed:
            _log.info("mode %s", mode.name)
            self.transport.send(self.heartbeat())

    def _set_armed(self, armed: bool) -> None:
        if armed == self.armed:
            return
        self._set(armed=armed)
        self._auto_armed = False
        self._ground_idle_steps = 0
        if not armed:
            phase = Phase.ON_GROUND if self.vehicle.on_ground else self.phase
            self._set(phase=phase, hold_altitude_m=None)
        self.transport.send(self.heartbeat())
        self._say("Armed" if armed else "Disarmed")

    def _hold_here(self) -> PositionHold:
        s = self.vehicle.state
        return PositionHold(s.x_m, s.y_m, max(s.z_m, 0.0), s.psi_rad)

    # --- input ---------------------------------------------------------------------------

    def handle(self, msg: mavlink.MAVLink_message, link: int) -> None:
        """One received message addressed to the autopilot (or broadcast)."""
        reply = self.transport.reply_to(link)
        kind = msg.get_type()
        if (kind == "STATUSTEXT" and self.track_start_s is None
                and msg.get_srcComponent() == SERVICE_COMPONENT_ID
                and str(msg.text).startswith(FLYING_TEXT.decode())):
            self._track_text_seen = True  # world time starts with this tick's answer
        if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            self._on_setpoint(msg)
        elif kind == "SET_ATTITUDE_TARGET":
            self._refuse_setpoint("SET_ATTITUDE_TARGET not emulated")
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg, reply)
        elif kind == "SET_MODE":
            result = self._request_mode_word(int(msg.custom_mode))
            self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result, msg, reply)
        elif kind == "TIMESYNC":
            if int(msg.tc1) == 0:  # a request: answer with our (simulated) time in ns
                reply(mavlink.MAVLink_timesync_message(self.t_us * 1000, int(msg.ts1)))
        elif kind == "HEARTBEAT":
            return
        elif kind == "NAMED_VALUE_FLOAT" and str(msg.name).rstrip("\0") == PHASE_ANSWER_NAME:
            # The companion's answer while it streams no setpoint (IDLE, arming, take-off...).
            if msg.get_srcComponent() == SERVICE_COMPONENT_ID:
                self._on_answer(int(msg.time_boot_ms), msg)
        else:
            for handler in self.handlers:
                if handler.handle(msg, reply, self.t_s):
                    return

    def _on_setpoint(self, msg: mavlink.MAVLink_message) -> None:
        rules = self.personality.setpoint_rules
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            decoded = decode_local_ned(msg, rules, self.vehicle.state, self.clock.step)
        else:
            decoded = decode_global_int(msg, rules, self.vehicle.state, self.world,
                                        self.clock.step)
        if isinstance(decoded, str):
            self._refuse_setpoint(decoded)
            return
        vx, vy, vz, omega, saturated = self._saturate(
            decoded.vx_mps, decoded.vy_mps, decoded.vz_mps, decoded.omega_rad_s)
        if saturated:
            self.saturated_setpoints += 1
        self._on_answer(decoded.time_boot_ms, msg)
        self._set(setpoint=replace(decoded, vx_mps=vx, vy_mps=vy, vz_mps=vz, omega_rad_s=omega))

    def _refuse_setpoint(self, reason: str) -> None:
        """Count a refused setpoint, say so once per reason, and act as the autopilot does."""
        self.refused_setpoints += 1
        self.warn_once(reason, f"Setpoint refused: {reason}")
        if (self.personality.refusal_stops and self.mode is FlightMode.GUIDED
                and self.phase is Phase.IN_AIR):
            # ArduPilot: mode_guided.init(true), the vehicle stops and holds where it is
            self._set(setpoint=None, hold_target=self._hold_here())

    def _on_answer(self, stamp_ms: int, msg: mavlink.MAVLink_message) -> None:
        """A lockstep answer (a setpoint, or the companion's GA_PHASE) stamped ``stamp_ms``."""
        self.lockstep_stamp_ms = max(self.lockstep_stamp_ms, stamp_ms)
        if self._track_text_seen and self.track_start_s is None:
            self.track_start_s = stamp_ms / 1000.0
        if (
            not self.companion_heard
            # the stamp of a LOCAL_POSITION_NED sent, or of now (the boot-time one at t = 0,
            # answered before the clock starts)
            and (stamp_ms in self._lpn_stamps or stamp_ms == time_boot_ms(self.t_us))
            and (msg.get_srcSystem(), msg.get_srcComponent()) == (SYSTEM_ID, SERVICE_COMPONENT_ID)
        ):
            self.companion_heard = True

    def _saturate(
        self, vx: float, vy: float, vz: float, omega: float
    ) -> tuple[float, float, float, float, bool]:
        out = self.limits.apply(vx, vy, vz, omega)
        saturated = (out.vx_mps != vx or out.vy_mps != vy or out.vz_mps != vz
                     or out.omega_rad_s != omega)
        return out.vx_mps, out.vy_mps, out.vz_mps, out.omega_rad_s, saturated

    # --- commands ------------------------------------------------------------------------

    def _ack(self, command: int, result: int, msg: mavlink.MAVLink_message,
             reply: SendFn) -> None:
        self.command_acks += 1
        reply(mavlink.MAVLink_command_ack_message(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_command(self, msg: mavlink.MAVLink_message, reply: SendFn) -> None:
        command = int(msg.command)
        if msg.get_type() == "COMMAND_LONG":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                      msg.param6, msg.param7)
            confirmation = int(msg.confirmation)
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x),
                      float(msg.y), float(msg.z))
            confirmation = 0
        key = (msg.get_srcSystem(), msg.get_srcComponent(), command)
        previous = self._last_cmd.get(key)
        if confirmation > 0 and previous is not None and _same(previous[0], params):
            # a retransmission of a command already acted on: same answer, no second action
            self._ack(command, previous[1], msg, reply)
            return
        result, after = self._execute(command, params)
        self._last_cmd[key] = (params, result)
        self._ack(command, result, msg, reply)
        for follow_up in after:
            reply(follow_up)

    def _execute(
        self, command: int, p: tuple[float, ...]
    ) -> tuple[int, list[mavlink.MAVLink_message]]:
        c = mavlink
        handlers: dict[int, Callable[[tuple[float, ...]], tuple[int, list[Any]]]] = {
            c.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            c.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            c.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            c.MAV_CMD_NAV_LAND: lambda _p: (self._request_mode(FlightMode.LAND), []),
            c.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda _p: (self._request_mode(FlightMode.RTL), []),
            c.MAV_CMD_NAV_LOITER_UNLIM: lambda _p: (self._request_mode(FlightMode.HOLD), []),
            c.MAV_CMD_MISSION_START: self._cmd_mission_start,
            c.MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_mission_current,
            c.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            c.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_interval,
            c.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_interval,
            c.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities,
            c.MAV_CMD_GET_HOME_POSITION: lambda _p: (
                c.MAV_RESULT_ACCEPTED, [nav.home_position(self.t_us, self.world)]),
        }
        handler = handlers.get(command)
        if handler is None:
            return c.MAV_RESULT_UNSUPPORTED, []
        return handler(p)

    def _refuse(self, request: ModeRequest) -> int:
        if request.result != mavlink.MAV_RESULT_ACCEPTED and request.reason:
            self._say(request.reason, mavlink.MAV_SEVERITY_WARNING)
        return request.result

    def _cmd_arm(self, p: tuple[float, ...]) -> tuple[int, list[Any]]:
        arm = p[0] == 1.0
        if not arm and p[0] != 0.0:
            return self._refuse(ModeRequest(mavlink.MAV_RESULT_DENIED,
                                            f"Arm: param1 {p[0]!r} is neither 0 nor 1")), []
        if arm:
            if self.armed:
                return mavlink.MAV_RESULT_ACCEPTED, []
            reason = self._arm_refusal()
            if reason:
                return self._refuse(ModeRequest(mavlink.MAV_RESULT_DENIED, reason)), []
            self._set_armed(True)
            self._set(phase=Phase.ON_GROUND)
            return mavlink.MAV_RESULT_ACCEPTED, []
        if not self.armed:
            return mavlink.MAV_RESULT_ACCEPTED, []
        if not self.vehicle.on_ground and p[1] != FORCE_DISARM_MAGIC:
            return self._refuse(ModeRequest(mavlink.MAV_RESULT_DENIED,
                                            "Disarm refused: in flight (force: 21196)")), []
        self._set_armed(False)
        return mavlink.MAV_RESULT_ACCEPTED, []

    def _arm_refusal(self) -> str:
        """Why arming would be refused now ('' when it would be accepted)."""
        s = self.vehicle.state
        if not self.vehicle.on_ground:
            return "Arming refused: not on the ground"
        if max(abs(s.phi_rad), abs(s.theta_rad)) > self.profile.max_arming_tilt_rad:
            return "Arming refused: vehicle tilted"
        if self.mode in (FlightMode.LAND, FlightMode.BRAKE, FlightMode.RTL,
                         FlightMode.TAKEOFF) or (
                self.mode is FlightMode.MISSION and not self.personality.arms_in_mission):
            return f"Arming refused in mode {self.mode_name()}"
        if (self.mode is FlightMode.GUIDED and not self.stream_active()
                and self.personality.guided_needs_stream):
            return "Arming refused: OFFBOARD without setpoints"
        return ""

    def _cmd_set_mode(self, p: tuple[float, ...]) -> tuple[int, list[Any]]:
        if not math.isfinite(p[0]) or not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return self._refuse(ModeRequest(
                mavlink.MAV_RESULT_DENIED, "Set mode: param1 needs CUSTOM_MODE_ENABLED (1)")), []
        word = self.personality.modes.custom_mode_from_set_mode(p[1], p[2])
        if word is None:
            return self._refuse(ModeRequest(
                mavlink.MAV_RESULT_DENIED, f"Set mode: unknown mode {p[1]:g}/{p[2]:g}")), []
        return self._request_mode_word(word), []

    def _request_mode_word(self, word: int) -> int:
        mode = self.personality.modes.flight_mode(word)
        if mode is FlightMode.UNKNOWN:
            return self._refuse(ModeRequest(mavlink.MAV_RESULT_DENIED,
                                            f"Set mode: {self.personality.modes.name(word)}"
                                            " is not emulated"))
        return self._request_mode(mode)

    def _request_mode(self, mode: FlightMode) -> int:
        if mode is self.mode:
            return mavlink.MAV_RESULT_ACCEPTED
        if mode is FlightMode.TAKEOFF:
            return self._cmd_takeoff((math.nan,) * 7)[0]
        decision = self.personality.check_mode(mode, self.view())
        if decision.result == mavlink.MAV_RESULT_ACCEPTED and mode is FlightMode.MISSION:
            decision = self._check_mission()
        if decision.result != mavlink.MAV_RESULT_ACCEPTED:
            return self._refuse(decision)
        if mode is FlightMode.LAND:
            if not self.armed or self.vehicle.on_ground:
                self._set_mode(mode)
                return mavlink.MAV_RESULT_ACCEPTED
            self._set(phase=Phase.LANDING)
        elif self.phase is Phase.LANDING:
            self._set(phase=Phase.IN_AIR)
        if self.phase is Phase.TAKEOFF:
            self._set(phase=Phase.IN_AIR)  # any mode change ends the take-off where it is
        self._set_mode(mode)
        return mavlink.MAV_RESULT_ACCEPTED

    def _first_item(self) -> int:
        return 1 if self.personality.mission_home_item else 0

    def _check_mission(self) -> ModeRequest:
        """May AUTO / MISSION start: a mission to fly, and (on the ground, armed) a take-off."""
        records = self.mission.records if self.mission is not None else ()
        first = self._first_item()
        if len(records) <= first:
            return ModeRequest(mavlink.MAV_RESULT_DENIED, "Auto: no mission")
        if self.armed and self.vehicle.on_ground:
            navs = [r.command for r in records[first:] if r.command < 80]
            if not navs or navs[0] != mavlink.MAV_CMD_NAV_TAKEOFF:
                return ModeRequest(mavlink.MAV_RESULT_DENIED, "Auto: Missing Takeoff Cmd")
        return ModeRequest(mavlink.MAV_RESULT_ACCEPTED)

    def _cmd_mission_start(self, p: tuple[float, ...]) -> tuple[int, list[Any]]:
        """MAV_CMD_MISSION_START: AUTO / MISSION from item param1 (0: the current one)."""
        if (self.mission is not None and math.isfinite(p[0]) and p[0] > 0
                and not self.mission.set_current(int(p[0]))):
            return self._refuse(ModeRequest(mavlink.MAV_RESULT_DENIED,
                                                f"Mission start: no item {p[0]:g}")), []
        result = self._request_mode(FlightMode.MISSION)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            self._auto_armed = self.armed
        return result, []

    def _cmd_set_mission_current(self, p: tuple[float, ...]) -> tuple[int, list[Any]]:
        if self.mission is None or not math.isfinite(p[0]) or not self.mission.set_current(
                int(p[0])):
            return mavlink.MAV_RESULT_DENIED, []
        return mavlink.MAV_RESULT_ACCEPTED, []

    def _rtl_alt_m(self) -> float:
        return float(self.params.get(self.personality.rtl_alt_param)) * \
            self.personality.rtl_alt_scale

    def _auto_setpoint(self) -> Setpoint | None:
        """AUTO / MISSION and RTL (None: nothing to fly, e.g. waiting on the ground)."""
        s = self.vehicle.state
        if self.phase is Phase.ON_GROUND:
            if self.mode is FlightMode.RTL:
                return None
            if self.personality.mission_start_needs_command and not self._auto_armed:
                return None
        if self._return is not None:
            result = self._return.step(s)
        else:
            result = self._mission_step()
            if result is None:
                return None
        if result.event is Event.RTL:
            self._return = ReturnFlight(s, self._rtl_alt_m(), self.personality.auto)
            result = self._return.step(s)
        if result.event is Event.LAND:
            assert result.setpoint is not None
            sp = result.setpoint
            self._set(phase=Phase.LANDING,
                      hold_target=PositionHold(sp.x_m, sp.y_m, max(s.z_m, 0.0), sp.psi_rad))
            return Land(sp.x_m, sp.y_m, sp.psi_rad, self.profile.descent_rate_mps)
        if result.event is Event.DONE:
            self._say("Mission complete")
            if not self.personality.auto.hold_at_end:
                self._set_mode(FlightMode.HOLD)  # PX4: AUTO.LOITER
            self._set(hold_target=result.setpoint)  # over the last item (both)
            if self.mode is FlightMode.HOLD:
                return None
        if self.phase is Phase.ON_GROUND and result.setpoint is not None:
            self._set(phase=Phase.IN_AIR)
        return result.setpoint

    def _mission_step(self) -> MissionStep | None:
        mission = self.mission
        if mission is None:
            return None
        s = self.vehicle.state
        records = mission.records
        flight = self._mission_flight
        start = max(mission.current_seq, self._first_item())
        if flight is None or flight.items is not records:
            flight = MissionFlight(records, start, self._first_item(), self.world,
                                   self.personality.auto, s)
            self._mission_flight = flight
            self._mission_seq_seen = mission.current_seq
        elif mission.current_seq != self._mission_seq_seen:
            flight.goto(start)  # MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT from outside
            self._mission_seq_seen = mission.current_seq
        result = flight.step(s, self.t_s)
        if result.reached_seq is not None:
            mission.item_reached(result.reached_seq)
        if result.current_seq is not None and result.current_seq != mission.current_seq:
            mission.set_current(result.current_seq)
        self._mission_seq_seen = mission.current_seq
        return result

    def _cmd_takeoff(self, p: tuple[float, ...]) -> tuple[int, list[Any]]:
        alt_m, warning = self.personality.takeoff_altitude_m(
            p[6], self.world.home_alt_m, self._default_takeoff_alt()
        )
        if warning:
            self._say(warning, mavlink.MAV_SEVERITY_WARNING)
        if not math.isfinite(alt_m) or alt_m < 0.5 or alt_m > 100.0:
            return self._refuse(ModeRequest(
                mavlink.MAV_RESULT_DENIED, f"Takeoff: altitude {alt_m:.1f} m outside 0.5..100")), []
        if self.phase is Phase.TAKEOFF and abs(alt_m - self.takeoff_alt_m) < 1e-6:
            return mavlink.MAV_RESULT_ACCEPTED, []  # already climbing there
        if self.phase is Phase.IN_AIR:
            if abs(self.vehicle.state.z_m - alt_m) <= self.profile.takeoff_done_margin_m * 2:
                return mavlink.MAV_RESULT_ACCEPTED, []  # already where it would go
            return self._refuse(ModeRequest(mavlink.MAV_RESULT_FAILED,
                                            "Takeoff: already flying")), []
        decision = self.personality.check_takeoff(self.view())
        if decision.result != mavlink.MAV_RESULT_ACCEPTED:
            return self._refuse(decision), []
        s = self.vehicle.state
        takeoff_target = PositionHold(s.x_m, s.y_m, alt_m, s.psi_rad,
                                      max_climb_mps=self.profile.climb_rate_mps)
        if self.personality.takeoff_mode is not None:
            self._set_mode(self.personality.takeoff_mode)
        self._set(takeoff_alt_m=alt_m, hold_target=takeoff_target, phase=Phase.TAKEOFF)
        self._auto_armed = True  # ArduPilot's do_user_takeoff sets auto_armed
        self._say(f"Takeoff to {alt_m:.1f} m")
        return mavlink.MAV_RESULT_ACCEPTED, []

    def _default_takeoff_alt(self) -> float:
        try:
            return float(self.params.get("MIS_TAKEOFF_ALT"))
        except KeyError:
            return self.profile.default_takeoff_alt_m

    def _cmd_request_message(self, p: tuple[float, ...]) -> tuple[int, list[Any]]:
        msg_id = int(p[0]) if math.isfinite(p[0]) else -1
        if not self.can_send(msg_id):
            return self.personality.request_unknown_result, []
        return mavlink.MAV_RESULT_ACCEPTED, self._message(msg_id)

    def _cmd_capabilities(self, p: tuple[float, ...]) -> tuple[int, list[Any]]:
        if p[0] != 1.0:
            return mavlink.MAV_RESULT_ACCEPTED, []
        return mavlink.MAV_RESULT_ACCEPTED, [self.autopilot_version()]

    def _cmd_set_interval(self, p: tuple[float, ...]) -> tuple[int, list[Any]]:
        msg_id = int(p[0]) if math.isfinite(p[0]) else -1
        if not math.isfinite(p[1]):
            return mavlink.MAV_RESULT_DENIED, []
        if not self.schedule.streamable(msg_id):
            return self.personality.interval_unknown_result, []
        self.schedule.set_interval_us(msg_id, p[1])
        return mavlink.MAV_RESULT_ACCEPTED, []

    def _cmd_get_interval(self, p: tuple[float, ...]) -> tuple[int, list[Any]]:
        msg_id = int(p[0]) if math.isfinite(p[0]) else -1
        if not self.schedule.streamable(msg_id):
            return mavlink.MAV_RESULT_DENIED, []
        interval = self.schedule.interval_us(msg_id)
        return mavlink.MAV_RESULT_ACCEPTED, [
            mavlink.MAVLink_message_interval_message(msg_id, interval)
        ]

    # --- the step ------------------------------------------------------------------------

    def start(self) -> None:
        """Send what a booting autopilot sends at t = 0 (everything due at step 0)."""
        self._emit_due()

    def _guided_setpoint(self) -> Setpoint | None:
        sp = self.setpoint
        if sp is None:
            return None
        if not self.stream_active():
            if self.personality.position_targets_expire or not sp.has_position:
                return None
            if sp.velocity:
                # ArduPilot after GUID_TIMEOUT: the velocity part zeroed, the destination kept
                sp = replace(sp, vx_mps=0.0, vy_mps=0.0, vz_mps=0.0, omega_rad_s=0.0,
                             velocity=False)
        if not isinstance(self.last_command, _VELOCITY_KINDS):
            self._set(hold_altitude_m=None)  # a new velocity stream: latch afresh
        if not sp.velocity_yaw_rate:
            return self._trajectory(sp)
        if abs(sp.vz_mps) < 1e-3:
            if self.hold_altitude_m is None:
                self._set(hold_altitude_m=self._altitude_target())
            key = (sp, self.hold_altitude_m)
            if key != self._guided_key:  # the same set-point every step until a new one
                self._guided_key = key
                self._guided = VelocityYawRate(sp.vx_mps, sp.vy_mps,
                                               hold_altitude_m=self.hold_altitude_m,
                                               yaw_rate_rad_s=sp.omega_rad_s)
            return self._guided
        if self.hold_altitude_m is not None:
            self._set(hold_altitude_m=None)
        key = (sp, None)
        if key != self._guided_key:
            self._guided_key = key
            self._guided = VelocityYawRate(sp.vx_mps, sp.vy_mps, vz_mps=sp.vz_mps,
                                           yaw_rate_rad_s=sp.omega_rad_s)
        return self._guided

    def _trajectory(self, sp: CompanionSetpoint) -> Trajectory:
        """A position and / or velocity target with a heading (the position controller's)."""
        z_m = sp.z_m
        if z_m is None and abs(sp.vz_mps) < 1e-3:
            if self.hold_altitude_m is None:
                self._set(hold_altitude_m=self._altitude_target())
            z_m = self.hold_altitude_m
        elif self.hold_altitude_m is not None:
            self._set(hold_altitude_m=None)
        key = (sp, z_m)
        if key != self._guided_key or not isinstance(self._guided, Trajectory):
            self._guided_key = key
            self._guided = Trajectory(sp.x_m, sp.y_m, z_m, sp.vx_mps, sp.vy_mps,
                                      0.0 if sp.z_m is None and z_m is not None else sp.vz_mps,
                                      sp.psi_rad, sp.omega_rad_s)
        return self._guided

    def _flight_setpoint(self) -> Setpoint:
        if (self.mode is FlightMode.GUIDED and self.setpoint is not None
                and not self.stream_active()
                and self.personality.stream_loss_action is StreamLossAction.SWITCH_TO_HOLD):
            self._offboard_lost()
        if not self.armed:
            return IDLE
        s = self.vehicle.state
        if self.phase is Phase.TAKEOFF:
            if s.z_m >= self.takeoff_alt_m - self.profile.takeoff_done_margin_m:
                self._set(phase=Phase.IN_AIR)
                self._say("Takeoff complete")
                after = self.personality.mode_after_takeoff
                if after is not None:
                    self._set_mode(after)
                self._set(hold_target=PositionHold(s.x_m, s.y_m, self.takeoff_alt_m, s.psi_rad))
            assert self.hold_target is not None  # set by _cmd_takeoff
            return self.hold_target
        if self.phase is Phase.LANDING or self.mode is FlightMode.LAND:
            if self.phase is not Phase.LANDING:
                self._set(phase=Phase.LANDING)
            if self.vehicle.on_ground:
                self._set(landed_steps=self.landed_steps + 1)
                if self.landed_steps * self.clock.step_us >= self.personality.landed_disarm_s * 1e6:
                    self._set(landed_steps=0, phase=Phase.ON_GROUND)
                    self._set_armed(False)
                    return IDLE
            else:
                self._set(landed_steps=0)
            hold = self.hold_target or self._hold_here()
            return Land(hold.x_m, hold.y_m, hold.psi_rad, self.profile.descent_rate_mps)
        if self.mode in (FlightMode.MISSION, FlightMode.RTL):
            auto = self._auto_setpoint()
            if auto is not None:
                return auto
        if self.phase is Phase.ON_GROUND:
            sp = self.setpoint
            lift = (self.personality.setpoints_lift_off and self.mode is FlightMode.GUIDED
                    and sp is not None and self.stream_active()
                    and (sp.vz_mps > 0.2 or (sp.z_m is not None and sp.z_m > 0.5)))
            guided = self._guided_setpoint() if lift else None
            if guided is None:
                return self._idle_on_the_ground()
            self._set(phase=Phase.IN_AIR)
            return guided
        # in the air
        if self.mode is FlightMode.GUIDED:
            if self.personality.accepts_setpoints(self.view()):
                guided = self._guided_setpoint()
                if guided is not None:
                    return guided
                if self.setpoint is not None:
                    return self._stream_lost()
            if self.hold_target is None:
                self._set(hold_target=self._hold_here())
            return self.hold_target
        if self.hold_target is None:
            self._set(hold_target=self._hold_here())
        if self.mode in self.personality.pilot_throttle_modes:
            # ArduPilot LOITER / ALT_HOLD follow the pilot's throttle; with no RC it sits at
            # its minimum: the vehicle descends at the pilot's full descent rate and lands.
            if self.vehicle.on_ground:
                self._set(phase=Phase.ON_GROUND)
                return self._idle_on_the_ground()
            hold = self.hold_target
            return Land(hold.x_m, hold.y_m, hold.psi_rad, self.personality.no_rc_descent_mps)
        return self.hold_target

    def _idle_on_the_ground(self) -> Idle:
        """Armed on the ground, not lifting off: auto-disarm after the personality's delay
        (ArduPilot DISARM_DELAY, PX4 COM_DISARM_PRFLT; 0 = never), as both do."""
        self._ground_idle_steps += 1
        delay_s = float(self.params.get(self.personality.disarm_delay_param))
        if delay_s > 0 and self._ground_idle_steps * self.clock.step_us >= delay_s * 1e6:
            self._say("Auto-disarm: on the ground, not taking off")
            self._set_armed(False)
        return IDLE

    def _offboard_lost(self) -> None:
        """PX4: the stream stopped for COM_OF_LOSS_T: leave OFFBOARD for AUTO.LOITER."""
        self._say("Offboard lost: holding", mavlink.MAV_SEVERITY_WARNING)
        self._set(setpoint=None)
        self._set_mode(FlightMode.HOLD)

    def _stream_lost(self) -> Setpoint:
        """ArduPilot: GUIDED setpoints older than GUID_TIMEOUT: velocity zeroed, still GUIDED."""
        self.warn_once(f"guided-timeout-{self.setpoint.received_step if self.setpoint else 0}",
                       "Guided: setpoints timed out, velocity zeroed")
        if self.hold_altitude_m is None:
            self._set(hold_altitude_m=self._altitude_target())
        return VelocityYawRate(0.0, 0.0, hold_altitude_m=self.hold_altitude_m)

    def _altitude_target(self) -> float:
        """The altitude to hold when the climb rate goes to zero: the position controller's
        target carries over (as on both autopilots), else where the vehicle is."""
        last = self.last_command
        if isinstance(last, PositionHold):
            return last.z_m
        if isinstance(last, VelocityYawRate) and last.hold_altitude_m is not None:
            return last.hold_altitude_m
        if isinstance(last, Trajectory) and last.z_m is not None:
            return last.z_m
        return max(self.vehicle.state.z_m, 0.0)

    def step(self) -> None:
        """Advance one control period (see the module docstring)."""
        idle_before = self._ground_idle_steps
        command = self._shaped(self._flight_setpoint())
        if self._ground_idle_steps == idle_before:
            self._ground_idle_steps = 0  # not idle on the ground this step: the count restarts
        if command != self.last_command:  # frozen dataclasses: equal values, same set-point
            self.vehicle.command(command)
            self.last_command = command
        self.vehicle.advance(self.clock.step_us / 1e6)
        self.clock.advance()
        self._emit_due()
        if self.truth is not None:
            self._truth_row()
        send = self.transport.send
        now_s = self.t_s
        for handler in self.handlers:
            handler.tick(now_s, send)

    def _shaped(self, command: Setpoint) -> Setpoint:
        """A GUIDED velocity through the personality's kinematic shaping (if it has one); the
        shaped path starts afresh from the vehicle whenever another set-point intervened."""
        limits = self.personality.velocity_shaping(self.params.get) if self.shaping else None
        if limits is None or not isinstance(command, VelocityYawRate):
            self._shaper.engaged = False
            return command
        if not self._shaper.engaged:
            s = self.vehicle.state
            self._shaper.reset(s.x_m, s.y_m, s.vx_mps, s.vy_mps)
        self._shaper.set_limits(limits)
        return self._shaper.step(command)

    def _emit_due(self) -> None:
        for msg_id in self.schedule.due(self.clock.step):
            for msg in self._message(msg_id):
                self.transport.send(msg)

    def _truth_row(self) -> None:
        assert self.truth is not None
        s = self.vehicle.state
        sp = self.setpoint
        row: list[object] = [
            self.t_s, s.x_m, s.y_m, s.z_m, s.vx_mps, s.vy_mps, s.vz_mps,
            s.phi_rad, s.theta_rad, s.psi_rad, s.psi_dot_rad_s,
            int(self.armed), self.mode_name(), self.phase.name,
        ]
        if sp is None:
            row += [-1, math.nan, math.nan, math.nan, math.nan]
        else:
            row += [sp.time_boot_ms, sp.vx_mps, sp.vy_mps, sp.vz_mps, sp.omega_rad_s]
        row.append(type(self.last_command).__name__)
        for x, y in self.world.obstacle_positions(self.world_t_s):
            row += [x, y]
        self.truth.row(row)

    # --- lockstep ------------------------------------------------------------------------

    def lockstep_wait_stamp_ms(self) -> int | None:
        """The time_boot_ms an answer must carry before the next step, or None (free-run).

        The last LOCAL_POSITION_NED was stamped with the current time and the companion
        answers it with that stamp. Waiting applies once the companion has answered one
        LOCAL_POSITION_NED (:attr:`companion_heard`: in every phase from then on), or, for a
        companion that only streams setpoints, while that stream is active. After a timeout
        nothing waits until an answer newer than the one before it arrives.
        """
        if self.lockstep_stamp_ms <= self._lockstep_given_up_ms:
            return None
        if not (self.companion_heard or self.stream_active()):
            return None
        if self.position_sent_now():
            stamp = time_boot_ms(self.t_us)
            return None if self.lockstep_stamp_ms >= stamp else stamp
        return None

    def position_sent_now(self) -> bool:
        """LOCAL_POSITION_NED went out at the current step (the lockstep's waiting points)."""
        return mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED in self.schedule.due(self.clock.step)

    def lockstep_engaged(self) -> bool:
        """The companion paces the clock: it answered a LOCAL_POSITION_NED, no wait for an
        answer has timed out since its last one, and LOCAL_POSITION_NED still streams (with
        its stream turned off nothing would wait: the clock free-runs, paced)."""
        return (
            self.companion_heard
            and self.lockstep_stamp_ms > self._lockstep_given_up_ms
            and self.schedule.interval_us(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED) > 0
        )

    def lockstep_timed_out(self) -> None:
        """The wall-clock wait for an answer expired: free-run until a newer one arrives."""
        self._lockstep_given_up_ms = self.lockstep_stamp_ms
        self.lockstep_timeouts += 1
        self._say(f"Lockstep: no answer for {time_boot_ms(self.t_us)} ms, free-running",
                  mavlink.MAV_SEVERITY_NOTICE)


def _same(a: Sequence[float], b: Sequence[float]) -> bool:
    return all((x == y) or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b, strict=True))


__all__ = ["AUTOPILOT_COMPONENT_ID", "SYSTEM_ID", "Autopilot", "SetpointLimits", "Vehicle"]
