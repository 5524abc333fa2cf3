"""Range scans: the one decoder and encoder of OBSTACLE_DISTANCE / DISTANCE_SENSOR fields.

Pure code: no MAVLink import. The MAVLink layer reads the message fields and hands them to
:meth:`RangeScan.from_obstacle_distance_fields` / :meth:`RangeScan.from_distance_sensor_fields`;
the SITL builds a :class:`RangeScan` from its ray-cast and sends
:meth:`RangeScan.to_obstacle_distance_fields`.

The MAVLink common spec for OBSTACLE_DISTANCE (id 330), followed exactly:

- ``distances`` uint16[72], centimetres. Element ``i`` points at the bearing
  ``angle_offset + i * increment`` degrees, clockwise positive, from the nose in
  MAV_FRAME_BODY_FRD (12) or from north in MAV_FRAME_GLOBAL (0, the default) and
  MAV_FRAME_LOCAL_NED (1). ``UINT16_MAX`` = unknown / not used; ``max_distance + 1`` = no
  obstacle; 0 is valid ("practically touching").
- ``increment`` (uint8, degrees) is ignored when ``increment_f`` (float degrees) is non-zero;
  a negative ``increment_f`` runs counter-clockwise.
- ``min_distance`` / ``max_distance``: centimetres the sensor can measure.

Decoding choices (the spec leaves them open):

- a reading above ``max_distance`` is free (the sensor saw nothing within its range);
- a reading below ``min_distance`` is a hit at ``min_distance`` (the sensor cannot tell nearer,
  and nearer is the safe side; the encoder writes the same);
- elements past ``360 / |increment|`` would point at bearings already covered; they are
  dropped, as ArduPilot's proximity library does.

DISTANCE_SENSOR (id 132): a single reading in the direction ``orientation`` (only
MAV_SENSOR_ROTATION_NONE..YAW_315 = 0..7 are horizontal: yaw ``45 * orientation`` degrees
clockwise from the nose, so 2 = YAW_90 faces right, as PX4 and ArduPilot mount them; the text
"left-facing: ROTATION_YAW_90" in some copies of common.xml contradicts the rotation itself).
Its sector is ``horizontal_fov`` wide when given, else :data:`DEFAULT_DISTANCE_SENSOR_FOV_RAD`.
``current_distance >= max_distance`` is free, ``< min_distance`` is unknown (a single-beam
rangefinder reports that when it has no valid return), ``UINT16_MAX`` is unknown.

Bad fields never raise out of the perception layer: the constructors raise
:class:`ScanRejectedError` carrying a :class:`RejectReason`, which
:class:`geoavoid_mav.perception.tracker.Perception` counts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from geoavoid_mav.errors import GeoavoidError
from geoavoid_mav.frames import wrap_pi

UINT16_MAX = 0xFFFF
OBSTACLE_DISTANCE_SECTORS = 72  # fixed length of OBSTACLE_DISTANCE.distances

MAV_FRAME_GLOBAL = 0
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12

# MAV_SENSOR_ROTATION_NONE .. MAV_SENSOR_ROTATION_YAW_315: the horizontal orientations.
_HORIZONTAL_ORIENTATIONS = range(8)

# A single-beam rangefinder's field of view when DISTANCE_SENSOR leaves horizontal_fov at 0.
# Narrow on purpose: a wide default would claim free space the beam never saw (unknown is not
# free), and 5 degrees is one sector of the default 72-sector scan.
DEFAULT_DISTANCE_SENSOR_FOV_RAD = math.radians(5.0)


class ScanFrame(Enum):
    """The frame of a scan's bearings (both clockwise positive, level flight)."""

    BODY_FRD = "body_frd"  # from the nose (MAV_FRAME_BODY_FRD)
    NORTH_ALIGNED = "north_aligned"  # from north (MAV_FRAME_GLOBAL, MAV_FRAME_LOCAL_NED)


class RejectReason(Enum):
    """Why a message's fields were not turned into a scan."""

    BAD_LENGTH = "bad_length"
    BAD_DISTANCE = "bad_distance"
    BAD_INCREMENT = "bad_increment"
    BAD_ANGLE_OFFSET = "bad_angle_offset"
    BAD_RANGE_LIMITS = "bad_range_limits"
    BAD_FRAME = "bad_frame"
    BAD_TIME = "bad_time"
    BAD_ORIENTATION = "bad_orientation"
    BAD_FOV = "bad_fov"
    NOT_HORIZONTAL = "not_horizontal"
    BAD_POSE = "bad_pose"


