"""Rerun visualisation of a flight (``--rerun spawn|connect|save:FILE``).

Everything is logged in the paper's frame (ENU, metres, x east, y north) on the timeline
``sim_time`` = the autopilot's clock, so a recording replays the flight in simulated time:

- ``world/path``: the reference path (line strip), ``world/target``: T;
- ``world/vehicle``: the vehicle's position with radius R_mc, ``world/track``: its trail;
- ``world/reference``: the reference point R(x_r, y_r) of Eq. (6);
- ``world/obstacles``: sensed obstacles (circles of R_ob) and ``world/risk``: their risk circles
  R = R_safe + R_ob (Eq. 12);
- ``world/cone``: the two tangent lines of the collision cone from the vehicle to the governing
  obstacle's risk circle, at psi_mo +/- beta (Eq. 15-16);
- ``series/alpha``, ``series/beta``, ``series/e``, ``series/D_t`` (Eq. 10, 15, 17, 24) and
  ``series/e1..e3`` (Eq. 7).
"""

from __future__ import annotations

import math
import socket
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.guidance import Diagnostics, Obstacles
from geoavoid_mav.logsetup import get_logger
from geoavoid_mav.util.paths import check_output_file

TRAIL_POINTS = 2000  # the trail keeps the newest points only, so a long flight stays light
#: wall seconds close() waits for buffered data to reach the viewer or file: SIGTERM must end
#: the service within 2 s even when the viewer is gone (rerun's own wait is unbounded)
CLOSE_FLUSH_S = 0.3

_log = get_logger("serve")
#: where ``--rerun connect`` finds the viewer (rerun's default gRPC port on this machine)
VIEWER_ADDRESS = ("127.0.0.1", 9876)
VIEWER_PROBE_S = 0.5


def viewer_reachable(address: tuple[str, int] = VIEWER_ADDRESS) -> bool:
    """A TCP connect to the viewer's port succeeds within VIEWER_PROBE_S."""
    try:
        with socket.create_connection(address, timeout=VIEWER_PROBE_S):
            return True
    except OSError:
        return False


def check_rerun_target(target: str) -> None:
    """ConfigError (exit 2) naming the problem before anything starts: a bad form, or a
    ``save:FILE`` whose directory is missing or not writable, or that is a directory."""
    if target in ("spawn", "connect"):
        return
    if not (target.startswith("save:") and len(target) > len("save:")):
        raise ConfigError(f"--rerun: expected spawn, connect or save:FILE, got {target!r}")
    check_output_file(target[len("save:") :], f"--rerun {target}")


@dataclass(frozen=True)
class FrameLog:
    """One guidance tick to draw (ENU metres, radians CCW from east, seconds autopilot time).

    Fields: t_s; vehicle x_m, y_m, psi_rad; reference ref_x_m, ref_y_m; obstacles as
    (x_m, y_m, radius_m) tuples; the governing obstacle's D_t_m, R_m, alpha_rad, beta_rad,
    e_rad, and psi_mo_rad (Eq. 18), NaN when none governs; e1_m, e2_m, e3_rad (Eq. 7).
    """

    t_s: float
    x_m: float
    y_m: float
    psi_rad: float
    ref_x_m: float
    ref_y_m: float
    obstacles: tuple[tuple[float, float, float], ...]
    r_safe_m: float
    D_t_m: float
    R_m: float
    alpha_rad: float
    beta_rad: float
    e_rad: float
    psi_mo_rad: float
    e1_m: float
    e2_m: float
    e3_rad: float


