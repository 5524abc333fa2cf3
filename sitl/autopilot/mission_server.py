"""The SITL autopilot's mission protocol server (mavlink.io "Mission (Plan) Protocol").

A pure state machine behind :class:`sitl.autopilot.handlers.MessageHandler` and
:class:`sitl.autopilot.handlers.MissionStore`, driven by received messages and the simulation
clock ``now_s`` (timeouts and the 1 Hz MISSION_CURRENT run on it; never on wall time).

Items are the shared :class:`geoavoid_mav.mavlink.mission_items.MissionItem` records (one
decoding of MISSION_ITEM_INT and the legacy MISSION_ITEM for the SITL and the client).

Upload (ground -> vehicle): MISSION_COUNT -> MISSION_REQUEST_INT(seq) addressed to the uploader's
system and component -> MISSION_ITEM_INT (or the legacy MISSION_ITEM) -> ... -> MISSION_ACK
ACCEPTED with the mission_type. The stored mission is replaced only when the last item has
arrived (the upload is atomic, as PX4 does and the specification asks; ArduPilot is not). A
request unanswered for ``item_timeout_s`` is sent again, at most ``max_retries`` times; then the
upload is abandoned with MISSION_ACK OPERATION_CANCELLED and the old mission is kept. An item
out of sequence is dropped: an older one silently (a duplicate answer to a retried request), a
newer one by re-requesting the expected seq at once. A second uploader while an upload runs
gets MISSION_ACK DENIED and the first upload goes on untouched; the same uploader sending
MISSION_COUNT again restarts its upload. An error MISSION_ACK from the uploader cancels. An
item with a frame or command MAVLink does not define ends the upload with UNSUPPORTED_FRAME /
UNSUPPORTED (old mission kept). MISSION_COUNT 0 clears, as the specification says.

Download (vehicle -> ground): MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT(seq) ->
MISSION_ITEM_INT (MISSION_REQUEST -> MISSION_ITEM, converted) -> ... -> MISSION_ACK from the
ground. Each downloader reads the snapshot taken at its MISSION_REQUEST_LIST, so an upload that
completes meanwhile does not mix two missions. A seq beyond the list gets MISSION_ACK
INVALID_SEQUENCE. ``current`` is 1 on the current item only (as the field is defined for
downloads); every other field is returned exactly as uploaded.

Mission types: only MAV_MISSION_TYPE_MISSION is stored. Fence and rally plans are honest empty
lists: their download reports MISSION_COUNT 0, their upload is refused with MISSION_ACK
UNSUPPORTED, clearing them is ACCEPTED (there is nothing to clear). MAV_MISSION_TYPE_ALL clears
the mission.

Personalities (``home_item``): ArduPilot (True) keeps seq 0 as the home position, as ArduPilot
does: whatever was uploaded as seq 0 is stored but reads back as the current home
(MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, altitude AMSL) once :meth:`MissionServer.set_home`
was called, and an empty mission downloads as the home item alone. PX4 (False) has no home item:
seq 0 is the first mission item.

MISSION_WRITE_PARTIAL_LIST and MISSION_REQUEST_PARTIAL_LIST (not part of the standard protocol)
are answered with MISSION_ACK UNSUPPORTED and change nothing.

MISSION_CURRENT is broadcast every ``current_interval_s`` and at once when the current item
changes (MISSION_SET_CURRENT, :meth:`MissionServer.set_current`, a new mission);
MISSION_ITEM_REACHED is broadcast when the core calls :meth:`MissionServer.item_reached`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import Enum

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from geoavoid_mav.logsetup import get_logger
from geoavoid_mav.mavlink.messages import statustext
from geoavoid_mav.mavlink.mission_items import (
    _FRAME_OF_INT,
    MissionItem,
    _has_location,
    legacy_xy_int,
    legacy_xy_scale,
)
from sitl.autopilot.handlers import SendFn

_log = get_logger("sitl")

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
_UINT16_MAX = 0xFFFF

_VALID_FRAMES: frozenset[int] = frozenset(
    value
    for value, entry in mavlink.enums["MAV_FRAME"].items()
    if not entry.name.endswith("_ENUM_END") and "_RESERVED_" not in entry.name
)
_VALID_COMMANDS: frozenset[int] = frozenset(
    value
    for value, entry in mavlink.enums["MAV_CMD"].items()
    if not entry.name.endswith("_ENUM_END")
)

#: PX4's MavlinkMissionManager::parse_mavlink_mission_item (v1.15): a global frame takes only
#: these commands (navigation, ROI, fence and rally items), MAV_FRAME_MISSION the DO_ /
#: CONDITION_ commands below; anything else is MAV_MISSION_UNSUPPORTED, and any other frame
#: (terrain, local) MAV_MISSION_UNSUPPORTED_FRAME.
_PX4_GLOBAL_FRAMES = frozenset({
    mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
})
_PX4_GLOBAL_COMMANDS = frozenset({
    mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM,
    mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_TAKEOFF,
    mavlink.MAV_CMD_NAV_LOITER_TO_ALT, mavlink.MAV_CMD_NAV_ROI, mavlink.MAV_CMD_DO_SET_ROI,
    mavlink.MAV_CMD_DO_SET_ROI_LOCATION, mavlink.MAV_CMD_NAV_VTOL_TAKEOFF,
    mavlink.MAV_CMD_NAV_VTOL_LAND, mavlink.MAV_CMD_CONDITION_GATE,
    mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, mavlink.MAV_CMD_NAV_RALLY_POINT,
})
_PX4_MISSION_FRAME_COMMANDS = frozenset({
    mavlink.MAV_CMD_DO_JUMP, mavlink.MAV_CMD_NAV_ROI, mavlink.MAV_CMD_DO_SET_ROI,
    mavlink.MAV_CMD_DO_WINCH, mavlink.MAV_CMD_DO_GRIPPER, mavlink.MAV_CMD_DO_CHANGE_SPEED,
    mavlink.MAV_CMD_DO_SET_HOME, mavlink.MAV_CMD_DO_LAND_START,
    mavlink.MAV_CMD_DO_TRIGGER_CONTROL, mavlink.MAV_CMD_DO_DIGICAM_CONTROL,
    mavlink.MAV_CMD_DO_MOUNT_CONFIGURE, mavlink.MAV_CMD_DO_MOUNT_CONTROL,
    mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, mavlink.MAV_CMD_SET_CAMERA_FOCUS,
    mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, mavlink.MAV_CMD_IMAGE_START_CAPTURE,
    mavlink.MAV_CMD_IMAGE_STOP_CAPTURE, mavlink.MAV_CMD_VIDEO_START_CAPTURE,
    mavlink.MAV_CMD_VIDEO_STOP_CAPTURE, mavlink.MAV_CMD_DO_CONTROL_VIDEO,
    mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST, mavlink.MAV_CMD_OBLIQUE_SURVEY,
    mavlink.MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL, mavlink.MAV_CMD_SET_CAMERA_MODE,
    mavlink.MAV_CMD_DO_VTOL_TRANSITION, mavlink.MAV_CMD_NAV_DELAY,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET,
    mavlink.MAV_CMD_DO_SET_ROI_NONE, mavlink.MAV_CMD_CONDITION_DELAY,
    mavlink.MAV_CMD_CONDITION_DISTANCE, mavlink.MAV_CMD_DO_SET_ACTUATOR,
})


def px4_item_result(frame: int, command: int) -> int:
    """What PX4 answers an uploaded item of ``frame`` and ``command`` (MAV_MISSION_RESULT)."""
    if frame in _PX4_GLOBAL_FRAMES:
        ok = command in _PX4_GLOBAL_COMMANDS
    elif frame == mavlink.MAV_FRAME_MISSION:
        ok = command in _PX4_MISSION_FRAME_COMMANDS
    else:
        return mavlink.MAV_MISSION_UNSUPPORTED_FRAME
    return mavlink.MAV_MISSION_ACCEPTED if ok else mavlink.MAV_MISSION_UNSUPPORTED


MissionChangedFn = Callable[[tuple[mavlink.MAVLink_mission_item_int_message, ...]], None]
"""Called with the new :attr:`MissionServer.items` after an upload completed or a clear."""

Peer = tuple[int, int]
"""(system id, component id) of a ground tool."""


class UploadEnd(Enum):
    """How the last upload ended (``MissionServer.last_upload_end``)."""

    ACCEPTED = "accepted"
    TIMED_OUT = "timed_out"
    CANCELLED_BY_PEER = "cancelled_by_peer"
    REFUSED_ITEM = "refused_item"
    RESTARTED = "restarted"
    CLEARED = "cleared"


@dataclass(frozen=True)
class _Upload:
    """An upload in progress: who uploads (``peer``, answered through ``reply``), how many
    items it announced, the items received so far (seq 0..n-1), when the pending
    MISSION_REQUEST_INT was sent (simulated seconds) and how often it was re-sent."""

    peer: Peer
    reply: SendFn
    count: int
    received: tuple[MissionItem, ...] = ()
    last_request_s: float = 0.0
    retries: int = 0

    @property
    def expected_seq(self) -> int:
        return len(self.received)


class MissionServer:
    """Mission protocol server; implements ``MessageHandler`` and ``MissionStore``.

    ``home_item``: ArduPilot True (seq 0 is home), PX4 False. ``px4_items``: refuse what PX4
    refuses (:func:`px4_item_result`). ``max_items``: larger uploads get
    MISSION_ACK NO_SPACE. ``item_timeout_s``: simulated seconds before a MISSION_REQUEST_INT is
    sent again (the specification's default timeout, 1.5 s), ``max_retries`` times at most
    (specification: 5). ``current_interval_s``: MISSION_CURRENT period (1 Hz).
    ``on_mission_changed``: called with the new :attr:`items` after a completed upload or clear.
    """

    def __init__(
        self,
        *,
        home_item: bool,
        px4_items: bool = False,
        max_items: int = 2000,
        item_timeout_s: float = 1.5,
        max_retries: int = 5,
        current_interval_s: float = 1.0,
        on_mission_changed: MissionChangedFn | None = None,
    ) -> None:
        if not 1 <= max_items <= _UINT16_MAX - 1:
            raise ValueError(f"max_items: expected 1..65534, got {max_items!r}")
        if not (item_timeout_s > 0.0 and math.isfinite(item_timeout_s)):
            raise ValueError(f"item_timeout_s: expected a positive number, got {item_timeout_s!r}")
        if max_retries < 0:
            raise ValueError(f"max_retries: expected >= 0, got {max_retries!r}")
        if not (current_interval_s > 0.0 and math.isfinite(current_interval_s)):
            raise ValueError(
                f"current_interval_s: expected a positive number, got {current_interval_s!r}"
            )
        self.home_item = home_item
        self.max_items = int(max_items)
        self.px4_items = px4_items
        self.item_timeout_s = float(item_timeout_s)
        self.max_retries = int(max_retries)
        self.current_interval_s = float(current_interval_s)
        self.on_mission_changed = on_mission_changed
        self.last_upload_end: UploadEnd | None = None
        self._stored: tuple[MissionItem, ...] = ()
        self._home: MissionItem | None = None
        self._records: tuple[MissionItem, ...] = ()
        self._items: tuple[mavlink.MAVLink_mission_item_int_message, ...] = ()
        self._current_seq = 0
        self._active = False
        self._complete = False
        self._upload: _Upload | None = None
        self._last_accepted: tuple[Peer, int] | None = None
        self._snapshots: dict[Peer, tuple[MissionItem, ...]] = {}
        self._broadcast: list[mavlink.MAVLink_message] = []
        self._next_current_s: float | None = None
        self._handlers: dict[int, Callable[[mavlink.MAVLink_message, SendFn, float], None]] = {
            mavlink.MAVLINK_MSG_ID_MISSION_COUNT: self._on_count,
            mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT: self._on_item,
            mavlink.MAVLINK_MSG_ID_MISSION_ITEM: self._on_item,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_request_list,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT: self._on_request,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST: self._on_request,
            mavlink.MAVLINK_MSG_ID_MISSION_ACK: self._on_ack,
            mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: self._on_clear_all,
            mavlink.MAVLINK_MSG_ID_MISSION_SET_CURRENT: self._on_set_current,
            mavlink.MAVLINK_MSG_ID_MISSION_WRITE_PARTIAL_LIST: self._on_partial,
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_PARTIAL_LIST: self._on_partial,
        }

    # --- MissionStore ------------------------------------------------------------------------

    @property
    def items(self) -> tuple[mavlink.MAVLink_mission_item_int_message, ...]:
        """The mission as MISSION_ITEM_INT messages in seq order (ArduPilot: [0] is home).

        The tuple is shared until the mission changes: read it, do not modify the messages.
        """
        return self._items

    @property
    def records(self) -> tuple[MissionItem, ...]:
        """The same mission as frozen :class:`MissionItem` records."""
        return self._records

    @property
    def current_seq(self) -> int:
        """The seq MISSION_CURRENT reports."""
        return self._current_seq

    @property
    def upload_in_progress(self) -> bool:
        return self._upload is not None

    def item_reached(self, seq: int) -> None:
        """The vehicle reached item ``seq``: broadcast MISSION_ITEM_REACHED on the next tick and
        make the following item current (the mission is complete after the last one)."""
        if not 0 <= seq < len(self._records):
            raise ValueError(f"item_reached: seq {seq} not in 0..{len(self._records) - 1}")
        self._broadcast.append(mavlink.MAVLink_mission_item_reached_message(seq))
        if seq + 1 < len(self._records):
            self.set_current(seq + 1)
        else:
            self._complete = True
            self._queue_current()

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item (MISSION_SET_CURRENT, MAV_CMD_DO_SET_MISSION_CURRENT).

        False, and nothing changes, when ``seq`` is not a flyable item (ArduPilot: not the home
        item 0). MISSION_CURRENT is broadcast on the next tick either way on success.
        """
        first = 1 if self.home_item else 0
        if not first <= seq < len(self._records):
            return False
        self._current_seq = seq
        self._complete = False
        self._queue_current()
        return True

    def set_active(self, active: bool) -> None:
        """The core says whether the vehicle is executing the mission (MISSION_CURRENT state)."""
        self._active = active

    def set_home(self, lat_e7: int, lon_e7: int, alt_amsl_m: float) -> None:
        """The home position (ArduPilot personality reports it as item 0).

        Call it once home is known (the world's home, degrees * 1e7 and metres AMSL); with
        ``home_item`` the stored items change, so ``on_mission_changed`` is called.
        """
        self._home = MissionItem(
            seq=0,
            frame=mavlink.MAV_FRAME_GLOBAL,
            command=mavlink.MAV_CMD_NAV_WAYPOINT,
            current=0,
            autocontinue=1,
            param1=0.0,
            param2=0.0,
            param3=0.0,
            param4=0.0,
            x=int(lat_e7),
            y=int(lon_e7),
            z=float(alt_amsl_m),
        )
        before = self._records
        self._rebuild()
        if self._records != before and self.on_mission_changed is not None:
            self.on_mission_changed(self._items)

    # --- MessageHandler ----------------------------------------------------------------------

    def handle(self, msg: mavlink.MAVLink_message, reply: SendFn, now_s: float) -> bool:
        handler = self._handlers.get(msg.get_msgId())
        if handler is None:
            return False
        handler(msg, reply, now_s)
        return True

    def tick(self, now_s: float, send: SendFn) -> None:
        upload = self._upload
        if upload is not None and now_s - upload.last_request_s >= self.item_timeout_s:
            if upload.retries < self.max_retries:
                self._request(replace(upload, retries=upload.retries + 1), now_s)
            else:
                self._end_upload(UploadEnd.TIMED_OUT)
                upload.reply(self._ack(upload.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED))
        if self._next_current_s is None or now_s >= self._next_current_s:
            current_id = mavlink.MAVLINK_MSG_ID_MISSION_CURRENT
            self._broadcast = [m for m in self._broadcast if m.get_msgId() != current_id]
            self._broadcast.append(self._current_message())
            self._next_current_s = now_s + self.current_interval_s
        for message in self._broadcast:
            send(message)
        self._broadcast.clear()

    # --- message handlers --------------------------------------------------------------------

    def _on_count(self, msg: mavlink.MAVLink_message, reply: SendFn, now_s: float) -> None:
        peer = _peer(msg)
        mission_type = int(msg.mission_type)
        if mission_type != MISSION:
            reply(self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mission_type))
            return
        if self._upload is not None and self._upload.peer != peer:
            reply(self._ack(peer, mavlink.MAV_MISSION_DENIED))
            return
        count = int(msg.count)
        if count > self.max_items:
            if self._upload is not None:
                self._end_upload(UploadEnd.RESTARTED)
            reply(self._ack(peer, mavlink.MAV_MISSION_NO_SPACE))
            return
        if self._upload is not None:
            self._end_upload(UploadEnd.RESTARTED)
        if count == 0:
            self._commit(())
            self.last_upload_end = UploadEnd.ACCEPTED
            self._last_accepted = None
            reply(self._ack(peer, mavlink.MAV_MISSION_ACCEPTED))
            return
        self._request(_Upload(peer=peer, reply=reply, count=count), now_s)

    def _on_item(self, msg: mavlink.MAVLink_message, reply: SendFn, now_s: float) -> None:
        peer = _peer(msg)
        upload = self._upload
        if int(getattr(msg, "mission_type", MISSION)) != MISSION:
            return  # no fence/rally upload is ever started, so this answers nothing
        if upload is None or upload.peer != peer:
            seq = int(msg.seq)
            if upload is None and self._last_accepted == (peer, seq):
                # The uploader resent its last item: our ACCEPTED was lost; say it again.
                reply(self._ack(peer, mavlink.MAV_MISSION_ACCEPTED))
            elif upload is not None:
                reply(self._ack(peer, mavlink.MAV_MISSION_DENIED))
            else:
                reply(self._ack(peer, mavlink.MAV_MISSION_ERROR))
            return
        seq = int(msg.seq)
        if seq < upload.expected_seq:
            return  # a duplicate answer to a retried request
        if seq > upload.expected_seq:
            self._request(upload, now_s)
            return
        try:
            item = MissionItem.from_message(msg)
        except ValueError:
            self._refuse_item(upload, _invalid_xy_result(msg))
            return
        if item.frame not in _VALID_FRAMES:
            self._refuse_item(upload, mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
            return
        if item.command not in _VALID_COMMANDS:
            self._refuse_item(upload, mavlink.MAV_MISSION_UNSUPPORTED)
            return
        if self.px4_items:
            result = px4_item_result(item.frame, item.command)
            if result != mavlink.MAV_MISSION_ACCEPTED:
                self._refuse_item(upload, result)
                return
        upload = replace(upload, received=(*upload.received, item), retries=0)
        if upload.expected_seq < upload.count:
            self._request(upload, now_s)
            return
        items = upload.received
        self._end_upload(UploadEnd.ACCEPTED)
        self._commit(items)
        self._last_accepted = (peer, len(items) - 1)
        _log.info("mission of %d items accepted from %d/%d", len(items), peer[0], peer[1])
        reply(self._ack(peer, mavlink.MAV_MISSION_ACCEPTED))

    def _on_request_list(self, msg: mavlink.MAVLink_message, reply: SendFn, now_s: float) -> None:  # noqa: ARG002
        peer = _peer(msg)
        mission_type = int(msg.mission_type)
        if mission_type == MISSION:
            self._snapshots[peer] = self._records
            count = len(self._records)
        elif mission_type in (mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
            count = 0
        else:
            reply(self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mission_type))
            return
        reply(mavlink.MAVLink_mission_count_message(peer[0], peer[1], count, mission_type))

    def _on_request(self, msg: mavlink.MAVLink_message, reply: SendFn, now_s: float) -> None:  # noqa: ARG002
        peer = _peer(msg)
        mission_type = int(msg.mission_type)
        seq = int(msg.seq)
        records = self._snapshots.get(peer, self._records) if mission_type == MISSION else ()
        if not 0 <= seq < len(records):
            reply(self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type))
            return
        item = self._read_back(records[seq])
        current = 1 if seq == self._current_seq else 0
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_MISSION_REQUEST:
            reply(item.to_legacy_message(peer, current=current))
        else:
            reply(item.to_int_message(peer, current=current))

    def _on_ack(self, msg: mavlink.MAVLink_message, reply: SendFn, now_s: float) -> None:  # noqa: ARG002
        peer = _peer(msg)
        self._snapshots.pop(peer, None)
        upload = self._upload
        if (
            upload is not None
            and upload.peer == peer
            and int(msg.type) != mavlink.MAV_MISSION_ACCEPTED
            and int(getattr(msg, "mission_type", MISSION)) == MISSION
        ):
            self._end_upload(UploadEnd.CANCELLED_BY_PEER)

    def _on_clear_all(self, msg: mavlink.MAVLink_message, reply: SendFn, now_s: float) -> None:  # noqa: ARG002
        peer = _peer(msg)
        mission_type = int(msg.mission_type)
        if mission_type in (mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
            reply(self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mission_type))
            return
        if mission_type not in (MISSION, mavlink.MAV_MISSION_TYPE_ALL):
            reply(self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mission_type))
            return
        if self._upload is not None:
            if self._upload.peer != peer:
                reply(self._ack(peer, mavlink.MAV_MISSION_DENIED, mission_type))
                return
            self._end_upload(UploadEnd.CLEARED)
        self._commit(())
        self._last_accepted = None
        reply(self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mission_type))

    def _on_set_current(self, msg: mavlink.MAVLink_message, reply: SendFn, now_s: float) -> None:  # noqa: ARG002
        seq = int(msg.seq)
        if not self.set_current(seq):
            # The specification answers a bad MISSION_SET_CURRENT with a broadcast STATUSTEXT.
            text = f"MISSION_SET_CURRENT: no item {seq} (mission has {len(self._records)})"
            self._broadcast.append(
                statustext(text, mavlink.MAV_SEVERITY_WARNING)
            )

    def _on_partial(self, msg: mavlink.MAVLink_message, reply: SendFn, now_s: float) -> None:  # noqa: ARG002
        # Partial transfers are outside the standard protocol; say so rather than stay silent.
        reply(self._ack(_peer(msg), mavlink.MAV_MISSION_UNSUPPORTED, int(msg.mission_type)))

    # --- internals ---------------------------------------------------------------------------

    def _request(self, upload: _Upload, now_s: float) -> None:
        """Ask ``upload``'s peer for its next item and make ``upload`` (stamped now) current."""
        upload.reply(
            mavlink.MAVLink_mission_request_int_message(
                upload.peer[0], upload.peer[1], upload.expected_seq, MISSION
            )
        )
        self._upload = replace(upload, last_request_s=now_s)

    def _refuse_item(self, upload: _Upload, result: int) -> None:
        _log.warning("mission upload from %d/%d refused at item %d: %s", upload.peer[0],
                     upload.peer[1], upload.expected_seq, _result_name(result))
        self._end_upload(UploadEnd.REFUSED_ITEM)
        upload.reply(self._ack(upload.peer, result))

    def _end_upload(self, how: UploadEnd) -> None:
        self._upload = None
        self.last_upload_end = how

    def _commit(self, items: tuple[MissionItem, ...]) -> None:
        self._stored = items
        self._current_seq = 0
        self._complete = False
        self._rebuild()
        self._queue_current()
        if self.on_mission_changed is not None:
            self.on_mission_changed(self._items)

    def _rebuild(self) -> None:
        records = self._stored
        if self.home_item and self._home is not None:
            records = (self._home, *records[1:])
        self._records = records
        self._items = tuple(item.to_int_message() for item in records)

    def _read_back(self, item: MissionItem) -> MissionItem:
        """An item as the autopilot sends it back. ArduCopter (``home_item``) keeps only a
        relative-altitude flag and centimetres (AP_Mission::mission_cmd_to_mavlink_int): a
        ``_INT`` frame comes back as its float twin (6 as 3), a command without a location
        as MAV_FRAME_GLOBAL, and z truncated to whole centimetres. PX4 echoes the item."""
        if not self.home_item:
            return item
        frame = (_FRAME_OF_INT.get(item.frame, item.frame) if _has_location(item.command)
                 else mavlink.MAV_FRAME_GLOBAL)
        z = math.trunc(item.z * 100.0) / 100.0 if math.isfinite(item.z) else item.z
        return replace(item, frame=frame, z=z)

    def _queue_current(self) -> None:
        self._next_current_s = None  # the next tick sends MISSION_CURRENT at once

    def _current_message(self) -> mavlink.MAVLink_mission_current_message:
        flyable = len(self._records) - (1 if self.home_item and self._records else 0)
        if flyable <= 0:
            total, state = _UINT16_MAX, mavlink.MISSION_STATE_NO_MISSION
        else:
            total = flyable
            if self._complete:
                state = mavlink.MISSION_STATE_COMPLETE
            elif self._active:
                state = mavlink.MISSION_STATE_ACTIVE
            else:
                state = mavlink.MISSION_STATE_NOT_STARTED
        mission_mode = 1 if self._active else 2
        return mavlink.MAVLink_mission_current_message(
            self._current_seq, total, state, mission_mode
        )

    @staticmethod
    def _ack(peer: Peer, result: int, mission_type: int = MISSION) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type)


def _peer(msg: mavlink.MAVLink_message) -> Peer:
    return (int(msg.get_srcSystem()), int(msg.get_srcComponent()))


def _invalid_xy_result(msg: mavlink.MAVLink_message) -> int:
    scale = legacy_xy_scale(int(msg.frame), int(msg.command))
    try:
        legacy_xy_int("x", float(msg.x), scale)
    except ValueError:
        return mavlink.MAV_MISSION_INVALID_PARAM5_X
    return mavlink.MAV_MISSION_INVALID_PARAM6_Y


def _result_name(result: int) -> str:
    """MAV_MISSION_RESULT's name for a log line (the number if the dialect lacks it)."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else str(result)