class ScanRejectedError(GeoavoidError):
    """A message's fields cannot be a scan; ``reason`` says which field, the message how."""

    def __init__(self, reason: RejectReason, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class ObstacleDistanceFields:
    """The OBSTACLE_DISTANCE fields, in the message's own units (the MAVLink layer packs them)."""

    time_usec: int
    distances_cm: tuple[int, ...]  # 72 uint16
    increment_deg: int  # uint8; 0 when the increment is not a whole number of degrees
    increment_f_deg: float
    angle_offset_deg: float
    min_distance_cm: int
    max_distance_cm: int
    frame: int  # MAV_FRAME_BODY_FRD or MAV_FRAME_LOCAL_NED


def _finite(value: float) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _int_field(value: object, name: str, reason: RejectReason, low: int, high: int) -> int:
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ScanRejectedError(reason, f"{name}: {value!r} is not a number") from None
    if not math.isfinite(number) or number != int(number) or not low <= number <= high:
        raise ScanRejectedError(reason, f"{name}: {value!r} is not an integer in {low}..{high}")
    return int(number)


@dataclass(frozen=True)
class RangeScan:
    """One 2-D range scan, sectors around the vehicle at one instant.

    - ``t_s``: time of the scan, seconds on the injected clock (simulation / autopilot time).
    - ``bearings_rad``: shape (N,), float64, each sector's centre bearing, radians clockwise
      from the nose (``frame`` BODY_FRD) or from north (NORTH_ALIGNED).
    - ``distances_m``: shape (N,), float64, metres; ``nan`` unknown, ``inf`` nothing within
      ``max_range_m``; finite values lie in [``min_range_m``, ``max_range_m``].
    - ``sector_width_rad``: angular width of every sector (the reading is the nearest return
      anywhere in ``bearing +/- sector_width_rad / 2``).
    - ``source_id``: who sent it (e.g. ``system_id * 256 + component_id``, or a sensor id);
      scans from different sources are fused, a newer scan of a source replaces its older one.
    """

    t_s: float
    bearings_rad: NDArray[np.float64]
    distances_m: NDArray[np.float64]
    frame: ScanFrame
    min_range_m: float
    max_range_m: float
    sector_width_rad: float
    source_id: int = 0

    @classmethod
    def from_obstacle_distance_fields(
        cls,
        distances_cm: Sequence[int],
        increment_deg: int,
        increment_f_deg: float,
        angle_offset_deg: float,
        min_distance_cm: int,
        max_distance_cm: int,
        frame: int,
        t_s: float,
        source_id: int = 0,
    ) -> RangeScan:
        """Decode OBSTACLE_DISTANCE fields; :class:`ScanRejectedError` names a bad field."""
        if not _finite(t_s):
            raise ScanRejectedError(RejectReason.BAD_TIME, f"t_s: {t_s!r} is not a finite time")
        try:
            if isinstance(distances_cm, list | tuple):
                raw = list(distances_cm)
            else:
                raw = [distances_cm[i] for i in range(len(distances_cm))]
        except TypeError:
            raise ScanRejectedError(
                RejectReason.BAD_LENGTH, f"distances: {distances_cm!r} is not a sequence"
            ) from None
        if not 1 <= len(raw) <= OBSTACLE_DISTANCE_SECTORS:
            raise ScanRejectedError(
                RejectReason.BAD_LENGTH,
                f"distances: {len(raw)} elements, expected 1..{OBSTACLE_DISTANCE_SECTORS}",
            )
        values = _plain_uint16(raw)
        if values is None:  # the per-element check, which names the first bad element
            values = np.array(
                [
                    _int_field(v, f"distances[{i}]", RejectReason.BAD_DISTANCE, 0, UINT16_MAX)
                    for i, v in enumerate(raw)
                ],
                dtype=np.int64,
            )
        if not _finite(increment_f_deg):
            raise ScanRejectedError(
                RejectReason.BAD_INCREMENT, f"increment_f: {increment_f_deg!r} is not finite"
            )
        if float(increment_f_deg) != 0.0:
            step_deg = float(increment_f_deg)
        else:
            step_deg = float(
                _int_field(increment_deg, "increment", RejectReason.BAD_INCREMENT, 0, 255)
            )
        if step_deg == 0.0 or abs(step_deg) > 360.0:
            raise ScanRejectedError(
                RejectReason.BAD_INCREMENT,
                f"increment: {step_deg!r} degrees; need a non-zero width up to 360",
            )
        if not _finite(angle_offset_deg):
            raise ScanRejectedError(
                RejectReason.BAD_ANGLE_OFFSET, f"angle_offset: {angle_offset_deg!r} is not finite"
            )
        min_cm = _int_field(
            min_distance_cm, "min_distance", RejectReason.BAD_RANGE_LIMITS, 0, UINT16_MAX
        )
        max_cm = _int_field(
            max_distance_cm, "max_distance", RejectReason.BAD_RANGE_LIMITS, 0, UINT16_MAX
        )
        if not min_cm < max_cm < UINT16_MAX - 1:
            raise ScanRejectedError(
                RejectReason.BAD_RANGE_LIMITS,
                f"min_distance {min_cm} / max_distance {max_cm} cm: need min < max < 65534",
            )
        scan_frame = _frame_from_mav(frame)
        # Elements past a full turn would overlap the first ones (ArduPilot drops them too).
        n_used = min(len(values), math.floor(360.0 / abs(step_deg) + 1e-9))
        if n_used < len(values):
            values = values[:n_used]
        distances = values / 100.0
        distances[values > max_cm] = math.inf  # UINT16_MAX too, made nan below
        np.maximum(distances, min_cm / 100.0, out=distances)
        if UINT16_MAX in raw:
            distances[values == UINT16_MAX] = math.nan
        return cls(
            t_s=float(t_s),
            bearings_rad=_bearings_rad(float(angle_offset_deg), step_deg, n_used),
            distances_m=distances,
            frame=scan_frame,
            min_range_m=min_cm / 100.0,
            max_range_m=max_cm / 100.0,
            sector_width_rad=math.radians(abs(step_deg)),
            source_id=int(source_id),
        )

    @classmethod
    def from_distance_sensor_fields(
        cls,
        current_distance_cm: int,
        min_distance_cm: int,
        max_distance_cm: int,
        orientation: int,
        t_s: float,
        horizontal_fov_rad: float = 0.0,
        signal_quality: int = 0,
        source_id: int = 0,
    ) -> RangeScan:
        """Decode DISTANCE_SENSOR fields into a one-sector BODY_FRD scan.

        ``signal_quality`` 1 means "invalid signal" in the spec: the reading is unknown.
        Raises :class:`ScanRejectedError` (``NOT_HORIZONTAL`` for an up/down/custom orientation).
        """
        if not _finite(t_s):
            raise ScanRejectedError(RejectReason.BAD_TIME, f"t_s: {t_s!r} is not a finite time")
        rotation = _int_field(orientation, "orientation", RejectReason.BAD_ORIENTATION, 0, 255)
        if rotation not in _HORIZONTAL_ORIENTATIONS:
            raise ScanRejectedError(
                RejectReason.NOT_HORIZONTAL,
                f"orientation: {rotation} is not a horizontal MAV_SENSOR_ROTATION (0..7)",
            )
        current = _int_field(
            current_distance_cm, "current_distance", RejectReason.BAD_DISTANCE, 0, UINT16_MAX
        )
        min_cm = _int_field(
            min_distance_cm, "min_distance", RejectReason.BAD_RANGE_LIMITS, 0, UINT16_MAX
        )
        max_cm = _int_field(
            max_distance_cm, "max_distance", RejectReason.BAD_RANGE_LIMITS, 0, UINT16_MAX
        )
        if not min_cm < max_cm < UINT16_MAX:
            raise ScanRejectedError(
                RejectReason.BAD_RANGE_LIMITS,
                f"min_distance {min_cm} / max_distance {max_cm} cm: need min < max < 65535",
            )
        if not _finite(horizontal_fov_rad) or not 0.0 <= float(horizontal_fov_rad) <= math.pi:
            raise ScanRejectedError(
                RejectReason.BAD_FOV, f"horizontal_fov: {horizontal_fov_rad!r} rad not in 0..pi"
            )
        width = float(horizontal_fov_rad) or DEFAULT_DISTANCE_SENSOR_FOV_RAD
        quality = _int_field(signal_quality, "signal_quality", RejectReason.BAD_DISTANCE, 0, 100)
        if current == UINT16_MAX or current < min_cm or quality == 1:
            distance = math.nan
        elif current >= max_cm:
            distance = math.inf
        else:
            distance = current / 100.0
        return cls(
            t_s=float(t_s),
            bearings_rad=np.array([float(wrap_pi(math.radians(45.0 * rotation)))]),
            distances_m=np.array([distance]),
            frame=ScanFrame.BODY_FRD,
            min_range_m=min_cm / 100.0,
            max_range_m=max_cm / 100.0,
            sector_width_rad=width,
            source_id=int(source_id),
        )

    def to_obstacle_distance_fields(self, time_usec: int | None = None) -> ObstacleDistanceFields:
        """Encode as OBSTACLE_DISTANCE fields (the inverse of the decoder, to the centimetre).

        Needs evenly spaced bearings (at most 72): ``angle_offset`` is the first bearing,
        ``increment_f`` the spacing. NaN -> UINT16_MAX, inf or beyond ``max_range_m`` ->
        ``max_distance + 1``, nearer than ``min_range_m`` -> ``min_distance``.
        """
        n = len(self.bearings_rad)
        if not 1 <= n <= OBSTACLE_DISTANCE_SECTORS:
            raise ValueError(f"bearings: {n} sectors, OBSTACLE_DISTANCE holds 1..72")
        step_rad = self.sector_width_rad
        if n > 1:
            steps = _wrap(np.diff(self.bearings_rad))
            step_rad = float(steps[0])
            if not np.allclose(steps, step_rad, atol=1e-9):
                raise ValueError("bearings: not evenly spaced; OBSTACLE_DISTANCE needs one step")
        min_cm = round(self.min_range_m * 100.0)
        max_cm = round(self.max_range_m * 100.0)
        if not 0 <= min_cm < max_cm < UINT16_MAX - 1:
            raise ValueError(f"range {self.min_range_m}..{self.max_range_m} m does not fit")
        d = np.asarray(self.distances_m, dtype=np.float64)
        hit = np.isfinite(d) & (d <= self.max_range_m)
        cm = np.full(OBSTACLE_DISTANCE_SECTORS, UINT16_MAX, dtype=np.int64)
        body = np.full(n, max_cm + 1, dtype=np.int64)  # inf / beyond range: no obstacle
        body[np.isnan(d)] = UINT16_MAX
        body[hit] = np.clip(np.round(d[hit] * 100.0), min_cm, max_cm).astype(np.int64)
        cm[:n] = body
        step_deg = math.degrees(step_rad)
        rounded = round(step_deg)
        whole = abs(step_deg - rounded) < 1e-6 and 1 <= rounded <= 255
        frame = MAV_FRAME_BODY_FRD if self.frame is ScanFrame.BODY_FRD else MAV_FRAME_LOCAL_NED
        # Undo the float noise of wrapping and differencing (the wire holds float32 anyway).
        step_deg = float(rounded) if whole else round(step_deg, 9)
        return ObstacleDistanceFields(
            time_usec=round(self.t_s * 1e6) if time_usec is None else int(time_usec),
            distances_cm=tuple(int(v) for v in cm),
            increment_deg=int(rounded) if whole else 0,
            increment_f_deg=float(step_deg),
            angle_offset_deg=round(math.degrees(float(self.bearings_rad[0])), 9),
            min_distance_cm=int(min_cm),
            max_distance_cm=int(max_cm),
            frame=frame,
        )


def _plain_uint16(raw: list[object]) -> NDArray[np.int64] | None:
    """``raw`` as an int64 array when every element is a plain int (what pymavlink gives) in
    0..UINT16_MAX, else None (the caller's per-element check then names the bad one). One
    numpy conversion and a range check instead of a Python check per element (~1 us each)."""
    if type(raw[0]) is not int:
        return None
    try:
        values = np.array(raw)
    except (OverflowError, ValueError, TypeError):
        return None
    # dtype int64 only when every element is an int (a float, bool, str or None mixes in as
    # another dtype); bools alone give bool, past int64 object
    if values.dtype != np.int64 or values.ndim != 1:
        return None
    if min(raw) < 0 or max(raw) > UINT16_MAX:  # type: ignore[operator]  # all ints here
        return None
    return values


def _frame_from_mav(frame: object) -> ScanFrame:
    value = _int_field(frame, "frame", RejectReason.BAD_FRAME, 0, 255)
    if value == MAV_FRAME_BODY_FRD:
        return ScanFrame.BODY_FRD
    if value in (MAV_FRAME_GLOBAL, MAV_FRAME_LOCAL_NED):
        return ScanFrame.NORTH_ALIGNED
    raise ScanRejectedError(
        RejectReason.BAD_FRAME,
        f"frame: {value} is not MAV_FRAME_BODY_FRD (12), MAV_FRAME_LOCAL_NED (1) or GLOBAL (0)",
    )


_BEARINGS: dict[tuple[float, float, int], NDArray[np.float64]] = {}
_BEARINGS_KEPT = 64  # distinct sensor layouts remembered


def _bearings_rad(angle_offset_deg: float, step_deg: float, n: int) -> NDArray[np.float64]:
    """Sector bearings ``angle_offset + i * step`` wrapped to (-pi, pi], radians; computed once
    per layout (a sensor sends the same every scan) and shared read-only."""
    key = (angle_offset_deg, step_deg, n)
    bearings = _BEARINGS.get(key)
    if bearings is None:
        bearings = _wrap(np.radians(angle_offset_deg + step_deg * np.arange(n, dtype=np.float64)))
        bearings.flags.writeable = False
        if len(_BEARINGS) >= _BEARINGS_KEPT:
            _BEARINGS.clear()
        _BEARINGS[key] = bearings
    return bearings


def _wrap(angle_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(wrap_pi(np.asarray(angle_rad, dtype=np.float64)), dtype=np.float64)
