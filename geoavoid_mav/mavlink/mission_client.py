"""The client side of the MAVLink mission protocol (mavlink.io "Mission Protocol").

Download::

    -> MISSION_REQUEST_LIST        <- MISSION_COUNT(n)
    -> MISSION_REQUEST_INT(0)      <- MISSION_ITEM_INT(0)   ... up to n - 1
    -> MISSION_ACK(ACCEPTED)

Upload::

    -> MISSION_COUNT(n)
    <- MISSION_REQUEST_INT(i) / MISSION_REQUEST(i)   -> MISSION_ITEM_INT(i)   (any order, repeats)
    <- MISSION_ACK(result)

Both are non-blocking state machines (``start``, ``on_message``, ``tick``) so the service loop
can keep its setpoint stream going, with blocking wrappers :func:`download_mission` and
:func:`upload_mission` for the CLI and tests. Timeouts are on the wall clock (the retry exists
because of the wire): a download re-sends its last request after ``timeout_s``, up to
``retries`` times; an upload re-sends MISSION_COUNT until the first request arrives, then waits
for the vehicle, which owns the re-requests, for ``timeout_s * (retries + 1)``; once every item
is out and no MISSION_ACK comes, it re-sends the last item (the vehicle repeats its ACK for a
repeated last item), ``retries`` times. A failure is a
ProtocolError naming the seq and the MAV_MISSION_RESULT; a failed upload sends
MISSION_ACK(OPERATION_CANCELLED) so the vehicle drops its half-received list at once.
Answers to a legacy MISSION_REQUEST are MISSION_ITEM_INT too, as the MAVLink maintainers
settled when they deprecated the float messages (mavlink/mavlink#1389): float latitudes lose
decimetres.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from enum import Enum
from typing import TYPE_CHECKING, cast

from geoavoid_mav.errors import ConfigError, LinkError, ProtocolError
from geoavoid_mav.mavlink.messages import AUTOPILOT_COMPONENT_ID, SYSTEM_ID, mavlink
from geoavoid_mav.mavlink.mission_items import MISSION_TYPE_MISSION, MissionItem
from geoavoid_mav.mavlink.typed import (
    Message,
    MissionAck,
    MissionCount,
    MissionItemMessage,
    MissionRequest,
)

if TYPE_CHECKING:
    from geoavoid_mav.mavlink.link import MessageLink

Progress = Callable[[int, int], None]

DEFAULT_TIMEOUT_S = 1.0
DEFAULT_RETRIES = 5
MISSION_ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
MISSION_OPERATION_CANCELLED = mavlink.MAV_MISSION_OPERATION_CANCELLED


def mission_result_name(result: int) -> str:
    """``MAV_MISSION_DENIED`` for 14, ``MAV_MISSION_RESULT(<n>)`` when unknown."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(int(result))
    return entry.name if entry is not None else f"MAV_MISSION_RESULT({int(result)})"


class TransferState(Enum):
    """Where a mission transfer is."""

    IDLE = "idle"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"


class _Transfer:
    """What download and upload share: ids, matching, state, clock."""

    what = "mission transfer"

    def __init__(
        self,
        link: MessageLink,
        *,
        target: tuple[int, int],
        mission_type: int,
        timeout_s: float,
        retries: int,
        progress: Progress | None,
        clock: Callable[[], float],
    ) -> None:
        if not timeout_s > 0.0 or retries < 0:
            raise ValueError("timeout_s must be > 0 and retries >= 0")
        self._link = link
        self.target = target
        self.mission_type = mission_type
        self._timeout_s = timeout_s
        self._retries = retries
        self._progress = progress
        self._clock = clock
        self.state = TransferState.IDLE
        self.error: ProtocolError | None = None
        self._last_activity_s = 0.0
        self._attempts = 0

    @property
    def done(self) -> bool:
        """Finished, successfully or not."""
        return self.state in (TransferState.DONE, TransferState.FAILED)

    @property
    def failed(self) -> bool:
        return self.state is TransferState.FAILED

    def _now(self, now_s: float | None) -> float:
        return self._clock() if now_s is None else now_s

    def _ours(self, msg: Message) -> bool:
        """From the target and addressed to us (or to anyone), of our mission type."""
        if msg.get_srcSystem() != self.target[0]:
            return False
        if self.target[1] not in (0, msg.get_srcComponent()):
            return False
        if int(getattr(msg, "target_system", 0)) not in (0, self._link.source_system):
            return False
        if int(getattr(msg, "target_component", 0)) not in (0, self._link.source_component):
            return False
        return int(getattr(msg, "mission_type", MISSION_TYPE_MISSION)) == self.mission_type

    def _fail(self, message: str) -> None:
        self.state = TransferState.FAILED
        self.error = ProtocolError(f"{self.what}: {message}")

    def _send_ack(self, result: int) -> None:
        self._link.send(
            self._link.mav.mission_ack_encode(
                self.target[0], self.target[1], result, self.mission_type
            )
        )


