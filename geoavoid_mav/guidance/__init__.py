"""The guidance core: the paper's tracking and avoidance laws and movement strategy.

Pure numpy, no I/O, no MAVLink; the paper's frame (ENU, psi CCW from east). Every function
broadcasts over N vehicles (shape (N,)) and M obstacles (shape (N, M)). See docs/guidance.md.
"""

from geoavoid_mav.guidance.params import GuidanceParams
from geoavoid_mav.guidance.strategy import guidance_step
from geoavoid_mav.guidance.types import (
    Command,
    Diagnostics,
    GuidanceState,
    Mode,
    Obstacles,
    PathSample,
    Reference,
    Side,
    StopReason,
    VehicleState,
)

__all__ = [
    "Command",
    "Diagnostics",
    "GuidanceParams",
    "GuidanceState",
    "Mode",
    "Obstacles",
    "PathSample",
    "Reference",
    "Side",
    "StopReason",
    "VehicleState",
    "guidance_step",
]
