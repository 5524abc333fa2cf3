"""Reference paths: waypoints joined by circular fillets, parameterised by arc length.

The path of the paper's Eq. (6) (lines with omega_r = 0, arcs with omega_r = +/- v_r / R_ref),
in the paper's ENU frame. See ``geoavoid_mav.path.reference``.
"""

from geoavoid_mav.path.reference import (
    PathPoint,
    PathSegment,
    ReferencePath,
    SegmentKind,
    WaypointPathError,
    fillet_problems,
)

__all__ = [
    "PathPoint",
    "PathSegment",
    "ReferencePath",
    "SegmentKind",
    "WaypointPathError",
    "fillet_problems",
]
