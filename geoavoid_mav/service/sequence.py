"""Command sequencing: the machine's actions as the autopilot profile's commands, one after
another, and the reads before a flight (the offboard-loss timeout, the velocity shaping).

- :class:`CommandSequence`: a profile's command list, each to be ACCEPTED in turn;
- :func:`action_commands`: which commands an :class:`~geoavoid_mav.service.machine.Action`
  is for a profile; :func:`origin_requests`: GPS_GLOBAL_ORIGIN and HOME_POSITION asked for;
- :class:`Preflight`: the check of the autopilot's offboard-loss timeout (docs/service.md,
  "Pre-flight") and the reads of its velocity-shaping parameters, started with LOADING.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from geoavoid_mav.mavlink.commands import CommandResult, CommandSender, CommandSpec
from geoavoid_mav.mavlink.link import MavlinkLink
from geoavoid_mav.mavlink.messages import mavlink
from geoavoid_mav.mavlink.param_check import CheckState, ParamCeilingCheck
from geoavoid_mav.mavlink.profiles import AutopilotProfile
from geoavoid_mav.mavlink.typed import Message
from geoavoid_mav.service.config import ServiceConfig
from geoavoid_mav.service.machine import Action, CommandStatus
from geoavoid_mav.service.telemetry import Announcer

Target = tuple[int, int]


class CommandSequence:
    """Runs a profile's command sequence one command after another (each must be ACCEPTED).

    A refusal of a *resent* command is not taken as a failure: over a lossy link the first
    copy may have been carried out and its ACK lost, and the copy is then refused (a second
    NAV_TAKEOFF in the climb: ArduCopter's ``do_user_takeoff`` refuses once airborne). The
    machine judges by the vehicle's state instead (the HEARTBEAT's arming and mode, the
    altitude), bounded by the phase timeout."""

    def __init__(
        self,
        sender: CommandSender,
        specs: tuple[CommandSpec, ...],
        label: str,
        now_wall_s: float,
    ) -> None:
        self._sender = sender
        self._specs = list(specs)
        self.label = label
        self.status = CommandStatus.PENDING
        self.error = ""
        self._pending = sender.start(self._specs.pop(0), now_s=now_wall_s) if self._specs else None
        if self._pending is None:
            self.status = CommandStatus.ACCEPTED

    def cancel(self) -> None:
        """Stop it: the command in flight is no longer resent, the rest never sent."""
        if self._pending is not None:
            self._sender.cancel(self._pending)
            self._pending = None
        self._specs.clear()

    def update(self, now_wall_s: float) -> None:
        """Follow the command in flight: the next one once ACCEPTED, FAILED on a refusal."""
        pending = self._pending
        if pending is None or not pending.done:
            return
        refused_resend = pending.attempts > 1 and pending.result not in (
            CommandResult.ACCEPTED, CommandResult.TIMEOUT, CommandResult.CANCELLED
        )
        if pending.result is not CommandResult.ACCEPTED and not refused_resend:
            self.status = CommandStatus.FAILED
            result = pending.result.name if pending.result is not None else "?"
            self.error = f"{pending.spec.name}: {result}"
            self._pending = None
            return
        if self._specs:
            self._pending = self._sender.start(self._specs.pop(0), now_s=now_wall_s)
        else:
            self._pending = None
            self.status = CommandStatus.ACCEPTED


def action_commands(
    profile: AutopilotProfile,
    action: Action,
    target: Target,
    altitude_m: float,
    home_alt_amsl_m: float | None,
) -> tuple[CommandSpec, ...]:
    """The profile's commands for one of the machine's autopilot actions (ARM, TAKEOFF to
    ``altitude_m``, ENTER_OFFBOARD, HOLD, LAND)."""
    if action is Action.ARM:
        return tuple(profile.arm(target))
    if action is Action.TAKEOFF:
        return tuple(profile.takeoff(altitude_m, home_alt_amsl_m, target))
    if action is Action.ENTER_OFFBOARD:
        return tuple(profile.enter_offboard(target))
    if action is Action.HOLD:
        return tuple(profile.hold(target))
    if action is Action.LAND:
        return tuple(profile.land(target))
    raise AssertionError(action)  # pragma: no cover - the shell's own actions are not here


def origin_requests(target: Target) -> tuple[CommandSpec, ...]:
    """MAV_CMD_REQUEST_MESSAGE for GPS_GLOBAL_ORIGIN and HOME_POSITION: the mission is
    placed from the origin, and real ArduCopter sends neither unasked on a link that was
    not up when its EKF set the origin (the start then failed "no GPS_GLOBAL_ORIGIN")."""
    return tuple(
        CommandSpec.of(mavlink.MAV_CMD_REQUEST_MESSAGE, (float(msg_id),), target)
        for msg_id in (
            mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION,
        )
    )


class Preflight:
    """The reads before a flight (started with LOADING, see the module docstring).

    :attr:`check`: the offboard-loss timeout; above GA_LOSS_T_MAX it is set down to that
    (GA_LOSS_T_SET = 1) or the flight refused (0). A SIGKILLed service's last setpoint is
    flown this long (ArduPilot's default 3 s once carried the vehicle into O1).
    :attr:`shaping_tau_s`: the autopilot's velocity-shaping time constant (NaN: not known).
    The flight does not wait for it: an autopilot without those parameters (our
    personalities) flies on GA_LEAD_T / GA_LAG_MARG alone, one that answers (real
    ArduCopter, in milliseconds) gets the allowance as soon as both values are in.
    """

    def __init__(
        self,
        link: MavlinkLink,
        config: ServiceConfig,
        announcer: Announcer,
        t_now: Callable[[], float],
        wall_clock: Callable[[], float],
    ) -> None:
        self._link = link
        self._config = config
        self._announcer = announcer
        self._t_now = t_now
        self._wall = wall_clock
        self.check: ParamCeilingCheck | None = None
        self._reported = False
        self._reads: tuple[ParamCeilingCheck, ...] = ()
        self._profile: AutopilotProfile | None = None
        self.shaping_tau_s = math.nan

    @property
    def _target(self) -> Target:
        return (self._config.target_system, self._config.target_component)

    def start(
        self, profile: AutopilotProfile, loss_max_s: float, may_set: bool, now_wall_s: float
    ) -> None:
        """Both reads, from the start."""
        cfg = self._config
        self._profile = profile
        self._reported = False
        self.check = ParamCeilingCheck(
            self._link,
            self._target,
            profile.offboard_loss_param,
            loss_max_s,
            may_set=may_set,
            resend_s=cfg.command_timeout_s,
            retries=max(1, int(cfg.mission_timeout_s / cfg.command_timeout_s)),
            clock=self._wall,
        )
        self.check.start(now_wall_s)
        self.shaping_tau_s = math.nan
        self._reads = ()
        if profile.response is None:
            return
        self._reads = tuple(
            ParamCeilingCheck.read_only(
                self._link, self._target, name, resend_s=cfg.command_timeout_s,
                retries=cfg.command_retries, clock=self._wall,
            )
            for name in profile.response.names
        )  # fmt: skip
        for read in self._reads:
            read.start(now_wall_s)

    def on_param_value(self, msg: Message) -> bool:
        """A PARAM_VALUE for either read; True when it completed the shaping reads (the
        tuning is then rebuilt with :attr:`shaping_tau_s`)."""
        check = self.check
        if check is not None and check.on_message(msg):
            self._report()
        if any(r.on_message(msg) for r in self._reads):
            return self._apply_response()
        return False

    def tick(self, now_wall_s: float) -> bool:
        """Resends and timeouts; True as :meth:`on_param_value`."""
        check = self.check
        if check is not None and not check.done:
            check.tick(now_wall_s)
            self._report()
        if any(not r.done for r in self._reads):
            for read in self._reads:
                read.tick(now_wall_s)
            return self._apply_response()
        return False

    @property
    def status(self) -> CommandStatus:
        """The offboard-loss check as the machine sees it."""
        check = self.check
        if check is None:
            return CommandStatus.IDLE
        if check.state is CheckState.OK:
            return CommandStatus.ACCEPTED
        if check.done:
            return CommandStatus.FAILED
        return CommandStatus.PENDING

    def _apply_response(self) -> bool:
        reads = self._reads
        profile = self._profile
        if not reads or any(not r.done for r in reads) or profile is None:
            return False
        self._reads = ()
        response = profile.response
        assert response is not None  # reads exist only for a profile with response params
        first, second = reads
        if first.state is not CheckState.OK or second.state is not CheckState.OK:
            why = "; ".join(r.reason for r in reads if r.reason)
            self._announcer.say(
                f"response unknown ({why}): GA_LEAD_T alone", mavlink.MAV_SEVERITY_WARNING
            )
            return False
        self.shaping_tau_s = response.shaping_time_constant_s(first.value, second.value)
        return True

    def _report(self) -> None:
        """One STATUSTEXT when the check ends: the value set, or why the flight is refused."""
        check = self.check
        if check is None or not check.done or self._reported:
            return
        self._reported = True
        say, event = self._announcer.say, self._announcer.event
        if check.state is CheckState.OK:
            if check.was_set:
                say(f"{check.name} set to {check.value:g} s")
            event(self._t_now(), f"preflight {check.name} {check.value:g}")
            return
        say(f"start refused: {check.reason}", mavlink.MAV_SEVERITY_ERROR)
        event(self._t_now(), f"preflight refused: {check.reason}")
