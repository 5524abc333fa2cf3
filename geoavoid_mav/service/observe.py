"""What the service knows of the autopilot, read from the dispatcher's newest messages:
freshness on both clocks, home, the estimate's state, and the machine's
:class:`~geoavoid_mav.service.machine.Inputs` gathered at one instant."""

from __future__ import annotations

import math
from typing import cast

from geoavoid_mav.mavlink.dispatcher import Dispatcher, Received
from geoavoid_mav.mavlink.messages import mavlink
from geoavoid_mav.mavlink.profiles import AutopilotProfile
from geoavoid_mav.service.config import ServiceConfig
from geoavoid_mav.service.machine import CommandStatus, Inputs, MissionStatus
from geoavoid_mav.service.ports import ObstacleFeed
from geoavoid_mav.service.snapshot import PositionSample, Snapshot, snapshot

#: A start waits for the autopilot's estimate to be settled, when it says (PX4's
#: ESTIMATOR_STATUS): these flags set (attitude, horizontal velocity, absolute horizontal and
#: vertical position) ...
ESTIMATE_FLAGS_NEEDED = (
    mavlink.ESTIMATOR_ATTITUDE
    | mavlink.ESTIMATOR_VELOCITY_HORIZ
    | mavlink.ESTIMATOR_POS_HORIZ_ABS
    | mavlink.ESTIMATOR_POS_VERT_ABS
)
#: ... none of these (a position held constant for want of aiding, a GPS glitch, an
#: accelerometer fault) ...
ESTIMATE_FLAGS_BAD = (
    mavlink.ESTIMATOR_CONST_POS_MODE | mavlink.ESTIMATOR_GPS_GLITCH | mavlink.ESTIMATOR_ACCEL_ERROR
)
#: ... and the horizontal accuracy within this (PX4 SIH: 0.29 m once settled).
ESTIMATE_ACCURACY_MAX_M = 1.0
#: An ESTIMATOR_STATUS older than this (wall seconds) says nothing: PX4 streams it at 1 Hz or
#: more, an autopilot that never sends it (ArduPilot, our personalities) is not judged.
ESTIMATE_STATUS_MAX_AGE_S = 5.0


