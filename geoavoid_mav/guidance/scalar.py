"""The movement strategy for one vehicle in plain floats (the N = 1 path of guidance_step).

The same steps, in the same order, as the batch path of
:func:`geoavoid_mav.guidance.strategy.guidance_step` (read its module docstring for the
rules: Eq. 7-8 tracking, Eq. 10-30 obstacle geometry and avoidance, Eq. 31-33 strategy,
docs/guidance.md), each equation taken from :mod:`geoavoid_mav.guidance.laws` with the
:data:`~geoavoid_mav.guidance.laws.SCALAR_OPS` backend, and a Python loop over the M
obstacles instead of (1, M) arrays. At N = 1 the per-call overhead of tiny numpy arrays cost
more than the arithmetic (bench/README.md); this path avoids it. tests/test_guidance_scalar.py
holds the two paths to the same commands, modes, sides, episodes and diagnostics.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from geoavoid_mav.frames import wrap_pi
from geoavoid_mav.guidance import laws
from geoavoid_mav.guidance.params import (
    BARRIER_PASSES,
    ESCAPE_PASSES,
    MERGE_PASSES,
    GuidanceParams,
)
from geoavoid_mav.guidance.types import (
    Command,
    Diagnostics,
    GuidanceState,
    Mode,
    Obstacles,
    Reference,
    StopReason,
    VehicleState,
)

_S = laws.SCALAR_OPS
_TRACK = int(Mode.TRACK)
_AVOID = int(Mode.AVOID)
_ESCAPE = int(Mode.ESCAPE)
_APPROACH = int(Mode.APPROACH)
_ARRIVED = int(Mode.ARRIVED)
_BLOCKED = int(Mode.BLOCKED)
_STOP_ARRIVED = int(StopReason.ARRIVED)
_STOP_BLOCKED = int(StopReason.TARGET_BLOCKED)
_STOP_INVALID = int(StopReason.INVALID_STATE)
_STOP_NO_PROGRESS = int(StopReason.NO_PROGRESS)
_INF = math.inf
_isfinite = math.isfinite
_hypot = math.hypot
_atan2 = math.atan2


def _as_float(value: object) -> float:
    """A path sample's field as a float (ReferencePath gives floats for a float arc length)."""
    if type(value) is float:
        return value
    return float(np.asarray(value, dtype=np.float64).reshape(-1)[0])


