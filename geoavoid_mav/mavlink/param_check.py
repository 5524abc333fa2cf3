"""Non-blocking check that one autopilot parameter is at most a bound, lowering it if allowed.

The service uses it before a flight for the autopilot's offboard-loss timeout (PX4
``COM_OF_LOSS_T``, ArduPilot ``GUID_TIMEOUT``: how long the last setpoint is flown once the
stream stops, e.g. after a SIGKILL of the service). Protocol (MAVLink parameter microservice):

1. PARAM_REQUEST_READ by name (``param_index`` -1) to the autopilot;
2. its PARAM_VALUE: at most ``ceiling`` (float32 compare) -> OK; above it and ``may_set`` ->
   PARAM_SET to ``ceiling`` with the type the PARAM_VALUE gave (REAL32 only: a timeout is a
   float on both autopilots); above it and not ``may_set`` -> REFUSED;
3. after a PARAM_SET, the PARAM_VALUE echo must carry the new value -> OK. An answer with a
   larger value may be a late reply to a resent read, so the set is resent at once; only the
   ``KEPT_LIMIT``-th such answer counts as the autopilot keeping its value (e.g. the bound is
   below its own minimum) -> REFUSED.

Requests are resent every ``resend_s`` of wall clock, ``retries`` times, then NO_ANSWER: an
autopilot that never says what the timeout is does not get a flight (unknown is not free).
It reacts to PARAM_VALUE at once (not on a tick), so in a lockstep simulation the exchange
lands on the same simulated ticks in every run.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from enum import Enum
from typing import cast

from geoavoid_mav.mavlink.link import MessageLink
from geoavoid_mav.mavlink.messages import float32, mavlink, param_id_text
from geoavoid_mav.mavlink.typed import Message, ParamValue


class CheckState(Enum):
    """Where a :class:`ParamCeilingCheck` is."""

    IDLE = "idle"  # not started
    READING = "reading"  # PARAM_REQUEST_READ sent, waiting for the value
    SETTING = "setting"  # PARAM_SET sent, waiting for its echo
    OK = "ok"  # the value in force is at most the ceiling
    REFUSED = "refused"  # above the ceiling and not settable (or the set did not take)
    NO_ANSWER = "no answer"  # no PARAM_VALUE after every retry


#: PARAM_VALUE answers that still show a value above the ceiling after a PARAM_SET before the
#: autopilot is taken to refuse the set.
KEPT_LIMIT = 3
#: The largest float32: the ceiling of a plain read, which any finite value is below.
_FLOAT32_MAX = 3.4028234663852886e38


class ParamCeilingCheck:
    """Reads ``name`` of ``target`` and makes sure it is at most ``ceiling`` (module docstring).

    ``state``, ``value`` (the value in force as last reported, NaN before), ``was_set`` (True
    once a PARAM_SET of ours was echoed) and ``reason`` (why REFUSED / NO_ANSWER, fits a
    STATUSTEXT with the service's prefix) are read by the caller.
    """

    def __init__(
        self,
        link: MessageLink,
        target: tuple[int, int],
        name: str,
        ceiling: float,
        *,
        may_set: bool,
        resend_s: float = 0.5,
        retries: int = 3,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (0 < len(name) <= 16 and math.isfinite(ceiling) and resend_s > 0 and retries >= 0):
            raise ValueError("name of 1..16 characters, finite ceiling, resend_s > 0, retries >= 0")
        self._link = link
        self._target = target
        self.name = name
        self.ceiling = float(ceiling)
        self.may_set = may_set
        self._resend_s = resend_s
        self._retries = retries
        self._clock = clock
        self.state = CheckState.IDLE
        self.value = math.nan
        self.was_set = False
        self.reason = ""
        self._attempts = 0
        self._kept = 0
        self._last_sent_s = -math.inf
        self._param_type = mavlink.MAV_PARAM_TYPE_REAL32

    @classmethod
    def read_only(
        cls,
        link: MessageLink,
        target: tuple[int, int],
        name: str,
        *,
        resend_s: float = 0.5,
        retries: int = 3,
        clock: Callable[[], float] = time.monotonic,
    ) -> ParamCeilingCheck:
        """A plain read of ``name``: OK with ``value`` once answered (no ceiling, never set)."""
        return cls(
            link, target, name, _FLOAT32_MAX, may_set=False, resend_s=resend_s,
            retries=retries, clock=clock,
        )  # fmt: skip

    @property
    def done(self) -> bool:
        return self.state in (CheckState.OK, CheckState.REFUSED, CheckState.NO_ANSWER)

    def start(self, now_s: float | None = None) -> None:
        """Send the PARAM_REQUEST_READ (a restart forgets an earlier outcome)."""
        self.state = CheckState.READING
        self.value = math.nan
        self.was_set = False
        self.reason = ""
        self._attempts = 0
        self._kept = 0
        self._send(self._clock() if now_s is None else now_s)

    def _send(self, now_s: float) -> None:
        system, component = self._target
        name = self.name.encode("ascii")
        if self.state is CheckState.READING:
            msg = mavlink.MAVLink_param_request_read_message(system, component, name, -1)
        else:
            msg = mavlink.MAVLink_param_set_message(
                system, component, name, self.ceiling, self._param_type
            )
        self._link.send(msg)
        self._attempts += 1
        self._last_sent_s = now_s

    def on_message(self, msg: Message) -> bool:
        """Feed a received message; True when it was the PARAM_VALUE this check waits for."""
        if self.state not in (CheckState.READING, CheckState.SETTING):
            return False
        if msg.get_type() != "PARAM_VALUE" or msg.get_srcSystem() != self._target[0]:
            return False
        if self._target[1] not in (0, msg.get_srcComponent()):
            return False
        msg = cast(ParamValue, msg)  # its type name was checked above
        if param_id_text(msg.param_id) != self.name:
            return False
        value = float(msg.param_value)
        self.value = value
        if not math.isfinite(value):
            return self._refuse(f"{self.name} is {value}")
        ceiling = float32(self.ceiling)
        if self.state is CheckState.SETTING:
            if value <= ceiling:
                self.was_set = True
                self.state = CheckState.OK
                return True
            self._kept += 1
            if self._kept >= KEPT_LIMIT:
                return self._refuse(f"{self.name} kept {value:g} s (set {self.ceiling:g})")
            self._send(self._clock())
            return True
        if value <= ceiling:
            self.state = CheckState.OK
            return True
        if not self.may_set:
            return self._refuse(f"{self.name} {value:g} s > {self.ceiling:g} s")
        param_type = int(msg.param_type)
        if param_type != mavlink.MAV_PARAM_TYPE_REAL32:
            return self._refuse(f"{self.name}: param_type {param_type}, not REAL32")
        self._param_type = param_type
        self.state = CheckState.SETTING
        self._attempts = 0
        self._send(self._clock())
        return True

    def _refuse(self, reason: str) -> bool:
        self.state = CheckState.REFUSED
        self.reason = reason
        return True

    def tick(self, now_s: float | None = None) -> None:
        """Resend what is due; NO_ANSWER once the retries ran out."""
        if self.state not in (CheckState.READING, CheckState.SETTING):
            return
        now = self._clock() if now_s is None else now_s
        if now - self._last_sent_s < self._resend_s:
            return
        if self._attempts > self._retries:
            verb = "PARAM_SET" if self.state is CheckState.SETTING else "read"
            self.state = CheckState.NO_ANSWER
            self.reason = f"{self.name}: no answer to {verb}"
            return
        self._send(now)
