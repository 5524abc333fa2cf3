"""The pipeline's guidance stage: one :class:`~geoavoid_mav.service.snapshot.Snapshot` and the
sensed obstacles -> the guidance core's step (Eq. 7-33) -> the shaped setpoint.

:class:`GuidanceStage` carries what one step leaves for the next (the core's state, the
commanded heading, the time of the last step, the last mode); each step's results come back
in one frozen :class:`GuideOutput`, never left behind for another call to pick up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from geoavoid_mav.guidance import (
    Diagnostics,
    GuidanceState,
    Mode,
    Obstacles,
    VehicleState,
    guidance_step,
)
from geoavoid_mav.guidance import StopReason as GuidanceStop
from geoavoid_mav.service.ports import LoadedMission
from geoavoid_mav.service.snapshot import Snapshot
from geoavoid_mav.service.tuning import Tuning
from geoavoid_mav.shaping import (
    ShapedSetpoint,
    altitude_hold_vz,
    grown_radius_m,
    heading_rad,
    shape_guidance,
)

DT_MIN_S = 1e-3  # guidance period bounds: a duplicate or late sample never gives dt 0 or huge
DT_MAX_S = 0.1


@dataclass(frozen=True, slots=True)
class GuideOutput:
    """One guidance step: the setpoint, the core's mode and its diagnostics, the heading psi
    the laws flew from and the obstacles they were served (grown by the lag margin)."""

    setpoint: ShapedSetpoint
    mode: Mode
    mode_changed: bool
    diag: Diagnostics
    psi_rad: float
    obstacles: Obstacles


class GuidanceStage:
    """The guidance core and the shaping around it, for one vehicle (SCALAR_OPS floats)."""

    def __init__(self) -> None:
        self.state = GuidanceState.initial(1)
        self.psi_cmd_rad = math.nan
        self.last_t_s = math.nan  # autopilot time of the last tick (dt of the next step)
        self.mode = Mode.TRACK

    def start(self, psi_cmd_rad: float, s_m: float = 0.0) -> None:
        """A fresh flight from arc length ``s_m``, commanded heading ``psi_cmd_rad`` (NaN:
        the nose's, at the first step)."""
        self.state = GuidanceState.initial(1, s_m=s_m)
        self.psi_cmd_rad = psi_cmd_rad
        self.mode = Mode.TRACK
        self.last_t_s = math.nan

    @property
    def s_m(self) -> float:
        """The reference's arc length reached."""
        return float(self.state.s_m[0])

    @property
    def stop(self) -> GuidanceStop:
        """Why the core's command is zero (its GuidanceState.stop of vehicle 0)."""
        return GuidanceStop(int(self.state.stop[0]))

    def direction_rad(self, snap: Snapshot, tuning: Tuning) -> float:
        """The direction of travel: the velocity once moving, else the heading the laws fly
        along, else the nose (the blind-sector check looks this way)."""
        return float(heading_rad(
            snap.vx_mps, snap.vy_mps, self.psi_cmd_rad, snap.psi_meas_rad, tuning.shaping
        ))

    def step(
        self, snap: Snapshot, obstacles: Obstacles, mission: LoadedMission, tuning: Tuning
    ) -> GuideOutput:
        """One step at ``snap`` (the obstacles as sensed, ENU)."""
        shaping = tuning.shaping
        # psi of Eq. (5), (7) and (17) is the direction of the velocity v_m (alpha is the angle
        # between v_m and D_t): the measured ground track once moving, else the heading the
        # laws last commanded (shaping rule 1).
        psi = float(heading_rad(
            snap.vx_mps, snap.vy_mps, self.psi_cmd_rad, snap.psi_meas_rad, shaping
        ))
        if shaping.lag_margin_m > 0.0:
            # The autopilot's velocity loop lags the command, so the real track sags inside
            # the risk circle the laws ride: they are served obstacles grown by the margin.
            obstacles = replace(obstacles, radius_m=grown_radius_m(obstacles.radius_m, shaping))
        dt = DT_MIN_S if math.isnan(self.last_t_s) else snap.t_s - self.last_t_s
        dt = min(DT_MAX_S, max(DT_MIN_S, dt))
        self.state, command, diag = guidance_step(
            self.state,
            VehicleState.of(snap.x_m, snap.y_m, psi, snap.vx_mps, snap.vy_mps),
            obstacles,
            # ignore: guidance.types.Reference declares length_m settable and sample() on arrays
            # only; ReferencePath has a read-only length_m and overloaded sample() (the Protocol
            # is fixed with the guidance rewrite: mypy then reports this ignore as unused).
            mission.reference,  # type: ignore[arg-type]
            mission.target_xy_m,
            tuning.guidance,
            dt,
        )
        mode = Mode(int(command.mode[0]))
        setpoint = shape_guidance(
            psi,
            snap.psi_meas_rad,
            int(mode),
            float(command.speed_mps[0]),
            float(command.omega_rad_s[0]),
            float(command.vx_mps[0]),
            float(command.vy_mps[0]),
            altitude_hold_vz(snap.altitude_m, mission.altitude_m, shaping),
            dt,
            shaping,
        )
        self.psi_cmd_rad = float(setpoint.psi_cmd_rad)
        changed = mode is not self.mode
        self.mode = mode
        return GuideOutput(setpoint, mode, changed, diag, psi, obstacles)
