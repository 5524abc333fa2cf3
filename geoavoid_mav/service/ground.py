"""What the ground asks of component 191: MISSION_START / abort (COMMAND_LONG) and its GA_*
parameters (PARAM_*). Each answered at once; a start is only *requested* here (the machine
begins it at the next aligned tick)."""

from __future__ import annotations

import math
from typing import cast

from geoavoid_mav.logsetup import get_logger
from geoavoid_mav.mavlink.messages import SERVICE_COMPONENT_ID, SYSTEM_ID, mavlink, param_id_text
from geoavoid_mav.mavlink.typed import CommandLong, Message, ParamRequest
from geoavoid_mav.service.machine import RESTING_PHASES, Inputs, MachineState, can_start
from geoavoid_mav.service.params import PARAM_SPECS, ParamSpec, ParamStore
from geoavoid_mav.service.telemetry import Announcer, MessageSink

_log = get_logger("serve")
_PARAM_BY_NAME: dict[str, ParamSpec] = {spec.name: spec for spec in PARAM_SPECS}


def for_me(msg: Message) -> bool:
    """Addressed to this component (or broadcast)."""
    system = int(getattr(msg, "target_system", 0))
    component = int(getattr(msg, "target_component", 0))
    return system in (0, SYSTEM_ID) and component in (0, SERVICE_COMPONENT_ID)


class StartRequests:
    """The operator's start and abort, until the next tick takes them."""

    def __init__(self, link: MessageSink, announcer: Announcer, start_align_ms: int) -> None:
        self._link = link
        self._say = announcer.say
        self._align_ms = start_align_ms
        self.start_requested = False
        self.abort_requested = False
        self._start_at_ms = -math.inf  # autopilot ms at or after which a requested start begins

    def start_due(self, t_s: float) -> bool:
        """A start is requested and its aligned time (``start_align_ms``) has come."""
        return self.start_requested and round(t_s * 1000.0) >= self._start_at_ms

    def request(self, t_s: float) -> None:
        """A start accepted at autopilot time ``t_s``: it begins at the next whole multiple
        of ``start_align_ms`` (at once with 0)."""
        self.start_requested = True
        if self._align_ms > 0:
            t_ms = round(t_s * 1000.0)
            self._start_at_ms = (t_ms // self._align_ms + 1) * self._align_ms
        else:
            self._start_at_ms = -math.inf

    def taken(self, started: bool) -> None:
        """A tick read both: the start is over when it began or an abort cancelled it."""
        if started or self.abort_requested:
            self.start_requested = False
        self.abort_requested = False

    def on_command(
        self,
        msg: CommandLong,
        state: MachineState,
        inputs: Inputs,
        rate_problems: tuple[str, ...],
        unsettled: str,
    ) -> None:
        """Answer one COMMAND_LONG addressed to component 191 with its COMMAND_ACK."""
        command = int(msg.command)
        if int(msg.target_component) != SERVICE_COMPONENT_ID:
            return  # broadcast commands are the autopilot's to answer
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if command == mavlink.MAV_CMD_MISSION_START:
            result = self._start(msg, state, inputs, rate_problems, unsettled)
        elif command == mavlink.MAV_CMD_DO_PAUSE_CONTINUE:
            if float(msg.param1) == 0.0:
                self.abort_requested = True
                result = mavlink.MAV_RESULT_ACCEPTED
                _log.warning("abort requested by %d/%d in %s", msg.get_srcSystem(),
                             msg.get_srcComponent(), state.phase.value)
            else:
                # Continue is refused: the service never resumes a flight by itself.
                result = mavlink.MAV_RESULT_DENIED
        self._link.send(
            mavlink.MAVLink_command_ack_message(
                command=command,
                result=result,
                progress=0,
                result_param2=0,
                target_system=msg.get_srcSystem(),
                target_component=msg.get_srcComponent(),
            )
        )

    def _start(
        self,
        msg: Message,
        state: MachineState,
        inputs: Inputs,
        rate_problems: tuple[str, ...],
        unsettled: str,
    ) -> int:
        warning = mavlink.MAV_SEVERITY_WARNING
        if self.start_requested or state.phase not in RESTING_PHASES:
            # A retried START (its ACK lost on the way back) or a duplicate: the flight it
            # asked for is under way, so the same answer again and no second flight.
            return mavlink.MAV_RESULT_ACCEPTED
        if rate_problems:
            # The 50-character STATUSTEXT says which; the log has every rate in full.
            self._say("start refused: low rate: " + "; ".join(rate_problems), warning)
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if unsettled:
            self._say(f"start refused: estimate not settled: {unsettled}", warning)
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if can_start(state, inputs):
            self.request(inputs.t_s)
            _log.info("mission start accepted from %d/%d",
                      msg.get_srcSystem(), msg.get_srcComponent())
            return mavlink.MAV_RESULT_ACCEPTED
        # "start refused in LOADING" (busy) is what a retried start reads as begun.
        text = f"start refused in {state.phase.value}"
        if not inputs.link_up:
            text = "start refused: no autopilot heartbeat"
        elif not inputs.position_fresh:
            text = "start refused: no fresh LOCAL_POSITION_NED"
        self._say(text, warning)
        return mavlink.MAV_RESULT_TEMPORARILY_REJECTED


def on_param(params: ParamStore, msg: Message, link: MessageSink, announcer: Announcer) -> None:
    """A PARAM_* request to component 191: answered, a change logged with who made it."""
    spec = None
    if msg.get_type() == "PARAM_SET":
        # cast: the type name was checked just above
        spec = _PARAM_BY_NAME.get(param_id_text(cast(ParamRequest, msg).param_id))
    before = params.value(spec.name) if spec is not None else math.nan
    replies, reason = params.handle(msg)
    if spec is not None:
        after = params.value(spec.name)
        if after != before:  # float32 on the wire: "changed" below 1e-6 is the rounding
            level = 20 if not math.isclose(before, after, rel_tol=1e-6) else 10
            _log.log(level, "parameter %s = %g %s (was %g), set by %d/%d", spec.name, after,
                     spec.unit, before, msg.get_srcSystem(), msg.get_srcComponent())
    for reply in replies:
        link.send(reply)
    if reason:
        # One rate-limit key for every refusal: hostile input varies the text endlessly.
        announcer.say(reason[:50], mavlink.MAV_SEVERITY_WARNING, log_key="parameter refused")
