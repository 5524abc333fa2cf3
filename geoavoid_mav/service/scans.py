"""Scan queueing: range scans wait, with the pose of their arrival, until the setpoint of the
LOCAL_POSITION_NED behind them went out, then go through perception oldest first.

A scan's ~1 ms of perception thus never delays a setpoint; the obstacles it yields are used
from the tick after (the scans are 10 Hz, so their age grows by one period at most). In
lockstep this is deterministic: a scan is perceived after the answer to the first
LOCAL_POSITION_NED that follows it in the stream, whatever the datagram split.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

from geoavoid_mav.mavlink.typed import Message
from geoavoid_mav.service.ports import ObstacleFeed

#: Scans of one sender (system, component) received but not yet through perception (each
#: waits at most for the next answer); beyond this that sender's oldest is dropped and counted
#: (``scans_dropped``): a backlog of older scans is worth less than the newest, and a sender
#: flooding scans (hostile input) only ever evicts its own, never the autopilot's.
MAX_PENDING_SCANS = 8
#: All senders together, the same way (the sender with the most waiting loses its oldest).
MAX_PENDING_SCANS_TOTAL = 64


@dataclass(frozen=True, slots=True)
class PendingScan:
    """A scan and the vehicle's pose (ENU) and times (autopilot, wall) when it arrived."""

    msg: Message
    source: tuple[int, int]  # (system, component) of its sender
    t_s: float
    x_m: float
    y_m: float
    psi_rad: float
    wall_s: float


class ScanQueue:
    """The scans waiting for perception, bounded per sender and in all (see the constants)."""

    def __init__(self) -> None:
        self._pending: collections.deque[PendingScan] = collections.deque()
        self.dropped = 0  # scans evicted unprocessed
        self.rejected = 0  # scans perception refused

    def __len__(self) -> int:
        return len(self._pending)

    def push(self, scan: PendingScan) -> None:
        """Queue one scan; a full queue first drops the oldest of the busiest sender."""
        pending = self._pending
        counts = collections.Counter(p.source for p in pending)
        evict = None
        if counts[scan.source] >= MAX_PENDING_SCANS:
            evict = scan.source
        elif len(pending) >= MAX_PENDING_SCANS_TOTAL:
            evict = counts.most_common(1)[0][0]
        if evict is not None:
            for i, entry in enumerate(pending):
                if entry.source == evict:
                    del pending[i]
                    break
            self.dropped += 1
        pending.append(scan)

    def perceive(self, feed: ObstacleFeed) -> bool:
        """Every queued scan through ``feed``, oldest first; True if any was accepted."""
        perceived = False
        while self._pending:
            s = self._pending.popleft()
            if feed.on_scan(s.msg, s.t_s, s.x_m, s.y_m, s.psi_rad, s.wall_s):
                perceived = True
            else:
                self.rejected += 1
        return perceived