class Observer:
    """Read-only views of the dispatcher's newest messages."""

    def __init__(self, dispatcher: Dispatcher, config: ServiceConfig) -> None:
        self._d = dispatcher
        self._config = config

    def t_now(self) -> float:
        """The autopilot's newest time, seconds (0 before any)."""
        t = self._d.autopilot_time_s
        return 0.0 if math.isnan(t) else t

    def fresh(self, msg_type: str, now_wall_s: float, limit_s: float) -> bool:
        """Younger than ``limit_s`` on both clocks: the wall clock catches a frozen autopilot
        or link, the autopilot clock (advanced by the other stream) a stream that stopped
        while simulated time runs faster than real time."""
        d = self._d
        return d.age_s(msg_type, now_wall_s) < limit_s and d.autopilot_age_s(msg_type) < limit_s

    def home_z_ned(self) -> float:
        """HOME_POSITION.z: home's height in the local frame (0 before it comes). Altitude is
        judged above home, as the mission means it: PX4's local origin is not at home (at rest
        after boot its local z read 0.6 m), so -z alone left a take-off short of h."""
        home = self._d.latest("HOME_POSITION")
        if home is None or not math.isfinite(float(home.z)):
            return 0.0
        return float(home.z)

    def home_alt_amsl_m(self) -> float | None:
        """Home's altitude above mean sea level (or the origin's; None before either)."""
        home = self._d.latest("HOME_POSITION")
        if home is not None:
            return int(home.altitude) / 1000.0
        origin = self._d.latest("GPS_GLOBAL_ORIGIN")
        return int(origin.altitude) / 1000.0 if origin is not None else None

    def snapshot(self, sample: PositionSample) -> Snapshot:
        """``sample`` decoded with the newest ATTITUDE (NaN yaw without one) and home."""
        att = self._d.latest("ATTITUDE")
        yaw = float(att.yaw) if att is not None else math.nan
        return snapshot(sample, yaw, self.home_z_ned())

    def latest(self) -> Snapshot | None:
        """The newest position with the newest attitude (None without both)."""
        lpn = self._d.latest("LOCAL_POSITION_NED")
        if lpn is None or self._d.latest("ATTITUDE") is None:
            return None
        return self.snapshot(PositionSample.of(lpn))

    def pose_t_s(self) -> float:
        """Autopilot time of the pose as last known: the older of the newest position and
        attitude stamps (NaN before both)."""
        stamps = [self._d.received(kind) for kind in ("LOCAL_POSITION_NED", "ATTITUDE")]
        if any(r is None for r in stamps):
            return math.nan
        return min(r.autopilot_s for r in stamps if r is not None)

    def estimate_unsettled(self, now_wall_s: float) -> str:
        """Why the autopilot's own estimate is not yet one to start a flight on ("" if it is, or
        if the autopilot does not say). PX4's local position is not at home after boot and
        settles only later (20 s after boot, at rest: (-3.8, -13.1) m with home at (0, 0)); a
        mission placed and judged on it would start from a wrong place."""
        if self._d.age_s("ESTIMATOR_STATUS", now_wall_s) > ESTIMATE_STATUS_MAX_AGE_S:
            return ""
        status = self._d.latest("ESTIMATOR_STATUS")
        if status is None:
            return ""
        flags = int(status.flags)
        if flags & ESTIMATE_FLAGS_NEEDED != ESTIMATE_FLAGS_NEEDED:
            return f"flags 0x{flags:x} lack 0x{ESTIMATE_FLAGS_NEEDED & ~flags:x}"
        if flags & ESTIMATE_FLAGS_BAD:
            return f"flags 0x{flags:x} have 0x{flags & ESTIMATE_FLAGS_BAD:x}"
        accuracy_m = float(status.pos_horiz_accuracy)
        if not accuracy_m <= ESTIMATE_ACCURACY_MAX_M:
            return f"horizontal accuracy {accuracy_m:.2f} m > {ESTIMATE_ACCURACY_MAX_M:g} m"
        return ""

    def inputs(
        self,
        t_s: float,
        now_wall_s: float,
        profile: AutopilotProfile | None,
        feed: ObstacleFeed,
        *,
        blind_ahead: bool,
        start_requested: bool,
        abort_requested: bool,
        shutdown_requested: bool,
        mission: MissionStatus,
        command: CommandStatus,
        preflight: CommandStatus,
        streaming_s: float,
        arrived: bool,
        blocked: bool,
        no_progress: bool,
    ) -> Inputs:
        """The machine's inputs at (``t_s``, ``now_wall_s``): the autopilot's side from the
        dispatcher and ``feed``, the shell's own as given."""
        d = self._d
        cfg = self._config
        heartbeat = d.latest("HEARTBEAT")
        # Liveness from traffic: any valid autopilot message, not the HEARTBEAT alone (on a
        # lossy radio two lost beats are common while positions arrive at 50 Hz).
        link_up = heartbeat is not None and d.link_age_s(now_wall_s) < cfg.heartbeat_timeout_s
        armed = in_offboard = in_hold = False
        if heartbeat is not None and profile is not None:
            armed = profile.is_armed(heartbeat)
            in_offboard = profile.is_offboard(heartbeat)
            in_hold = profile.is_hold(heartbeat)
        lpn = d.latest("LOCAL_POSITION_NED")
        altitude = self.home_z_ned() - float(lpn.z) if lpn is not None else math.nan
        obstacles_fresh = True
        if cfg.require_obstacle_data:
            obstacles_fresh = (
                now_wall_s - feed.last_scan_wall_s() < cfg.obstacle_timeout_s
                and t_s - feed.last_scan_t_s() < cfg.obstacle_timeout_s
            )
        return Inputs(
            t_s=t_s,
            link_up=link_up,
            armed=armed,
            in_offboard=in_offboard,
            in_hold=in_hold,
            altitude_m=altitude,
            position_fresh=self.fresh("LOCAL_POSITION_NED", now_wall_s, cfg.position_timeout_s),
            attitude_fresh=self.fresh("ATTITUDE", now_wall_s, cfg.attitude_timeout_s),
            obstacles_fresh=obstacles_fresh,
            blind_ahead=blind_ahead,
            start_requested=start_requested,
            abort_requested=abort_requested,
            shutdown_requested=shutdown_requested,
            mission=mission,
            command=command,
            streaming_s=streaming_s,
            arrived=arrived,
            blocked=blocked,
            no_progress=no_progress,
            preflight=preflight,
            scan_t_s=feed.last_scan_t_s(),
            pose_t_s=self.pose_t_s(),
            # cast: a latest HEARTBEAT means it was received (latest reads the same entry)
            mode_t_s=(
                cast(Received, d.received("HEARTBEAT")).autopilot_s
                if heartbeat is not None else -math.inf
            ),
        )
