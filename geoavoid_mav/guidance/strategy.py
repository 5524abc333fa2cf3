"""The movement strategy (Section 4.2.2, Eq. 31-33): one step of the guidance core.

Per vehicle, in priority order (all vehicles at once, no Python loop over vehicles/obstacles):

1. ARRIVED and BLOCKED are latched: zero velocity.
2. A non-finite vehicle state or target: zero command, stop reason INVALID_STATE (the state is
   kept, so the next finite sample resumes).
3. ESCAPE: inside a risk circle (||D_t|| <= R, Eq. 14; once escaping, until the clearance
   exceeds escape_exit_m): fly at escape_speed away from every sensed risk circle within
   escape_near_m (outward directions weighted by escape_near_m - clearance, then the part
   toward any of them projected off; sideways if nothing is left), turning the heading to
   face that way.
4. BLOCKED: T lies inside a sensed obstacle's risk circle and the vehicle is within D_active of
   that obstacle or the reference has ended: stop (StopReason.TARGET_BLOCKED). Also BLOCKED
   (StopReason.NO_PROGRESS): no progress for no_progress_s, progress being a fall of
   progress_step_m in to_go = (reference length left) + ||ref - M|| below its least so far
   (a deadlock, a stall, circling a ring whose gaps are too narrow).
5. APPROACH (Eq. 31, saturated at v_r): the straight segment M -> T crosses no sensed risk
   circle (docs/guidance.md) and either ||T - M|| <= final_approach with less than final_approach
   of reference left, or the reference has ended, or no progress for approach_after_s: the
   post-detour stall, where e1 = e3 = 0 is an equilibrium of Eq. (8) whatever e2.
   ARRIVED once ||T - M|| <= arrive_tol.
6. AVOID (Eq. 30): see below. 7. TRACK (Eq. 8) otherwise.
8. The safety layer, last, on every mode's command (barrier_rate_per_s > 0; off in paper()):
   for each sensed risk circle the vehicle is outside of, the commanded approach speed toward
   it is held to laws.barrier_approach_limit, a barrier on h2 = (||D_t|| - R) - tau c that
   allows for the autopilot's velocity lag tau = barrier_lag_s, evaluated on the velocity the
   service will command (TRACK/AVOID: speed along psi + omega tau). First the lead omega tau
   is turned out of the circle it violates most (barrier passes), then the speed is cut for
   whatever is left; never reversed, never faster. The answer to re-entry (docs/guidance.md).

Avoidance episodes (docs/guidance.md). Eq. (23) uses max(D_active, R + d_active_clear_m),
so a large obstacle still leaves room to turn. The governing obstacle is the active one (Eq. 22-23)
of least clearance ||D_t|| - R; a different governing obstacle starts a new episode, whose side
is sign(alpha) at its start (alpha >= 0 -> LEFT) and stays latched. With no obstacle active the
episode continues until Definition 5 completes it with hysteresis (|alpha| > pi/2 +
avoid_exit_angle_rad: the obstacle is that far behind abeam; exiting at cos alpha < 0 itself
was measured to re-enter the cone at once) or ||D_t|| > D_active + avoid_exit_hysteresis_m.
ESCAPE from the governing obstacle stays in its episode. In AVOID v_m >= avoid_min_speed_mps
(Eq. 8 gives v_m = 0 once the reference is behind the tangent heading, and Eq. 30 then omega =
0: a deadlock). While in AVOID, omega is the
avoidance law, except where the tracking law turns further away from the obstacle
(side * omega_track >= side * omega_avoid): the tracking law cannot then take the heading into
the cone, and using it lets the vehicle rejoin the path without leaving the episode -- so each
obstacle gives one episode and omega does not chatter between the two laws' limits.

Clusters (gaps, docs/guidance.md): the governing obstacle's risk circle is merged with every sensed
one that overlaps it or comes within merge_gap_m (laws.merge_circles), and Eq. (15)-(30) act on
the enclosing circle; its centre decides the side; an active obstacle of the episode's own
cluster continues the episode; inside the merged circle the vehicle ESCAPEs it.

Reference time-scaling ("reference running ahead", docs/guidance.md): the reference arc length moves
at ds/dt = v_r * clip((L_max - lead) / L_ramp, r_min, 1), lead = the reference's along-path distance
ahead of the vehicle ((ref - M) . t_ref). The scaled v_r and omega_r = curvature * v_r are the
ones fed to Eq. (8), so Eq. (6) holds and Theorem 1 still applies. L_max = inf is the paper.

Saturation: |v| <= v_max (v_m of Eq. 8/30 is clipped to [0, v_max]; negative v_m would fly
backwards against the heading, which the cone test of Eq. 16 assumes is the velocity
direction), |omega| <= omega_max, and a last guard replaces anything non-finite by zero.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from geoavoid_mav.errors import ConfigError
from geoavoid_mav.frames import wrap_pi
from geoavoid_mav.guidance import laws
from geoavoid_mav.guidance.params import (
    BARRIER_PASSES,
    ESCAPE_PASSES,
    MERGE_PASSES,
    GuidanceParams,
)
from geoavoid_mav.guidance.scalar import step_one
from geoavoid_mav.guidance.types import (
    Command,
    Diagnostics,
    FloatArray,
    GuidanceState,
    Mode,
    Obstacles,
    Reference,
    StopReason,
    VehicleState,
)

# Plain ints: enum attribute lookups cost a microsecond each in the hot path.
_AVOID = int(Mode.AVOID)
_ESCAPE = int(Mode.ESCAPE)
_APPROACH = int(Mode.APPROACH)
_ARRIVED = int(Mode.ARRIVED)
_BLOCKED = int(Mode.BLOCKED)
# The scalar path costs a few microseconds per obstacle, the batch path's cost is nearly flat
# in M up to ~100 at N = 1: measured crossover near M = 80 (bench/bench_guidance.py).
_SCALAR_MAX_OBSTACLES = 64


def guidance_step(
    state: GuidanceState,
    vehicle: VehicleState,
    obstacles: Obstacles,
    reference: Reference,
    target_xy_m: ArrayLike,
    params: GuidanceParams,
    dt_s: float,
) -> tuple[GuidanceState, Command, Diagnostics]:
    """One control step for N vehicles sharing one reference path.

    N = 1 (with up to 64 obstacles) runs :func:`geoavoid_mav.guidance.scalar.step_one` (plain
    floats, the same laws); otherwise :func:`guidance_step_batch`. Both give the same numbers
    (tests/test_guidance_scalar.py holds them to 1e-9).

    Args:
        state: carried state, (N,) arrays (GuidanceState.initial(N) to start).
        vehicle: (N,) ENU state.
        obstacles: (N, M) sensed obstacles, ENU.
        reference: the path (length_m, sample(s_m)); the reference point is sampled at state.s_m.
        target_xy_m: T, shape (2,) or (N, 2), ENU metres (normally the path's end).
        params: gains and limits.
        dt_s: controller period [s] (bounds the Eq. 30 denominator and advances s).

    Returns:
        (next state, saturated finite command, diagnostics of the governing obstacle).
    """
    if not 0.0 < dt_s < math.inf:
        raise ConfigError(f"dt_s: the control period must be a positive number, got {dt_s!r}")
    if state.s_m.shape[0] == 1 and obstacles.x_m.shape[-1] <= _SCALAR_MAX_OBSTACLES:
        return step_one(state, vehicle, obstacles, reference, target_xy_m, params, dt_s)
    return guidance_step_batch(state, vehicle, obstacles, reference, target_xy_m, params, dt_s)


def guidance_step_batch(
    state: GuidanceState,
    vehicle: VehicleState,
    obstacles: Obstacles,
    reference: Reference,
    target_xy_m: ArrayLike,
    params: GuidanceParams,
    dt_s: float,
) -> tuple[GuidanceState, Command, Diagnostics]:
    """:func:`guidance_step` as (N,) array operations, for any N (the batch path).

    Arguments and result exactly as :func:`guidance_step`, which dispatches here.
    """
    if not 0.0 < dt_s < math.inf:
        raise ConfigError(f"dt_s: the control period must be a positive number, got {dt_s!r}")
    p = params
    n = state.s_m.shape[0]
    target = np.asarray(target_xy_m, dtype=np.float64)
    tx_in = target[..., 0] + np.zeros(n)  # (2,) or (N, 2) -> (N,)
    ty_in = target[..., 1] + np.zeros(n)
    finite = (
        np.isfinite(vehicle.x_m)
        & np.isfinite(vehicle.y_m)
        & np.isfinite(vehicle.psi_rad)
        & np.isfinite(tx_in)
        & np.isfinite(ty_in)
    )
    # Work on zeros where the state is not finite, so no NaN propagates; those rows are zeroed.
    x = np.where(finite, vehicle.x_m, 0.0)
    y = np.where(finite, vehicle.y_m, 0.0)
    psi = np.where(finite, vehicle.psi_rad, 0.0)
    vx_in = np.where(np.isfinite(vehicle.vx_mps), vehicle.vx_mps, 0.0)
    vy_in = np.where(np.isfinite(vehicle.vy_mps), vehicle.vy_mps, 0.0)
    tx = np.where(finite, tx_in, 0.0)
    ty = np.where(finite, ty_in, 0.0)

    # Reference point and its time-scaling (Eq. 6).
    s = state.s_m
    ref = reference.sample(s)
    x_r = np.asarray(ref.x_m, dtype=np.float64)
    y_r = np.asarray(ref.y_m, dtype=np.float64)
    psi_r = np.asarray(ref.psi_rad, dtype=np.float64)
    lead = (x_r - x) * np.cos(psi_r) + (y_r - y) * np.sin(psi_r)
    if math.isinf(p.lead_max_m):
        scale = np.ones(n)
    else:
        scale = (p.lead_max_m - lead) / p.lead_ramp_m
        scale = np.minimum(np.maximum(scale, p.lead_min_rate), 1.0)
    remaining = reference.length_m - s
    v_r = (p.v_ref_mps * scale) * (remaining > 0.0)
    omega_r = np.asarray(ref.curvature_1_m, dtype=np.float64) * v_r

    # Tracking law (Eq. 7-8).
    e1, e2, e3 = laws.tracking_errors(x, y, psi, x_r, y_r, psi_r)
    v_m, omega_track = laws.tracking_law(e1, e2, e3, v_r, omega_r, p.k1, p.k2, p.k3)
    v_m = np.minimum(np.maximum(v_m, 0.0), p.v_max_mps)

    # Obstacle geometry (Eq. 10-18), (N, M).
    ok = (
        obstacles.valid
        & np.isfinite(obstacles.x_m)
        & np.isfinite(obstacles.y_m)
        & np.isfinite(obstacles.radius_m)
        & (obstacles.radius_m >= 0.0)
    )
    ox = np.where(ok, obstacles.x_m, 0.0)
    oy = np.where(ok, obstacles.y_m, 0.0)
    dx = ox - x[:, None]
    dy = oy - y[:, None]
    d = np.hypot(dx, dy)
    sensed = ok & (d <= p.d_detect_m)
    r = laws.risk_radius(np.where(ok, obstacles.radius_m, 0.0), p.r_mc_m, p.r_safe_margin_m)
    beta = laws.tangent_angle(r, d)
    alpha = laws.detection_angle(psi[:, None], np.arctan2(dy, dx))
    # Eq. (23) with D_active measured at least d_active_clear_m out from the risk circle.
    d_act = np.maximum(p.d_active_m, r + p.d_active_clear_m)
    active = sensed & laws.avoidance_active(alpha, beta, d, d_act)
    clearance = d - r
    # Once escaping, escape to escape_exit_m of clearance (re-entry hysteresis).
    exit_m = np.where(state.mode == _ESCAPE, p.escape_exit_m, 0.0)
    inside = sensed & (clearance <= exit_m[:, None])

    m = d.shape[1]
    rows = np.arange(n)

    def take(values: np.ndarray, index: np.ndarray) -> np.ndarray:
        return values[rows, index]

    columns = np.arange(m)[None, :]

    def cluster(g_index: np.ndarray, use: np.ndarray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Centre and radius of obstacle g's risk circle merged with its close neighbours."""
        cx = x + take(dx, g_index)
        cy = y + take(dy, g_index)
        cr = take(r, g_index)
        if m > 1 and use.any():
            others = sensed & (columns != g_index[:, None]) & use[:, None]
            passes = min(m - 1, MERGE_PASSES)
            cx, cy, cr = laws.merge_circles(cx, cy, cr, ox, oy, r, others, p.merge_gap_m, passes)
        return cx, cy, cr

    mode = np.zeros(n, dtype=np.int8)  # Mode.TRACK == 0
    side = state.side.copy()
    governing = np.zeros(n, dtype=np.int64) - 1
    episodes = state.episodes.copy()
    if m > 0:
        # Governing obstacle (docs/guidance.md): the active one of least clearance.
        act_clear = np.where(active, clearance, np.inf)
        j_act = np.argmin(act_clear, axis=1)
        any_active = np.isfinite(take(act_clear, j_act))
        # ESCAPE from the governing obstacle belongs to its episode (a lagging vehicle may
        # graze R; that must not start a new episode, docs/guidance.md).
        was_avoid = ((state.mode == _AVOID) | (state.mode == _ESCAPE)) & (state.governing >= 0)
        g_prev = np.minimum(np.maximum(state.governing, 0), m - 1)
        pcx, pcy, pcr = cluster(g_prev, was_avoid)
        # The episode's cluster is behind (Definition 5 with hysteresis) or far away.
        prev_done = (
            ~take(sensed, g_prev)
            | (np.abs(laws.detection_angle(psi, np.arctan2(pcy - y, pcx - x)))
               > laws.HALF_PI + p.avoid_exit_angle_rad)
            | (take(d, g_prev) > take(d_act, g_prev) + p.avoid_exit_hysteresis_m)
        )
        # An active obstacle of the episode's own cluster does not start a new episode.
        in_cluster = (
            np.hypot(take(ox, j_act) - pcx, take(oy, j_act) - pcy) + take(r, j_act)
            <= pcr + 1e-9
        )
        same = was_avoid & in_cluster
        new_episode = any_active & ~same
        continuing = was_avoid & (~prev_done | (any_active & same))
        governing = np.where(new_episode, j_act, np.where(continuing, g_prev, -1))
        if new_episode.any():
            # Definition 4 on the cluster's circle: alpha >= 0 -> LEFT.
            ncx, ncy, _ = cluster(j_act, new_episode)
            alpha_new = laws.detection_angle(psi, np.arctan2(ncy - y, ncx - x))
            side = np.where(new_episode, laws.side_from_alpha(alpha_new), side)
        avoiding = governing >= 0
        mode[avoiding] = _AVOID

        inside_clear = np.where(inside, clearance, np.inf)
        j_in = np.argmin(inside_clear, axis=1)
        escaping = np.isfinite(take(inside_clear, j_in))

        if sensed.any():
            d_target = np.hypot(ox - tx[:, None], oy - ty[:, None])
            near = (d <= p.d_active_m) | (remaining[:, None] <= 0.0)
            blocked = (sensed & (d_target <= r) & near).any(axis=1)
        else:
            blocked = np.zeros(n, dtype=bool)
    else:
        new_episode = np.zeros(n, dtype=bool)
        escaping = np.zeros(n, dtype=bool)
        blocked = np.zeros(n, dtype=bool)
        j_in = np.zeros(n, dtype=np.int64)

    dist_t = np.hypot(tx - x, ty - y)
    # Progress (the stall and no-progress rules): the distance still to go along the path.
    to_go = np.maximum(remaining, 0.0) + np.hypot(x_r - x, y_r - y)
    improved = to_go < state.best_to_go_m - p.progress_step_m
    best_to_go = np.where(improved, to_go, state.best_to_go_m)
    stalled_s = np.where(improved, 0.0, state.stalled_s + dt_s)
    approach = ((dist_t <= p.final_approach_m) & (remaining <= p.final_approach_m)) | (
        remaining <= 0.0) | (stalled_s >= p.approach_after_s)
    if m > 0 and approach.any():
        # Only the final approach needs the segment test (docs/guidance.md).
        crosses = sensed & ~laws.segment_clear(
            x[:, None], y[:, None], tx[:, None], ty[:, None], ox, oy, r
        )
        approach &= ~crosses.any(axis=1)
    arrived = approach & (dist_t <= p.arrive_tol_m)
    mode[approach] = _APPROACH
    mode[arrived] = _ARRIVED
    no_progress = (stalled_s >= p.no_progress_s) & ~blocked
    mode[(blocked | no_progress) & ~arrived] = _BLOCKED
    mode[escaping] = _ESCAPE
    latched = (state.mode == _ARRIVED) | (state.mode == _BLOCKED)
    mode = np.where(latched, state.mode, mode).astype(np.int8)
    # ESCAPE keeps the episode's governing obstacle and side when it escapes that obstacle.
    in_episode = (mode == _AVOID) | ((mode == _ESCAPE) & (governing == j_in) & (governing >= 0))
    governing = np.where(in_episode, governing, -1)
    side = np.where(in_episode, side, 0).astype(np.int8)
    episodes = episodes + (new_episode & (mode == _AVOID))

    # Governing-obstacle quantities (ESCAPE: the circle being escaped).
    if m > 0:
        g = np.where(mode == _ESCAPE, j_in, np.maximum(governing, 0))
        g_valid = (mode == _AVOID) | (mode == _ESCAPE)
        if m > 1 and g_valid.any():
            # The governing obstacle stands for its cluster: every sensed risk circle within
            # merge_gap_m of it is enclosed in one circle, which the laws then avoid.
            cx, cy, r_g = cluster(g, g_valid)
            dx_g = cx - x
            dy_g = cy - y
            d_g = np.hypot(dx_g, dy_g)
            alpha_g = laws.detection_angle(psi, np.arctan2(dy_g, dx_g))
            beta_g = laws.tangent_angle(r_g, d_g)
            # Inside the merged circle (between two close obstacles): escape it.
            squeezed = (mode == _AVOID) & (d_g <= r_g)
            mode[squeezed] = _ESCAPE
        else:
            squeezed = np.zeros(n, dtype=bool)
            dx_g = take(dx, g)
            dy_g = take(dy, g)
            r_g = take(r, g)
            d_g = take(d, g)
            alpha_g = take(alpha, g)
            beta_g = take(beta, g)
    else:
        g_valid = np.zeros(n, dtype=bool)
        squeezed = np.zeros(n, dtype=bool)
        d_g = r_g = alpha_g = beta_g = dx_g = dy_g = np.zeros(n)
    e = laws.avoidance_error(side, beta_g, alpha_g)
    is_avoid = mode == _AVOID
    v_m = np.where(is_avoid, np.maximum(v_m, p.avoid_min_speed_mps), v_m)
    omega_avoid = laws.avoidance_law(v_m, e, d_g, r_g, p.k_avoid, dt_s)
    side_f = side.astype(np.float64)
    use_avoid = is_avoid & (side_f * omega_avoid > side_f * omega_track)

    # Commands per mode.
    omega = np.where(use_avoid, omega_avoid, omega_track)
    speed = v_m.copy()
    unicycle = mode <= _AVOID
    vx = (v_m * np.cos(psi)) * unicycle
    vy = (v_m * np.sin(psi)) * unicycle

    esc = mode == _ESCAPE
    if esc.any():
        # Away from the centre; at the centre itself, back out along the reverse heading.
        away_x = np.where(d_g > 0.0, -dx_g, -np.cos(psi))
        away_y = np.where(d_g > 0.0, -dy_g, -np.sin(psi))
        if m > 0:
            # Inside a risk circle: away from every circle within escape_near_m, weighted by
            # how near, then with the part toward any of them removed (ESCAPE_PASSES
            # projections), so escaping one circle does not fly into its neighbour.
            dd = np.where(d > 0.0, d, 1.0)
            out_x = -dx / dd
            out_y = -dy / dd
            near = sensed & (d > 0.0) & (clearance < p.escape_near_m)
            w = np.where(near, p.escape_near_m - clearance, 0.0)
            ux = (w * out_x).sum(axis=1)
            uy = (w * out_y).sum(axis=1)
            for _ in range(min(m, ESCAPE_PASSES)):
                toward = np.where(near, -(ux[:, None] * out_x + uy[:, None] * out_y), -np.inf)
                k = np.argmax(toward, axis=1)
                best = np.maximum(take(toward, k), 0.0)  # -inf where none is near
                proj = best > 0.0
                ux = np.where(proj, ux + best * take(out_x, k), ux)
                uy = np.where(proj, uy + best * take(out_y, k), uy)
            # Between two circles (nothing left): slide sideways, the way the nose points.
            px = -take(out_y, j_in)
            py = take(out_x, j_in)
            turn_side = np.where(px * np.cos(psi) + py * np.sin(psi) >= 0.0, 1.0, -1.0)
            flat = np.hypot(ux, uy) <= 1e-6
            ux = np.where(flat, turn_side * px, ux)
            uy = np.where(flat, turn_side * py, uy)
            use_sum = ~squeezed & near.any(axis=1)
            away_x = np.where(use_sum, ux, away_x)
            away_y = np.where(use_sum, uy, away_y)
        norm = np.hypot(away_x, away_y)
        norm = np.where(norm > 0.0, norm, 1.0)
        v_esc = min(p.escape_speed_mps, p.v_max_mps)
        vx = np.where(esc, v_esc * away_x / norm, vx)
        vy = np.where(esc, v_esc * away_y / norm, vy)
        # The heading error as atan2(h x a, h . a): exactly +pi when backing out of the centre
        # (a = -h gives a cross product of +0.0), so both paths turn the same way there.
        c_psi, s_psi = np.cos(psi), np.sin(psi)
        turn = p.k_avoid * np.arctan2(c_psi * away_y - s_psi * away_x,
                                      c_psi * away_x + s_psi * away_y)
        omega = np.where(esc, turn, omega)
        speed = np.where(esc, v_esc, speed)

    appr = mode == _APPROACH
    if appr.any():
        ax = p.k_pos_per_s * (tx - x)
        ay = p.k_pos_per_s * (ty - y)
        a_norm = np.hypot(ax, ay)
        v_cap = min(p.v_ref_mps, p.v_max_mps)
        shrink = np.where(a_norm > v_cap, v_cap / np.maximum(a_norm, 1e-300), 1.0)
        vx = np.where(appr, ax * shrink, vx)
        vy = np.where(appr, ay * shrink, vy)
        omega = np.where(appr, 0.0, omega)
        speed = np.where(appr, a_norm * shrink, speed)

    stopped = (mode == _ARRIVED) | (mode == _BLOCKED) | ~finite
    omega_sat = np.minimum(np.maximum(omega, -p.omega_max_rad_s), p.omega_max_rad_s)
    saturated = omega_sat != omega
    if m > 0 and p.barrier_rate_per_s > 0.0:
        # The safety layer, last (docs/guidance.md; the scalar path says how): where the
        # command closes on a circle faster than max(bound, 0), the lead turned out of the
        # circle it exceeds most, then the speed cut for what is left.
        lag = p.barrier_lag_s
        uni = mode <= _AVOID
        outside = sensed & (d > r)  # inside a circle the vehicle ESCAPEs; a cut only stops it
        allowed = np.maximum(laws.barrier_approach_limit(
            vx_in[:, None], vy_in[:, None], dx, dy, d, r, p.barrier_rate_per_s, lag), 0.0)
        s_vec = np.hypot(vx, vy)
        s_cmd = np.where(uni, speed, s_vec)
        s_div = np.where(s_cmd > 0.0, s_cmd, 1.0)
        dd = np.where(d > 0.0, d, 1.0)
        turn = uni & ~stopped & (speed > 0.0) & outside.any(axis=1)
        if lag > 0.0 and turn.any():
            bear = wrap_pi(np.arctan2(dy, dx) - psi[:, None])
            theta = omega_sat * lag
            theta_max = p.omega_max_rad_s * lag
            rotated = np.zeros(n, dtype=bool)
            for _ in range(BARRIER_PASSES):
                excess = np.where(outside, s_cmd[:, None] * np.cos(theta[:, None] - bear)
                                  - allowed, -np.inf)
                k = np.argmax(excess, axis=1)
                fix = turn & (take(excess, k) > 0.0)
                if not fix.any():
                    break
                rho = laws.HALF_PI - np.arcsin(np.minimum(take(allowed, k) / s_div, 1.0))
                b = take(bear, k)
                edge = np.where(wrap_pi(theta - b) >= 0.0, b + rho, b - rho)
                theta = np.where(fix, np.clip(wrap_pi(edge), -theta_max, theta_max), theta)
                rotated |= fix
            omega_sat = np.where(rotated, theta / lag, omega_sat)
        direction = psi + omega_sat * lag
        ux = np.where(uni, np.cos(direction), vx / s_div)
        uy = np.where(uni, np.sin(direction), vy / s_div)
        a = (ux[:, None] * dx + uy[:, None] * dy) / dd
        closing = s_cmd[:, None] * a
        binds = outside & (closing > allowed)
        if binds.any():
            ratio = np.where(binds, allowed / np.where(binds, closing, 1.0), 1.0)
            scale = np.where(stopped, 1.0, ratio.min(axis=1))
            speed = speed * scale
            vx = vx * scale
            vy = vy * scale
    command_ok = ~stopped & np.isfinite(vx) & np.isfinite(vy) & np.isfinite(omega_sat)
    vx = np.where(command_ok, vx, 0.0)
    vy = np.where(command_ok, vy, 0.0)
    omega_sat = np.where(command_ok, omega_sat, 0.0)
    speed = np.where(command_ok, speed, 0.0)  # keeps NaN out, unlike a product

    stop = np.zeros(n, dtype=np.int8)  # StopReason.NONE
    stop[mode == _ARRIVED] = StopReason.ARRIVED
    stop[mode == _BLOCKED] = np.where(blocked, StopReason.TARGET_BLOCKED,
                                      StopReason.NO_PROGRESS)[mode == _BLOCKED]
    stop = np.where(latched, state.stop, stop)
    stop[~finite] = StopReason.INVALID_STATE

    # The reference advances only for vehicles that are flying.
    advance = finite & ~latched & (mode != _ARRIVED) & (mode != _BLOCKED)
    s_next = np.where(advance, np.minimum(s + v_r * dt_s, reference.length_m), s)

    keep = ~finite  # a bad sample changes nothing
    next_state = GuidanceState(
        mode=np.where(keep, state.mode, mode).astype(np.int8),
        side=np.where(keep, state.side, side).astype(np.int8),
        governing=np.where(keep, state.governing, governing),
        s_m=s_next,
        episodes=np.where(keep, state.episodes, episodes),
        stop=stop,
        best_to_go_m=np.where(advance, best_to_go, state.best_to_go_m),
        stalled_s=np.where(advance, stalled_s, state.stalled_s),
    )
    command = Command(vx, vy, speed, omega_sat, next_state.mode.copy())
    g_ok = g_valid & finite
    d_rate = laws.obstacle_distance_rate(vx_in, vy_in, dx_g, dy_g, d_g)
    # One stacked clean-up instead of one per field: the per-call cost dominates at N = 1.
    raw = np.empty((14, n))
    raw[0], raw[1], raw[2], raw[3], raw[4], raw[5], raw[6] = (
        e1, e2, e3, lead, v_r, omega_r, omega_track  # need a finite vehicle state
    )
    raw[7], raw[8], raw[9], raw[10] = d_g, d_rate, r_g, alpha_g  # need an obstacle too
    raw[11] = side_f * beta_g + (side == 0) * beta_g
    raw[12] = is_avoid * e
    raw[13] = is_avoid * omega_avoid
    mask = np.empty((14, n), dtype=bool)
    mask[:7] = finite
    mask[7:] = g_ok
    clean = np.where(mask & np.isfinite(raw), raw, 0.0)
    diagnostics = Diagnostics(
        e1_m=clean[0],
        e2_m=clean[1],
        e3_rad=clean[2],
        lead_m=clean[3],
        v_r_mps=clean[4],
        omega_r_rad_s=clean[5],
        d_m=clean[7],
        d_rate_mps=clean[8],
        r_m=clean[9],
        alpha_rad=clean[10],
        beta_rad=clean[11],
        e_rad=clean[12],
        obstacle_valid=g_ok,
        omega_tracking_rad_s=clean[6],
        omega_avoid_rad_s=clean[13],
        avoid_law=use_avoid & finite,
        saturated=saturated & command_ok,
    )
    return next_state, command, diagnostics
