"""Perception: range scans (OBSTACLE_DISTANCE, DISTANCE_SENSOR) into tracked obstacles.

Pure code, no I/O, no MAVLink import. :mod:`.scan` is the one decoder/encoder of the message
fields; :mod:`.detect` turns one scan into circles; :mod:`.tracker` tracks them and reports
unknown coverage; :mod:`.segments` turns one scan into straight segments (not tracked yet).
See docs/perception.md.
"""

from geoavoid_mav.perception.detect import CentreMethod, Detection, DetectionConfig, PoseEnu
from geoavoid_mav.perception.scan import (
    ObstacleDistanceFields,
    RangeScan,
    RejectReason,
    ScanFrame,
    ScanRejectedError,
)
from geoavoid_mav.perception.segments import Segment, SegmentConfig, extract_segments
from geoavoid_mav.perception.tracker import (
    GUIDANCE_MAX_OBSTACLES,
    ObstacleSet,
    Perception,
    PerceptionConfig,
    TrackedObstacle,
)

__all__ = [
    "GUIDANCE_MAX_OBSTACLES",
    "CentreMethod",
    "Detection",
    "DetectionConfig",
    "ObstacleDistanceFields",
    "ObstacleSet",
    "Perception",
    "PerceptionConfig",
    "PoseEnu",
    "RangeScan",
    "RejectReason",
    "ScanFrame",
    "ScanRejectedError",
    "Segment",
    "SegmentConfig",
    "TrackedObstacle",
    "extract_segments",
]