class RerunSink:
    """Writes :class:`FrameLog` s to a rerun recording (spawned viewer, gRPC, or .rrd file)."""

    def __init__(self, target: str, application_id: str = "geoavoid_serve") -> None:
        check_rerun_target(target)
        self._rec = rr.RecordingStream(application_id)
        try:
            if target == "spawn":
                self._rec.spawn()
            elif target == "connect":
                self._rec.connect_grpc()  # rerun's default: the local viewer on 127.0.0.1
            else:
                self._rec.save(target[len("save:") :])
        except (RuntimeError, OSError) as error:
            raise ConfigError(f"--rerun {target}: {error}") from None
        self._trail: list[tuple[float, float]] = []
        self._vehicle_radius_m = 0.35

    def log_mission(
        self,
        path_xy_m: Sequence[tuple[float, float]],
        target_xy_m: tuple[float, float],
        vehicle_radius_m: float,
    ) -> None:
        """The reference path (sampled) and T, once per mission."""
        self._vehicle_radius_m = vehicle_radius_m
        self._trail.clear()
        self._rec.log("world/path", rr.LineStrips2D([list(path_xy_m)]), static=True)
        self._rec.log("world/target", rr.Points2D([target_xy_m], radii=0.1), static=True)

    def log_guidance(
        self,
        t_s: float,
        x_m: float,
        y_m: float,
        psi_rad: float,
        ref_xy_m: tuple[float, float],
        obstacles: Obstacles,
        diag: Diagnostics,
        r_safe_m: float,
    ) -> None:
        """One guidance tick of vehicle 0: its pose, the reference point, the obstacles the
        laws were served and the governing one's quantities (NaN when none governs)."""
        obs = tuple(
            (float(ox), float(oy), float(r))
            for ox, oy, r, ok in zip(
                obstacles.x_m[0], obstacles.y_m[0], obstacles.radius_m[0], obstacles.valid[0],
                strict=True,
            )
            if ok
        )
        governed = bool(diag.obstacle_valid[0])

        def governing(values: np.ndarray) -> float:
            return float(values[0]) if governed else math.nan

        alpha = governing(diag.alpha_rad)
        self.log(
            FrameLog(
                t_s=t_s,
                x_m=x_m,
                y_m=y_m,
                psi_rad=psi_rad,
                ref_x_m=ref_xy_m[0],
                ref_y_m=ref_xy_m[1],
                obstacles=obs,
                r_safe_m=r_safe_m,
                D_t_m=governing(diag.d_m),
                R_m=governing(diag.r_m),
                alpha_rad=alpha,
                beta_rad=governing(diag.beta_rad),
                e_rad=governing(diag.e_rad),
                psi_mo_rad=psi_rad - alpha,  # Eq. (17): alpha = psi - psi_mo (NaN with alpha)
                e1_m=float(diag.e1_m[0]),
                e2_m=float(diag.e2_m[0]),
                e3_rad=float(diag.e3_rad[0]),
            )
        )

    def log(self, frame: FrameLog) -> None:
        rec = self._rec
        rec.set_time("sim_time", duration=frame.t_s)
        pos = (frame.x_m, frame.y_m)
        self._trail.append(pos)
        if len(self._trail) > TRAIL_POINTS:
            del self._trail[: len(self._trail) - TRAIL_POINTS]
        rec.log("world/vehicle", rr.Points2D([pos], radii=self._vehicle_radius_m))
        heading = (math.cos(frame.psi_rad), math.sin(frame.psi_rad))
        rec.log("world/heading", rr.Arrows2D(origins=[pos], vectors=[heading]))
        rec.log("world/track", rr.LineStrips2D([self._trail]))
        rec.log("world/reference", rr.Points2D([(frame.ref_x_m, frame.ref_y_m)], radii=0.1))
        if frame.obstacles:
            centres = np.array([(o[0], o[1]) for o in frame.obstacles])
            radii = np.array([o[2] for o in frame.obstacles])
            rec.log(
                "world/obstacles", rr.Ellipses2D(centers=centres, half_sizes=np.c_[radii, radii])
            )
            risk = radii + frame.r_safe_m
            rec.log("world/risk", rr.Ellipses2D(centers=centres, half_sizes=np.c_[risk, risk]))
        else:
            rec.log("world/obstacles", rr.Clear(recursive=False))
            rec.log("world/risk", rr.Clear(recursive=False))
        if math.isfinite(frame.psi_mo_rad) and frame.D_t_m > frame.R_m > 0.0:
            # Tangent lines MN and MP of Figure 3a: length sqrt(D^2 - R^2) at psi_mo +/- beta.
            length = math.sqrt(frame.D_t_m**2 - frame.R_m**2)
            half = math.asin(frame.R_m / frame.D_t_m)
            ends = [
                (pos[0] + length * math.cos(a), pos[1] + length * math.sin(a))
                for a in (frame.psi_mo_rad + half, frame.psi_mo_rad - half)
            ]
            rec.log("world/cone", rr.LineStrips2D([[pos, ends[0]], [pos, ends[1]]]))
        else:
            rec.log("world/cone", rr.Clear(recursive=False))
        for name, value in (
            ("alpha", frame.alpha_rad),
            ("beta", frame.beta_rad),
            ("e", frame.e_rad),
            ("D_t", frame.D_t_m),
            ("e1", frame.e1_m),
            ("e2", frame.e2_m),
            ("e3", frame.e3_rad),
        ):
            if math.isfinite(value):
                rec.log(f"series/{name}", rr.Scalars(value))

    def close(self) -> None:
        """Flush for at most CLOSE_FLUSH_S; a viewer that is gone loses the rest (said)."""
        try:
            self._rec.flush(timeout_sec=CLOSE_FLUSH_S)
            self._rec.disconnect()
        except (RuntimeError, OSError) as error:
            _log.warning("rerun: recording not complete: %s", str(error).splitlines()[0])