class MissionDownload(_Transfer):
    """Read the vehicle's mission: ``start()``, feed ``on_message``, call ``tick``."""

    what = "mission download"

    def __init__(
        self,
        link: MessageLink,
        *,
        target: tuple[int, int] = (SYSTEM_ID, AUTOPILOT_COMPONENT_ID),
        mission_type: int = MISSION_TYPE_MISSION,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        retries: int = DEFAULT_RETRIES,
        progress: Progress | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(
            link, target=target, mission_type=mission_type, timeout_s=timeout_s,
            retries=retries, progress=progress, clock=clock,
        )
        self._count: int | None = None
        self._items: list[MissionItem] = []

    @property
    def count(self) -> int | None:
        """MISSION_COUNT once it has arrived."""
        return self._count

    @property
    def items(self) -> list[MissionItem]:
        """The items received so far (all of them once ``state`` is DONE)."""
        return list(self._items)

    def start(self, now_s: float | None = None) -> None:
        self.state = TransferState.RUNNING
        self._count = None
        self._items = []
        self._attempts = 1
        self._last_activity_s = self._now(now_s)
        self._request()

    def _request(self) -> None:
        link = self._link
        if self._count is None:
            link.send(
                link.mav.mission_request_list_encode(
                    self.target[0], self.target[1], self.mission_type
                )
            )
        else:
            link.send(
                link.mav.mission_request_int_encode(
                    self.target[0], self.target[1], len(self._items), self.mission_type
                )
            )

    def _next(self, now_s: float) -> None:
        self._attempts = 1
        self._last_activity_s = now_s
        assert self._count is not None
        if self._progress is not None:
            self._progress(len(self._items), self._count)
        if len(self._items) == self._count:
            self._send_ack(MISSION_ACCEPTED)
            self.state = TransferState.DONE
        else:
            self._request()

    def on_message(self, msg: Message, now_s: float | None = None) -> bool:
        """Take a message; True if it belonged to this download."""
        if self.state is not TransferState.RUNNING:
            return False
        kind = msg.get_type()
        if kind not in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"):
            return False
        if not self._ours(msg):
            return False
        now = self._now(now_s)
        if kind == "MISSION_ACK":
            msg = cast(MissionAck, msg)  # its type name was checked just above
            if int(msg.type) != MISSION_ACCEPTED:
                where = "before MISSION_COUNT" if self._count is None else (
                    f"at seq {len(self._items)} of {self._count}"
                )
                self._fail(f"refused {where}: {mission_result_name(msg.type)}")
            return True
        if kind == "MISSION_COUNT":
            if self._count is None:
                self._count = int(cast(MissionCount, msg).count)  # type name checked above
                self._next(now)
            return True
        if self._count is None:
            return True
        seq = int(cast(MissionItemMessage, msg).seq)  # the two item types are what is left
        if seq == len(self._items) and seq < self._count:
            try:
                item = MissionItem.from_message(msg)
            except ValueError as error:  # pragma: no cover - kind checked above
                self._fail(f"item seq {seq}: {error}")
                return True
            self._items.append(item)
            self._next(now)
        return True

    def tick(self, now_s: float | None = None) -> None:
        """Re-send the last request when it timed out; fail when retries run out."""
        if self.state is not TransferState.RUNNING:
            return
        now = self._now(now_s)
        if now - self._last_activity_s < self._timeout_s:
            return
        if self._attempts > self._retries:
            if self._count is None:
                self._fail(f"no MISSION_COUNT from {self.target} after {self._attempts} requests")
            else:
                self._fail(
                    f"no item seq {len(self._items)} of {self._count} from {self.target} "
                    f"after {self._attempts} requests"
                )
            return
        self._attempts += 1
        self._last_activity_s = now
        self._request()


class MissionUpload(_Transfer):
    """Write a mission to the vehicle: ``start()``, feed ``on_message``, call ``tick``."""

    what = "mission upload"

    def __init__(
        self,
        link: MessageLink,
        items: Sequence[MissionItem],
        *,
        target: tuple[int, int] = (SYSTEM_ID, AUTOPILOT_COMPONENT_ID),
        mission_type: int = MISSION_TYPE_MISSION,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        retries: int = DEFAULT_RETRIES,
        progress: Progress | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(
            link, target=target, mission_type=mission_type, timeout_s=timeout_s,
            retries=retries, progress=progress, clock=clock,
        )
        for index, item in enumerate(items):
            if item.seq != index:
                raise ConfigError(f"items[{index}].seq: {item.seq}, expected {index}")
            if item.mission_type != mission_type:
                raise ConfigError(
                    f"items[{index}].mission_type: {item.mission_type}, expected {mission_type}"
                )
        self._items = tuple(items)
        self._sent: set[int] = set()
        self._last_seq: int | None = None
        self._requested = False
        self._last_item_resends = 0

    @property
    def items_sent(self) -> int:
        """Distinct items sent so far."""
        return len(self._sent)

    def start(self, now_s: float | None = None) -> None:
        self.state = TransferState.RUNNING
        self._sent = set()
        self._last_seq = None
        self._requested = False
        self._last_item_resends = 0
        self._attempts = 1
        self._last_activity_s = self._now(now_s)
        self._send_count()

    def _send_count(self) -> None:
        self._link.send(
            self._link.mav.mission_count_encode(
                self.target[0], self.target[1], len(self._items), self.mission_type
            )
        )

    def _where(self) -> str:
        if self._last_seq is None:
            return "before the first item"
        return f"after seq {self._last_seq} of {len(self._items)}"

    def on_message(self, msg: Message, now_s: float | None = None) -> bool:
        """Take a message; True if it belonged to this upload."""
        if self.state is not TransferState.RUNNING:
            return False
        kind = msg.get_type()
        if kind not in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
            return False
        if not self._ours(msg):
            return False
        now = self._now(now_s)
        self._last_activity_s = now
        if kind == "MISSION_ACK":
            result = int(cast(MissionAck, msg).type)  # its type name was checked just above
            if result != MISSION_ACCEPTED and self._last_item_resends:
                self._fail(
                    f"no MISSION_ACK for the last item; the repeated item got "
                    f"{mission_result_name(result)}: the vehicle may hold the new mission or "
                    "the old one, download it to check"
                )
            elif result != MISSION_ACCEPTED:
                self._fail(f"refused {self._where()}: {mission_result_name(result)}")
            elif len(self._sent) < len(self._items):
                self._fail(
                    f"accepted {self._where()} with only {len(self._sent)} of "
                    f"{len(self._items)} items sent"
                )
            else:
                self.state = TransferState.DONE
            return True
        seq = int(cast(MissionRequest, msg).seq)  # MISSION_REQUEST(_INT): what is left
        if not 0 <= seq < len(self._items):
            self._fail(f"vehicle asked for seq {seq}, the mission has {len(self._items)} items")
            self._send_ack(MISSION_OPERATION_CANCELLED)
            return True
        self._requested = True
        self._link.send(self._items[seq].to_message(self._link.mav, self.target))
        self._last_seq = seq
        if seq not in self._sent:
            self._sent.add(seq)
            if self._progress is not None:
                self._progress(len(self._sent), len(self._items))
        return True

    def tick(self, now_s: float | None = None) -> None:
        """Re-send MISSION_COUNT until the first request, the last item while its ACK is
        missing; fail when the vehicle stalls or retries run out."""
        if self.state is not TransferState.RUNNING:
            return
        now = self._now(now_s)
        idle_s = now - self._last_activity_s
        if not self._requested:
            if idle_s < self._timeout_s:
                return
            if self._attempts > self._retries:
                self._fail(f"no MISSION_REQUEST from {self.target} after {self._attempts} counts")
                self._send_ack(MISSION_OPERATION_CANCELLED)
                return
            self._attempts += 1
            self._last_activity_s = now
            self._send_count()
            return
        if len(self._sent) == len(self._items):
            # Every item went out and no ACK came: it, or our last item, was lost. Send the
            # last item again; the vehicle answers a repeated last item with its ACK again.
            if idle_s < self._timeout_s:
                return
            if self._last_item_resends >= self._retries:
                self._fail(
                    f"no MISSION_ACK from {self.target} after the last item (sent "
                    f"{self._last_item_resends + 1} times)"
                )
                return
            self._last_item_resends += 1
            self._last_activity_s = now
            self._link.send(self._items[-1].to_message(self._link.mav, self.target))
            return
        if idle_s >= self._timeout_s * (self._retries + 1):
            self._fail(f"stalled {self._where()}: nothing from {self.target} for {idle_s:.1f} s")
            self._send_ack(MISSION_OPERATION_CANCELLED)

    def cancel(self) -> None:
        """Give up now: tell the vehicle (MISSION_ACK OPERATION_CANCELLED) and fail."""
        if self.state is TransferState.RUNNING:
            self._fail(f"cancelled {self._where()}")
            self._send_ack(MISSION_OPERATION_CANCELLED)


def _run(
    link: MessageLink,
    transfer: MissionDownload | MissionUpload,
    on_message: Callable[[Message], None] | None,
) -> None:
    transfer.start()
    while not transfer.done:
        for msg in link.recv(0.05):
            if not transfer.on_message(msg) and on_message is not None:
                on_message(msg)
        transfer.tick()
        now_s = time.monotonic()
        if link.heartbeat_due(now_s):
            link.send_heartbeat(now_s)
    if transfer.error is not None:
        raise transfer.error


def download_mission(
    link: MessageLink,
    *,
    target: tuple[int, int] = (SYSTEM_ID, AUTOPILOT_COMPONENT_ID),
    mission_type: int = MISSION_TYPE_MISSION,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
    progress: Progress | None = None,
    on_message: Callable[[Message], None] | None = None,
) -> list[MissionItem]:
    """Blocking download; ProtocolError naming the seq / result on failure."""
    transfer = MissionDownload(
        link, target=target, mission_type=mission_type, timeout_s=timeout_s,
        retries=retries, progress=progress,
    )
    _run(link, transfer, on_message)
    return transfer.items


def upload_mission(
    link: MessageLink,
    items: Sequence[MissionItem],
    *,
    target: tuple[int, int] = (SYSTEM_ID, AUTOPILOT_COMPONENT_ID),
    mission_type: int = MISSION_TYPE_MISSION,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
    progress: Progress | None = None,
    on_message: Callable[[Message], None] | None = None,
) -> None:
    """Blocking upload; ProtocolError naming the seq / result on failure."""
    transfer = MissionUpload(
        link, items, target=target, mission_type=mission_type, timeout_s=timeout_s,
        retries=retries, progress=progress,
    )
    _run(link, transfer, on_message)


def clear_mission(
    link: MessageLink,
    *,
    target: tuple[int, int] = (SYSTEM_ID, AUTOPILOT_COMPONENT_ID),
    mission_type: int = MISSION_TYPE_MISSION,
    timeout_s: float = DEFAULT_TIMEOUT_S,
    retries: int = DEFAULT_RETRIES,
) -> None:
    """MISSION_CLEAR_ALL -> MISSION_ACK; ProtocolError if refused, LinkError if unanswered."""
    for _ in range(retries + 1):
        link.send(link.mav.mission_clear_all_encode(target[0], target[1], mission_type))
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0.0:
            for msg in link.recv(min(remaining, 0.05)):
                if (
                    msg.get_type() == "MISSION_ACK"
                    and msg.get_srcSystem() == target[0]
                    and int(getattr(msg, "mission_type", 0)) == mission_type
                ):
                    ack = cast(MissionAck, msg)  # its type name was checked just above
                    if int(ack.type) != MISSION_ACCEPTED:
                        raise ProtocolError(
                            f"mission clear refused: {mission_result_name(ack.type)}"
                        )
                    return
    raise LinkError(f"mission clear: no MISSION_ACK from {target} after {retries + 1} tries")