def step_one(
    state: GuidanceState,
    vehicle: VehicleState,
    obstacles: Obstacles,
    reference: Reference,
    target_xy_m: ArrayLike,
    params: GuidanceParams,
    dt_s: float,
) -> tuple[GuidanceState, Command, Diagnostics]:
    """guidance_step for N = 1 (the caller has checked dt_s and N); same arguments/returns."""
    p = params
    target = np.asarray(target_xy_m, dtype=np.float64).reshape(-1).tolist()
    tx_in, ty_in = target[0], target[1]
    x_in = float(vehicle.x_m[0])
    y_in = float(vehicle.y_m[0])
    psi_in = float(vehicle.psi_rad[0])
    vx_raw = float(vehicle.vx_mps[0])
    vy_raw = float(vehicle.vy_mps[0])
    finite = (
        _isfinite(x_in) and _isfinite(y_in) and _isfinite(psi_in) and _isfinite(tx_in)
        and _isfinite(ty_in)
    )
    # Zeros where the state is not finite, so no NaN propagates (as the batch path).
    if finite:
        x, y, psi, tx, ty = x_in, y_in, psi_in, tx_in, ty_in
    else:
        x = y = psi = tx = ty = 0.0
    vx_in = vx_raw if _isfinite(vx_raw) else 0.0
    vy_in = vy_raw if _isfinite(vy_raw) else 0.0
    state_mode = int(state.mode[0])
    state_side = int(state.side[0])
    state_gov = int(state.governing[0])
    state_episodes = int(state.episodes[0])
    state_stop = int(state.stop[0])

    # Reference point and its time-scaling (Eq. 6).
    s = float(state.s_m[0])
    ref = reference.sample(s)  # type: ignore[arg-type]
    x_r = _as_float(ref.x_m)
    y_r = _as_float(ref.y_m)
    psi_r = _as_float(ref.psi_rad)
    kappa = _as_float(ref.curvature_1_m)
    lead = (x_r - x) * math.cos(psi_r) + (y_r - y) * math.sin(psi_r)
    if math.isinf(p.lead_max_m):
        scale = 1.0
    else:
        scale = min(max((p.lead_max_m - lead) / p.lead_ramp_m, p.lead_min_rate), 1.0)
    # A batch reference may carry length_m as a (1,) array; this path works in floats.
    length_m = _as_float(reference.length_m)
    remaining = length_m - s
    v_r = (p.v_ref_mps * scale) * (remaining > 0.0)
    omega_r = kappa * v_r

    # Tracking law (Eq. 7-8).
    e1, e2, e3 = laws.tracking_errors(x, y, psi, x_r, y_r, psi_r, ops=_S)
    v_m, omega_track = laws.tracking_law(e1, e2, e3, v_r, omega_r, p.k1, p.k2, p.k3, ops=_S)
    v_m = min(max(v_m, 0.0), p.v_max_mps)

    # Obstacle geometry (Eq. 10-18), one entry per obstacle.
    ox_l = obstacles.x_m[0].tolist()
    oy_l = obstacles.y_m[0].tolist()
    rob_l = obstacles.radius_m[0].tolist()
    valid_l = obstacles.valid[0].tolist()
    m = len(ox_l)
    OX: list[float] = []
    OY: list[float] = []
    DX: list[float] = []
    DY: list[float] = []
    D: list[float] = []
    R: list[float] = []
    SENSED: list[bool] = []
    j_act, act_best = 0, _INF
    j_in, in_best = 0, _INF
    # The safety layer can bind only within this clearance (laws.barrier_approach_limit is at
    # least rate (h - tau |v|) and no command is faster than v_max): the obstacles it checks.
    rate = p.barrier_rate_per_s
    h_cut = (p.v_max_mps / rate + p.barrier_lag_s * _hypot(vx_in, vy_in)) if rate > 0.0 \
        else -_INF
    NEAR: list[int] = []
    # Once escaping, escape to escape_exit_m of clearance (re-entry hysteresis).
    exit_m = p.escape_exit_m if state_mode == _ESCAPE else 0.0
    # R = R_ob + R_safe (Eq. 12): the same sum for every obstacle.
    r_safe = laws.risk_radius(0.0, p.r_mc_m, p.r_safe_margin_m, ops=_S)
    d_detect, d_active, d_clear = p.d_detect_m, p.d_active_m, p.d_active_clear_m
    for j in range(m):
        ob_x, ob_y, ob_r = ox_l[j], oy_l[j], rob_l[j]
        ok = valid_l[j] and _isfinite(ob_x) and _isfinite(ob_y) and _isfinite(ob_r) and ob_r >= 0.0
        if not ok:
            ob_x = ob_y = ob_r = 0.0
        dx = ob_x - x
        dy = ob_y - y
        d = _hypot(dx, dy)
        sensed = ok and d <= d_detect
        r = ob_r + r_safe
        clearance = d - r
        if sensed:
            # argmin semantics: the first of equal clearances wins. The cone of Eq. (15)-(17)
            # is needed only within D_active (Eq. 23), of a candidate for governing.
            d_act = max(d_active, r + d_clear)
            if clearance < act_best and d <= d_act and laws.avoidance_active(
                laws.detection_angle(psi, _atan2(dy, dx), ops=_S),
                laws.tangent_angle(r, d, ops=_S), d, d_act, ops=_S
            ):
                j_act, act_best = j, clearance
            if clearance <= exit_m and clearance < in_best:
                j_in, in_best = j, clearance
            # Only circles the vehicle is outside of: inside one it ESCAPEs, and a speed cut
            # could only stop its way out.
            if 0.0 < clearance < h_cut:
                NEAR.append(j)
        OX.append(ob_x)
        OY.append(ob_y)
        DX.append(dx)
        DY.append(dy)
        D.append(d)
        R.append(r)
        SENSED.append(sensed)

    def cluster(g: int) -> tuple[float, float, float]:
        """Centre and radius of obstacle g's risk circle merged with its close neighbours."""
        cx = x + DX[g]
        cy = y + DY[g]
        cr = R[g]
        if m > 1:
            others = [SENSED[k] and k != g for k in range(m)]
            passes = min(m - 1, MERGE_PASSES)
            cx, cy, cr = laws.merge_circles_one(cx, cy, cr, OX, OY, R, others, p.merge_gap_m,
                                                passes)
        return cx, cy, cr

    mode = _TRACK
    side = state_side
    governing = -1
    episodes = state_episodes
    new_episode = escaping = blocked = False
    if m > 0:
        any_active = act_best < _INF
        was_avoid = (state_mode in (_AVOID, _ESCAPE)) and state_gov >= 0
        g_prev = min(max(state_gov, 0), m - 1)
        same = prev_done = False
        if was_avoid:
            pcx, pcy, pcr = cluster(g_prev)
            # The episode's cluster is behind (Definition 5 with hysteresis) or far away.
            prev_done = (
                not SENSED[g_prev]
                or abs(laws.detection_angle(psi, _atan2(pcy - y, pcx - x), ops=_S))
                > laws.HALF_PI + p.avoid_exit_angle_rad
                or D[g_prev] > max(p.d_active_m, R[g_prev] + p.d_active_clear_m)
                + p.avoid_exit_hysteresis_m
            )
            # An active obstacle of the episode's own cluster does not start a new episode.
            same = _hypot(OX[j_act] - pcx, OY[j_act] - pcy) + R[j_act] <= pcr + 1e-9
        new_episode = any_active and not same
        continuing = was_avoid and (not prev_done or (any_active and same))
        governing = j_act if new_episode else (g_prev if continuing else -1)
        if new_episode:
            # Definition 4 on the cluster's circle: alpha >= 0 -> LEFT.
            ncx, ncy, _ = cluster(j_act)
            alpha_new = laws.detection_angle(psi, _atan2(ncy - y, ncx - x), ops=_S)
            side = laws.side_from_alpha(alpha_new, ops=_S)
        if governing >= 0:
            mode = _AVOID
        escaping = in_best < _INF
        for k in range(m):
            if (
                SENSED[k]
                and (D[k] <= p.d_active_m or remaining <= 0.0)
                and _hypot(OX[k] - tx, OY[k] - ty) <= R[k]
            ):
                blocked = True
                break

    dist_t = _hypot(tx - x, ty - y)
    # Progress (the stall and no-progress rules): the distance still to go along the path.
    to_go = max(remaining, 0.0) + _hypot(x_r - x, y_r - y)
    state_best = float(state.best_to_go_m[0])
    state_stalled = float(state.stalled_s[0])
    improved = to_go < state_best - p.progress_step_m
    best_to_go = to_go if improved else state_best
    stalled_s = 0.0 if improved else state_stalled + dt_s
    approach = (
        (dist_t <= p.final_approach_m and remaining <= p.final_approach_m)
        or remaining <= 0.0 or stalled_s >= p.approach_after_s
    )
    if approach:
        # Only the final approach needs the segment test (docs/guidance.md).
        for k in range(m):
            if SENSED[k] and not laws.segment_clear(x, y, tx, ty, OX[k], OY[k], R[k], ops=_S):
                approach = False
                break
    arrived = approach and dist_t <= p.arrive_tol_m
    if approach:
        mode = _APPROACH
    if arrived:
        mode = _ARRIVED
    no_progress = stalled_s >= p.no_progress_s and not blocked
    if (blocked or no_progress) and not arrived:
        mode = _BLOCKED
    if escaping:
        mode = _ESCAPE
    latched = state_mode in (_ARRIVED, _BLOCKED)
    if latched:
        mode = state_mode
    # ESCAPE keeps the episode's governing obstacle and side when it escapes that obstacle.
    in_episode = mode == _AVOID or (mode == _ESCAPE and governing == j_in and governing >= 0)
    if not in_episode:
        governing = -1
        side = 0
    if new_episode and mode == _AVOID:
        episodes += 1

    # Governing-obstacle quantities (ESCAPE: the circle being escaped).
    g_valid = m > 0 and (mode in (_AVOID, _ESCAPE))
    squeezed = False
    if g_valid:
        g = j_in if mode == _ESCAPE else max(governing, 0)
        if m > 1:
            # The governing obstacle stands for its cluster (docs/guidance.md).
            cx, cy, r_g = cluster(g)
            dx_g = cx - x
            dy_g = cy - y
            d_g = _hypot(dx_g, dy_g)
            alpha_g = laws.detection_angle(psi, _atan2(dy_g, dx_g), ops=_S)
            beta_g = laws.tangent_angle(r_g, d_g, ops=_S)
            # Inside the merged circle (between two close obstacles): escape it.
            if mode == _AVOID and d_g <= r_g:
                mode = _ESCAPE
                squeezed = True
        else:
            dx_g, dy_g, r_g, d_g = DX[g], DY[g], R[g], D[g]
            alpha_g = laws.detection_angle(psi, _atan2(dy_g, dx_g), ops=_S)
            beta_g = laws.tangent_angle(r_g, d_g, ops=_S)
    else:
        d_g = r_g = alpha_g = beta_g = dx_g = dy_g = 0.0
    e = laws.avoidance_error(side, beta_g, alpha_g, ops=_S)
    is_avoid = mode == _AVOID
    if is_avoid:
        v_m = max(v_m, p.avoid_min_speed_mps)
    omega_avoid = laws.avoidance_law(v_m, e, d_g, r_g, p.k_avoid, dt_s, ops=_S)
    side_f = float(side)
    use_avoid = is_avoid and side_f * omega_avoid > side_f * omega_track

    # Commands per mode.
    omega = omega_avoid if use_avoid else omega_track
    speed = v_m
    unicycle = mode <= _AVOID
    vx = (v_m * math.cos(psi)) * unicycle
    vy = (v_m * math.sin(psi)) * unicycle
    if mode == _ESCAPE:
        # Away from the centre; at the centre itself, back out along the reverse heading.
        away_x = -dx_g if d_g > 0.0 else -math.cos(psi)
        away_y = -dy_g if d_g > 0.0 else -math.sin(psi)
        # Away from every circle within escape_near_m, weighted by how near, the part toward
        # any of them projected off (as the batch path).
        near = [k for k in range(m)
                if SENSED[k] and D[k] > 0.0 and D[k] - R[k] < p.escape_near_m]
        if near and not squeezed:
            out = {k: (-DX[k] / D[k], -DY[k] / D[k]) for k in near}
            ux = uy = 0.0
            for k in near:
                w = p.escape_near_m - (D[k] - R[k])
                ux += w * out[k][0]
                uy += w * out[k][1]
            for _ in range(min(m, ESCAPE_PASSES)):
                best, best_k = -_INF, -1
                for k in near:
                    toward = -(ux * out[k][0] + uy * out[k][1])
                    if toward > best:  # the first of equal values, as np.argmax
                        best, best_k = toward, k
                if best > 0.0:
                    ux += best * out[best_k][0]
                    uy += best * out[best_k][1]
            if _hypot(ux, uy) <= 1e-6:
                # Between two circles (nothing left): slide sideways, the way the nose points.
                ox_in, oy_in = (-DX[j_in] / D[j_in], -DY[j_in] / D[j_in]) if D[j_in] > 0.0 \
                    else (0.0, 0.0)
                px, py = -oy_in, ox_in
                turn_side = 1.0 if px * math.cos(psi) + py * math.sin(psi) >= 0.0 else -1.0
                ux, uy = turn_side * px, turn_side * py
            away_x, away_y = ux, uy
        norm = _hypot(away_x, away_y)
        if not norm > 0.0:
            norm = 1.0
        v_esc = min(p.escape_speed_mps, p.v_max_mps)
        vx = v_esc * away_x / norm
        vy = v_esc * away_y / norm
        # The heading error as atan2(h x a, h . a), as the batch path (+pi at the centre).
        c_psi, s_psi = math.cos(psi), math.sin(psi)
        omega = p.k_avoid * _atan2(c_psi * away_y - s_psi * away_x,
                                   c_psi * away_x + s_psi * away_y)
        speed = v_esc
    elif mode == _APPROACH:
        ax = p.k_pos_per_s * (tx - x)
        ay = p.k_pos_per_s * (ty - y)
        a_norm = _hypot(ax, ay)
        v_cap = min(p.v_ref_mps, p.v_max_mps)
        shrink = v_cap / max(a_norm, 1e-300) if a_norm > v_cap else 1.0
        vx = ax * shrink
        vy = ay * shrink
        omega = 0.0
        speed = a_norm * shrink

    stopped = mode in (_ARRIVED, _BLOCKED) or not finite
    omega_sat = min(max(omega, -p.omega_max_rad_s), p.omega_max_rad_s)
    saturated = omega_sat != omega
    if NEAR and not stopped:
        # Of those, the ones this command's speed can violate (the bound is at least
        # rate (h - tau |v|) and no direction closes faster than the speed).
        uni = mode <= _AVOID
        s_cmd = speed if uni else _hypot(vx, vy)
        h_cut = s_cmd / rate + p.barrier_lag_s * _hypot(vx_in, vy_in)
        NEAR = [k for k in NEAR if D[k] - R[k] < h_cut] if s_cmd > 0.0 else []
    if NEAR and not stopped:
        # The safety layer, last (docs/guidance.md): per near risk circle, the commanded speed
        # toward it may not exceed max(laws.barrier_approach_limit, 0), evaluated on the
        # velocity the service will command (TRACK/AVOID: speed along psi + omega tau, its
        # lead). Where it is exceeded, first the lead is turned out of the circle it exceeds
        # most (at most BARRIER_PASSES: turning into a circle is limited to the rate its
        # clearance allows, riding it at h = 0 gives omega = v / ||D_t||), then the speed is
        # cut for what is left. The bound is computed only where the command closes.
        lag = p.barrier_lag_s
        if uni:
            direction = psi + omega_sat * lag
            ux, uy = math.cos(direction), math.sin(direction)
        else:
            ux, uy = vx / s_cmd, vy / s_cmd
        ALLOW: dict[int, float] = {}
        violated = False
        for k in NEAR:
            a = (ux * DX[k] + uy * DY[k]) / D[k]
            if a > 0.0:
                allowed = max(laws.barrier_approach_limit(vx_in, vy_in, DX[k], DY[k], D[k],
                                                          R[k], rate, lag, ops=_S), 0.0)
                ALLOW[k] = allowed
                if s_cmd * a > allowed:
                    violated = True
        if violated:
            if uni and lag > 0.0:
                for k in NEAR:
                    if k not in ALLOW:
                        ALLOW[k] = max(laws.barrier_approach_limit(
                            vx_in, vy_in, DX[k], DY[k], D[k], R[k], rate, lag, ops=_S), 0.0)
                BEAR = [wrap_pi(_atan2(DY[k], DX[k]) - psi) for k in NEAR]
                theta = omega_sat * lag
                theta_max = p.omega_max_rad_s * lag
                rotated = False
                for _ in range(BARRIER_PASSES):
                    worst, w = 0.0, -1
                    for i, k in enumerate(NEAR):
                        excess = s_cmd * math.cos(theta - BEAR[i]) - ALLOW[k]
                        if excess > worst:  # the first of equal values, as np.argmax
                            worst, w = excess, i
                    if w < 0:
                        break
                    rho = laws.HALF_PI - math.asin(min(ALLOW[NEAR[w]] / s_cmd, 1.0))
                    b = BEAR[w]
                    edge = b + rho if wrap_pi(theta - b) >= 0.0 else b - rho
                    theta = min(max(wrap_pi(edge), -theta_max), theta_max)
                    rotated = True
                if rotated:
                    omega_sat = theta / lag
                    direction = psi + omega_sat * lag
                    ux, uy = math.cos(direction), math.sin(direction)
            scale = 1.0
            for k in NEAR:
                a = (ux * DX[k] + uy * DY[k]) / D[k]
                if a > 0.0:
                    closing = s_cmd * a
                    allowed = ALLOW[k]
                    if closing > allowed:
                        scale = min(scale, allowed / closing)
            if scale < 1.0:
                speed *= scale
                vx *= scale
                vy *= scale
    command_ok = not stopped and _isfinite(vx) and _isfinite(vy) and _isfinite(omega_sat)
    if not command_ok:
        vx = vy = omega_sat = speed = 0.0

    stop = 0  # StopReason.NONE
    if mode == _ARRIVED:
        stop = _STOP_ARRIVED
    elif mode == _BLOCKED:
        stop = _STOP_BLOCKED if blocked else _STOP_NO_PROGRESS
    if latched:
        stop = state_stop
    if not finite:
        stop = _STOP_INVALID

    # The reference advances only for vehicles that are flying.
    advance = finite and not latched and mode not in (_ARRIVED, _BLOCKED)
    s_next = min(s + v_r * dt_s, length_m) if advance else s

    g_ok = g_valid and finite
    d_rate = laws.obstacle_distance_rate(vx_in, vy_in, dx_g, dy_g, d_g, ops=_S)
    raw = (
        (e1, finite), (e2, finite), (e3, finite), (lead, finite), (v_r, finite),
        (omega_r, finite), (omega_track, finite), (d_g, g_ok), (d_rate, g_ok), (r_g, g_ok),
        (alpha_g, g_ok), (side_f * beta_g + (side == 0) * beta_g, g_ok),
        (is_avoid * e, g_ok), (is_avoid * omega_avoid, g_ok),
    )
    if not finite:  # a bad sample changes nothing
        mode, side, governing, episodes = state_mode, state_side, state_gov, state_episodes
    # One array per dtype, the fields are views of it: array creation dominates at N = 1.
    if not advance:
        best_to_go, stalled_s = state_best, state_stalled
    floats = np.array(
        [vx, vy, speed, omega_sat, s_next, best_to_go, stalled_s]
        + [v if (use and _isfinite(v)) else 0.0 for v, use in raw]
    )
    f = [floats[i:i + 1] for i in range(5)] + [floats[i:i + 1] for i in range(7, 21)]
    small = np.array([mode, side, stop, mode], dtype=np.int8)
    big = np.array([governing, episodes], dtype=np.int64)
    flags = np.array([g_ok, use_avoid and finite, saturated and command_ok], dtype=bool)
    next_state = GuidanceState(
        mode=small[0:1], side=small[1:2], governing=big[0:1], s_m=f[4], episodes=big[1:2],
        stop=small[2:3], best_to_go_m=floats[5:6], stalled_s=floats[6:7],
    )
    command = Command(f[0], f[1], f[2], f[3], small[3:4])
    diagnostics = Diagnostics(
        e1_m=f[5],
        e2_m=f[6],
        e3_rad=f[7],
        lead_m=f[8],
        v_r_mps=f[9],
        omega_r_rad_s=f[10],
        d_m=f[12],
        d_rate_mps=f[13],
        r_m=f[14],
        alpha_rad=f[15],
        beta_rad=f[16],
        e_rad=f[17],
        obstacle_valid=flags[0:1],
        omega_tracking_rad_s=f[11],
        omega_avoid_rad_s=f[18],
        avoid_law=flags[1:2],
        saturated=flags[2:3],
    )
    return next_state, command, diagnostics
