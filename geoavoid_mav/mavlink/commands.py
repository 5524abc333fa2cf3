"""MAVLink commands (COMMAND_LONG) with acknowledgement, retries and MAV_RESULT_IN_PROGRESS.

The command protocol (mavlink.io "Command Protocol"): the sender sends COMMAND_LONG, the
target answers COMMAND_ACK with a MAV_RESULT. Without an answer the sender resends the same
command with ``confirmation`` incremented (0 on the first send). An ACK of
MAV_RESULT_IN_PROGRESS means the command runs: no more resends, wait for the final ACK.

:class:`CommandSender` is non-blocking so the service loop keeps streaming setpoints while a
command is pending: ``start`` sends, ``on_message`` takes COMMAND_ACKs, ``tick`` resends on the
wall clock by a :class:`RetryPolicy` (the service's: 0.5 s apart, 3 retries). :func:`run_command`
is the blocking form for the CLI, whose operator commands use :data:`OPERATOR_POLICY`: resends
with backoff until a deadline that fits a lossy telemetry radio. Retry timeouts are the one
place this layer uses wall time (the autopilot's clock may be frozen or running faster than
real time, and the retry exists because of the wire, not the simulation).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import TYPE_CHECKING, cast

from geoavoid_mav.errors import LinkError, ProtocolError
from geoavoid_mav.mavlink.command_spec import CommandSpec
from geoavoid_mav.mavlink.messages import AUTOPILOT_COMPONENT_ID, SYSTEM_ID, mavlink
from geoavoid_mav.mavlink.typed import CommandAck, Message

if TYPE_CHECKING:
    from geoavoid_mav.mavlink.link import MessageLink


DEFAULT_RESEND_S = 0.5
DEFAULT_RETRIES = 3
DEFAULT_IN_PROGRESS_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class RetryPolicy:
    """When to resend a request that got no answer, and when to give up.

    Fields:
        first_wait_s: wait after the first send (a round trip of the link, with margin).
        backoff: each further wait is this many times the one before (1: fixed period); a
            congested radio that loses because it is full is not flooded by resends.
        max_wait_s: the longest wait between two sends.
        retries: resends at most (attempts = retries + 1).
        timeout_s: the deadline from the first send, whatever the retries (inf: none).
    """

    first_wait_s: float
    backoff: float = 1.0
    max_wait_s: float = math.inf
    retries: int = DEFAULT_RETRIES
    timeout_s: float = math.inf

    def __post_init__(self) -> None:
        if not (self.first_wait_s > 0.0 and self.backoff >= 1.0 and self.retries >= 0
                and self.max_wait_s >= self.first_wait_s and self.timeout_s > 0.0):
            raise ValueError(f"RetryPolicy: not a policy: {self}")

    @classmethod
    def fixed(cls, resend_s: float, retries: int) -> RetryPolicy:
        """Resend every ``resend_s``, ``retries`` times (the service's commands)."""
        if not resend_s > 0.0 or retries < 0:
            raise ValueError("resend_s must be > 0, retries >= 0")
        return cls(first_wait_s=resend_s, backoff=1.0, max_wait_s=resend_s, retries=retries)

    def operator(self, timeout_s: float | None = None, retries: int | None = None) -> RetryPolicy:
        """This policy with the CLI's ``--timeout`` / ``--retries`` (None: keep)."""
        return replace(
            self,
            timeout_s=self.timeout_s if timeout_s is None else float(timeout_s),
            retries=self.retries if retries is None else int(retries),
        )

    def wait_s(self, attempts: int) -> float:
        """The wait after the ``attempts``-th send (1 = the first)."""
        return min(self.max_wait_s, self.first_wait_s * self.backoff ** max(0, attempts - 1))


#: The operator's commands (``geoavoid mission start|abort``, the upload's PARAM_SETs) over a
#: 57600-baud telemetry radio losing 30 % each way. A request and its answer are a few dozen
#: bytes (under 10 ms of air time at 5.7 kB/s), but the radio's time slots and the telemetry
#: queued ahead make a round trip 100-300 ms: the first resend after 0.3 s, then 1.5 times
#: longer each, at most 1 s apart. A round trip survives with 0.7^2 = 0.49, so a request
#: fails every time with 0.51^k: 16 sends (15 retries, the last at 13.4 s, its answer
#: awaited until the 15 s deadline) make that 2e-5, so an upload's few PARAM_SETs and the
#: START fail together below 1e-4 (``--timeout``, ``--retries`` change it).
OPERATOR_POLICY = RetryPolicy(
    first_wait_s=0.3, backoff=1.5, max_wait_s=1.0, retries=15, timeout_s=15.0
)


class CommandResult(IntEnum):
    """MAV_RESULT, plus TIMEOUT (-1) when no final answer came."""

    TIMEOUT = -1
    ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
    TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    DENIED = mavlink.MAV_RESULT_DENIED
    UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
    FAILED = mavlink.MAV_RESULT_FAILED
    IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS
    CANCELLED = 6  # MAV_RESULT_CANCELLED; pymavlink 2.4.50's dialect predates it
    COMMAND_LONG_ONLY = mavlink.MAV_RESULT_COMMAND_LONG_ONLY
    COMMAND_INT_ONLY = mavlink.MAV_RESULT_COMMAND_INT_ONLY

    @classmethod
    def of(cls, value: int) -> CommandResult:
        """The member of a wire value; unknown values count as FAILED."""
        try:
            return cls(int(value))
        except ValueError:
            return cls.FAILED


def message_interval_command(
    message_id: int,
    rate_hz: float,
    target: tuple[int, int] = (SYSTEM_ID, AUTOPILOT_COMPONENT_ID),
) -> CommandSpec:
    """MAV_CMD_SET_MESSAGE_INTERVAL: param1 = message id, param2 = interval in microseconds.

    ``rate_hz`` 0 stops the message (interval -1), as the MAVLink definition says.
    """
    if not math.isfinite(rate_hz) or rate_hz < 0.0:
        raise ValueError(f"rate_hz: {rate_hz} is not a rate >= 0")
    interval_us = -1.0 if rate_hz == 0.0 else round(1e6 / rate_hz)
    return CommandSpec.of(
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (float(message_id), float(interval_us)), target
    )


class PendingCommand:
    """A command in flight; read its state, the sender updates it.

    Attributes (read-only properties):
        spec: what was sent.
        attempts: COMMAND_LONGs sent so far (1 + retransmissions).
        result: the final CommandResult, or None while pending.
        progress_pct: the last IN_PROGRESS ACK's ``progress`` (0..100), None if none came.
        result_param2: the final ACK's ``result_param2`` (0 when none).
    """

    def __init__(self, spec: CommandSpec, now_s: float) -> None:
        self._spec = spec
        self._attempts = 1
        self._started_s = now_s
        self._last_sent_s = now_s
        self._in_progress_s: float | None = None
        self._progress_pct: int | None = None
        self._result: CommandResult | None = None
        self._result_param2 = 0

    @property
    def spec(self) -> CommandSpec:
        return self._spec

    @property
    def attempts(self) -> int:
        return self._attempts

    @property
    def result(self) -> CommandResult | None:
        return self._result

    @property
    def done(self) -> bool:
        return self._result is not None

    @property
    def accepted(self) -> bool:
        return self._result is CommandResult.ACCEPTED

    @property
    def in_progress(self) -> bool:
        return self._result is None and self._in_progress_s is not None

    @property
    def progress_pct(self) -> int | None:
        return self._progress_pct

    @property
    def result_param2(self) -> int:
        return self._result_param2

    def __repr__(self) -> str:
        state = self._result.name if self._result is not None else "pending"
        return f"PendingCommand({self._spec.name}, attempts={self._attempts}, {state})"


class CommandSender:
    """Non-blocking COMMAND_LONG sender with ACK matching and bounded retries.

    One command per (command id, target) is in flight at a time: starting the same command to
    the same target again finishes the older one as CANCELLED (it would be impossible to tell
    their ACKs apart). Resends follow ``policy`` when given, else a fixed ``resend_s`` period
    with ``retries`` (:meth:`RetryPolicy.fixed`).
    """

    def __init__(
        self,
        link: MessageLink,
        *,
        resend_s: float = DEFAULT_RESEND_S,
        retries: int = DEFAULT_RETRIES,
        in_progress_timeout_s: float = DEFAULT_IN_PROGRESS_TIMEOUT_S,
        clock: Callable[[], float] = time.monotonic,
        policy: RetryPolicy | None = None,
    ) -> None:
        if not resend_s > 0.0 or retries < 0 or not in_progress_timeout_s > 0.0:
            raise ValueError("resend_s and in_progress_timeout_s must be > 0, retries >= 0")
        self._link = link
        self._policy = policy if policy is not None else RetryPolicy.fixed(resend_s, retries)
        self._in_progress_timeout_s = in_progress_timeout_s
        self._clock = clock
        self._pending: dict[tuple[int, int, int], PendingCommand] = {}

    @property
    def pending(self) -> tuple[PendingCommand, ...]:
        """Commands still waiting for their final answer."""
        return tuple(self._pending.values())

    def start(
        self,
        command_id: int | CommandSpec,
        params: Sequence[float] = (),
        target: tuple[int, int] = (SYSTEM_ID, AUTOPILOT_COMPONENT_ID),
        *,
        now_s: float | None = None,
    ) -> PendingCommand:
        """Send a command now (confirmation 0); a CommandSpec may be passed instead of an id."""
        spec = (
            command_id
            if isinstance(command_id, CommandSpec)
            else CommandSpec.of(command_id, params, target)
        )
        now = self._clock() if now_s is None else now_s
        key = (spec.command_id, *spec.target)
        older = self._pending.pop(key, None)
        if older is not None:
            older._result = CommandResult.CANCELLED
        pending = PendingCommand(spec, now)
        self._pending[key] = pending
        self._send(spec, confirmation=0)
        return pending

    def _send(self, spec: CommandSpec, confirmation: int) -> None:
        p = spec.params
        self._link.send(
            self._link.mav.command_long_encode(
                spec.target[0], spec.target[1], spec.command_id, confirmation,
                p[0], p[1], p[2], p[3], p[4], p[5], p[6],
            )
        )

    def on_message(self, msg: Message) -> PendingCommand | None:
        """Feed any received message; a matching COMMAND_ACK updates its command (returned)."""
        if msg.get_type() != "COMMAND_ACK":
            return None
        msg = cast(CommandAck, msg)  # its type name was checked just above
        # MAVLink 2 ACKs name who they answer; 0 (a MAVLink 1 sender) means anyone.
        ack_system = int(getattr(msg, "target_system", 0))
        ack_component = int(getattr(msg, "target_component", 0))
        if ack_system not in (0, self._link.source_system):
            return None
        if ack_component not in (0, self._link.source_component):
            return None
        for key, pending in self._pending.items():
            command_id, system, component = key
            if command_id != int(msg.command) or msg.get_srcSystem() != system:
                continue
            if component not in (0, msg.get_srcComponent()):
                continue
            result = CommandResult.of(msg.result)
            if result is CommandResult.IN_PROGRESS:
                pending._in_progress_s = self._clock()
                pending._progress_pct = int(getattr(msg, "progress", 0))
                return pending
            pending._result = result
            pending._result_param2 = int(getattr(msg, "result_param2", 0))
            del self._pending[key]
            return pending
        return None

    def tick(self, now_s: float | None = None) -> list[PendingCommand]:
        """Resend what is due, time out what has run out of retries; returns those finished."""
        now = self._clock() if now_s is None else now_s
        finished: list[PendingCommand] = []
        for key, pending in list(self._pending.items()):
            if pending._in_progress_s is not None:
                if now - pending._in_progress_s >= self._in_progress_timeout_s:
                    pending._result = CommandResult.TIMEOUT
            else:
                policy = self._policy
                due = now - pending._last_sent_s >= policy.wait_s(pending._attempts)
                expired = now - pending._started_s >= policy.timeout_s
                if expired or (due and pending._attempts > policy.retries):
                    pending._result = CommandResult.TIMEOUT
                elif due:
                    self._send(pending.spec, confirmation=pending._attempts)
                    pending._attempts += 1
                    pending._last_sent_s = now
            if pending._result is not None:
                del self._pending[key]
                finished.append(pending)
        return finished

    def cancel(self, pending: PendingCommand) -> None:
        """Stop resending one command (CANCELLED); nothing is sent."""
        key = (pending.spec.command_id, *pending.spec.target)
        if self._pending.get(key) is pending:
            del self._pending[key]
            pending._result = CommandResult.CANCELLED

    def cancel_all(self) -> None:
        """Forget every pending command (CANCELLED); nothing is sent."""
        for pending in self._pending.values():
            pending._result = CommandResult.CANCELLED
        self._pending.clear()


def run_command(
    link: MessageLink,
    command_id: int | CommandSpec,
    params: Sequence[float] = (),
    *,
    target: tuple[int, int] = (SYSTEM_ID, AUTOPILOT_COMPONENT_ID),
    resend_s: float = DEFAULT_RESEND_S,
    retries: int = DEFAULT_RETRIES,
    in_progress_timeout_s: float = DEFAULT_IN_PROGRESS_TIMEOUT_S,
    check: bool = True,
    on_message: Callable[[Message], None] | None = None,
    policy: RetryPolicy | None = None,
) -> PendingCommand:
    """Send a command and block until its final answer (the CLI's form).

    ``on_message`` sees every other message received meanwhile. With ``check`` a refusal
    raises ProtocolError naming the command and the MAV_RESULT, and no answer raises LinkError.
    ``policy`` (e.g. :data:`OPERATOR_POLICY`) replaces ``resend_s`` / ``retries``.
    """
    sender = CommandSender(
        link, resend_s=resend_s, retries=retries, in_progress_timeout_s=in_progress_timeout_s,
        policy=policy,
    )
    pending = sender.start(command_id, params, target)
    while not pending.done:
        for msg in link.recv(0.05):
            if sender.on_message(msg) is None and on_message is not None:
                on_message(msg)
        sender.tick()
        now_s = time.monotonic()
        if link.heartbeat_due(now_s):
            link.send_heartbeat(now_s)
    if check and pending.result is CommandResult.TIMEOUT:
        raise LinkError(
            f"{pending.spec.name}: no COMMAND_ACK from {pending.spec.target} after "
            f"{pending.attempts} attempts in {time.monotonic() - pending._started_s:.1f} s"
        )
    if check and not pending.accepted:
        assert pending.result is not None  # done above
        raise ProtocolError(
            f"{pending.spec.name} refused by {pending.spec.target}: "
            f"MAV_RESULT_{pending.result.name} ({int(pending.result)})"
        )
    return pending
