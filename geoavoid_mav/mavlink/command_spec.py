"""What a command is, without a transport: :class:`CommandSpec`, one COMMAND_LONG to send.

The autopilot profiles (:mod:`geoavoid_mav.mavlink.profiles`) say which commands an action
takes; the sender (:mod:`geoavoid_mav.mavlink.commands`) sends them over a link. Both need the
value, neither the other, so it lives below them both.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from geoavoid_mav.mavlink.messages import AUTOPILOT_COMPONENT_ID, SYSTEM_ID, mavlink


def command_name(command_id: int) -> str:
    """``MAV_CMD_DO_SET_MODE`` for 176, ``MAV_CMD(<n>)`` when the dialect lacks it."""
    entry = mavlink.enums["MAV_CMD"].get(int(command_id))
    return entry.name if entry is not None else f"MAV_CMD({int(command_id)})"


@dataclass(frozen=True)
class CommandSpec:
    """One COMMAND_LONG to send.

    Fields:
        command_id: MAV_CMD number.
        params: the seven params (param1..param7, units per the MAV_CMD definition; NaN where
            the definition says "NaN = use default").
        target: (target_system, target_component).
    """

    command_id: int
    params: tuple[float, float, float, float, float, float, float]
    target: tuple[int, int] = (SYSTEM_ID, AUTOPILOT_COMPONENT_ID)

    @classmethod
    def of(
        cls,
        command_id: int,
        params: Sequence[float] = (),
        target: tuple[int, int] = (SYSTEM_ID, AUTOPILOT_COMPONENT_ID),
    ) -> CommandSpec:
        """Pad ``params`` with zeros to seven values; ValueError for more than seven."""
        values = [float(p) for p in params]
        if len(values) > 7:
            raise ValueError(f"{command_name(command_id)}: {len(values)} params, at most 7")
        values.extend([0.0] * (7 - len(values)))
        # padded to exactly seven just above: mypy cannot count the list into the 7-tuple
        return cls(int(command_id), tuple(values), target)  # type: ignore[arg-type]

    @property
    def name(self) -> str:
        return command_name(self.command_id)
