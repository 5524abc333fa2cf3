"""report.png: the eight panels of the paper's Figure 7 for one simulated flight.

Panels (paper frame, ENU; times in seconds from the start of tracking):

a. alpha (Eq. 17) against beta+ and beta- (Eq. 15) of the governing obstacle;
b. attitude: roll phi, pitch theta (from the truth when there is one) and heading psi, degrees;
c. the angular tracking error e = beta - alpha (Eq. 24);
d. the position tracking errors e1, e2 (m) and e3 (rad) of Eq. (7);
e. the vehicle's speed v_m against v_r;
f. the heading rate omega;
g. the 2-D path: reference, flown track, obstacles R_ob and risk circles R = R_safe + R_ob
   (Eq. 12), S and T;
h. the true centre distance D_t (Eq. 10) to each obstacle against its R.

Sources: the FlightRecord (truth track, and ``series`` with the guidance's quantities of the
governing obstacle, zero where none governs) and, for the full stack, the SITL's truth (roll,
pitch). matplotlib is the optional ``plot`` extra: without it :func:`write_report` warns on
stderr and returns None.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from geoavoid_mav.sim.kinematic import KinematicScenario
from geoavoid_mav.sim.record import FlightRecord
from sitl.world import Cylinder, world_items

PATH_SAMPLES = 400


def _have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401, PLC0415 - optional extra
    except ImportError:
        return False
    return True


def write_report(
    path: Path,
    record: FlightRecord,
    scenario: KinematicScenario,
    *,
    truth: Any | None = None,
    title: str = "",
) -> Path | None:
    """Draw the eight panels into ``path`` (PNG); None (and a warning) without matplotlib."""
    if not _have_matplotlib():
        print(
            "geoavoid: matplotlib is not installed (pip install 'geoavoid-mav[plot]'): "
            f"{path} not written",
            file=sys.stderr,
        )
        return None
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")  # files only: never a window, works without a display
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.patches import Circle, Polygon  # noqa: PLC0415

    t0 = record.t_track_start_s
    t_end = record.t_stop_s if record.t_stop_s is not None else float(record.t_s[-1])
    span = (record.t_s >= t0) & (record.t_s <= t_end + 1.0)
    t = record.t_s[span] - t0
    series = {name: np.asarray(values)[span] for name, values in record.series.items()}
    zeros = np.zeros(t.shape)
    governed = series.get("d_m", zeros) > 0.0
    params = scenario.params

    fig, axes = plt.subplots(4, 2, figsize=(13, 15))
    (ax_a, ax_b), (ax_c, ax_d), (ax_e, ax_f), (ax_g, ax_h) = axes
    if title:
        fig.suptitle(title)

    def masked(values: np.ndarray) -> np.ndarray:
        return np.where(governed, values, np.nan)

    alpha = series.get("alpha_rad", zeros)
    beta = np.abs(series.get("beta_rad", zeros))
    ax_a.plot(t, masked(alpha), label="alpha")
    ax_a.plot(t, masked(beta), "--", label="beta+")
    ax_a.plot(t, masked(-beta), ":", label="beta-")
    ax_a.set_title("(a) alpha tracking beta+/- [rad]")
    ax_a.legend(loc="upper right")

    if truth is not None:
        cols = truth.columns
        keep = (cols["t_s"] >= t0) & (cols["t_s"] <= t_end + 1.0)
        tt = cols["t_s"][keep] - t0
        ax_b.plot(tt, np.degrees(cols["phi_rad"][keep]), label="roll phi")
        ax_b.plot(tt, np.degrees(cols["theta_rad"][keep]), label="pitch theta")
    ax_b.plot(t, np.degrees(record.psi_rad[span]), label="heading psi")
    ax_b.set_title("(b) attitude [deg]")
    ax_b.legend(loc="upper right")

    ax_c.plot(t, masked(series.get("e_rad", zeros)))
    ax_c.set_title("(c) angular tracking error e = beta - alpha [rad]")

    ax_d.plot(t, series.get("e1_m", zeros), label="e1 [m]")
    ax_d.plot(t, series.get("e2_m", zeros), label="e2 [m]")
    ax_d.plot(t, series.get("e3_rad", zeros), label="e3 [rad]")
    ax_d.set_title("(d) position tracking errors (Eq. 7)")
    ax_d.legend(loc="upper right")

    speed = np.hypot(record.vx_mps[span], record.vy_mps[span])
    ax_e.plot(t, speed, label="v_m")
    ax_e.axhline(params.v_ref_mps, color="k", linestyle="--", label="v_r")
    ax_e.set_title("(e) velocity [m/s]")
    ax_e.legend(loc="upper right")

    ax_f.plot(t, series.get("omega_rad_s", zeros))
    ax_f.set_title("(f) heading rate omega [rad/s]")

    s = np.linspace(0.0, scenario.reference.length_m, PATH_SAMPLES)
    ref = scenario.reference.sample(s)
    ax_g.plot(np.asarray(ref.x_m), np.asarray(ref.y_m), "k--", label="reference")
    ax_g.plot(record.x_m[span], record.y_m[span], label="vehicle")
    items = world_items(scenario.obstacles)
    for item in items:
        if not isinstance(item, Cylinder):  # a wall or a box, where it stands
            ax_g.add_patch(Polygon(item.corners_m, closed=True, color="0.5"))
            cx, cy = np.mean(item.corners_m, axis=0)
            ax_g.annotate(item.id, (float(cx), float(cy)), ha="center", va="center")
            continue
        # a cylinder where it was at t = 0 (a moving one also drawn at the end, hollow)
        x0, y0 = item.position_at(0.0)
        ax_g.add_patch(Circle((x0, y0), item.radius_m, color="0.5"))
        ax_g.add_patch(
            Circle((x0, y0), item.radius_m + params.r_safe_m, fill=False, linestyle=":",
                   color="r")
        )
        if item.path.moves:
            x1, y1 = item.position_at(float(t[-1]) if t.size else 0.0)
            ax_g.add_patch(Circle((x1, y1), item.radius_m, fill=False, color="0.5"))
        ax_g.annotate(item.id, (x0, y0), ha="center", va="center")
    sx, sy = float(record.x_m[span][0]), float(record.y_m[span][0])
    tx, ty = record.target_xy_m
    ax_g.plot([sx], [sy], "go", label="S")
    ax_g.plot([tx], [ty], "r*", markersize=12, label="T")
    ax_g.set_aspect("equal", adjustable="datalim")
    ax_g.set_title("(g) path in 2-D (x east, y north) [m]")
    ax_g.legend(loc="upper left")

    for item in items:
        # D_t to where the obstacle was at each sample (world time t: since tracking started)
        if isinstance(item, Cylinder):
            ox, oy = item.positions(t)
        else:
            ox, oy = item.nearest_point(record.x_m[span], record.y_m[span])
        d = np.hypot(ox - record.x_m[span], oy - record.y_m[span])
        (line,) = ax_h.plot(t, d, label=f"D_t {item.id}")
        r = item.radius_m + params.r_safe_m
        ax_h.axhline(r, color=line.get_color(), linestyle=":", label=f"R {item.id}")
    ax_h.axhline(params.d_active_m, color="k", linestyle="--", label="D_active")
    ax_h.set_ylim(0.0, max(params.d_detect_m * 1.5, 1.0))
    ax_h.set_title("(h) distance D_t against R [m]")
    ax_h.legend(loc="upper right")

    for ax in (ax_a, ax_b, ax_c, ax_d, ax_e, ax_f, ax_h):
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)
        for episode in record.episodes:
            ax.axvspan(episode.t_start_s - t0, episode.t_end_s - t0, color="orange", alpha=0.15)
    ax_g.grid(True, alpha=0.3)
    # Fixed margins: tight_layout and legend placement "best" cost seconds on long series.
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.04, top=0.95, hspace=0.35, wspace=0.15)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
