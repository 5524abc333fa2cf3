"""The paper's equations, one function each, in the paper's frame (ENU, psi CCW from east).

Every function is written once against an :class:`~geoavoid_mav.util.ops.Ops` backend
(the keyword ``ops``; the same backends as the SITL's equations):

- :data:`NUMPY_OPS` (the default): the arguments are arrays (or anything ``np.asarray``
  takes) and broadcast: vehicle quantities have shape (N,), obstacle quantities (N, M); pass
  vehicle arrays as ``x[:, None]`` against obstacle arrays. This is the batch path.
- :data:`SCALAR_OPS`: the arguments are Python floats and the result is a float (or bool /
  int): the single-vehicle path of :mod:`geoavoid_mav.guidance.scalar`, free of the per-call
  overhead of tiny numpy arrays (about 11x at N = 1, bench/README.md). A test holds the two
  backends to the same numbers.

Angles are radians, wrapped to (-pi, pi] with :func:`geoavoid_mav.frames.wrap_pi` where the
paper takes a difference of headings. No function divides by a quantity that can be zero.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from geoavoid_mav.frames import wrap_pi
from geoavoid_mav.util.ops import NUMPY_OPS, SCALAR_OPS, Ops

Array = NDArray[np.float64]

HALF_PI = 0.5 * np.pi


def tracking_errors(
    x_m: ArrayLike,
    y_m: ArrayLike,
    psi_rad: ArrayLike,
    x_r_m: ArrayLike,
    y_r_m: ArrayLike,
    psi_r_rad: ArrayLike,
    *,
    ops: Ops = NUMPY_OPS,
) -> tuple[Array, Array, Array]:
    """Eq. (7): the reference point's position error rotated into the vehicle's heading frame.

    e1 is along the vehicle's heading, e2 to its left, e3 = psi_r - psi_m wrapped to (-pi, pi].
    """
    o = ops
    psi = o.asarray(psi_rad)
    dx = o.sub(x_r_m, x_m)
    dy = o.sub(y_r_m, y_m)
    c = o.cos(psi)
    s = o.sin(psi)
    return c * dx + s * dy, c * dy - s * dx, wrap_pi(o.sub(psi_r_rad, psi))


def tracking_law(
    e1: ArrayLike,
    e2: ArrayLike,
    e3: ArrayLike,
    v_r_mps: ArrayLike,
    omega_r_rad_s: ArrayLike,
    k1: float,
    k2: float,
    k3: float,
    *,
    ops: Ops = NUMPY_OPS,
) -> tuple[Array, Array]:
    """Eq. (8) (Theorem 1): v_m = v_r cos e3 + k1 e1, omega = omega_r + v_r e2/k2 + k3 sin e3/k2.

    With these, dV0/dt = -k1 e1^2 - k3 sin^2 e3 <= 0 for V0 = e1^2/2 + e2^2/2 + k2 (1 - cos e3).
    """
    o = ops
    v_r = o.asarray(v_r_mps)
    v_m = v_r * o.cos(e3) + k1 * o.asarray(e1)
    omega = o.asarray(omega_r_rad_s) + (v_r / k2) * o.asarray(e2) + (k3 / k2) * o.sin(e3)
    return v_m, omega


def lyapunov_v0(e1: ArrayLike, e2: ArrayLike, e3: ArrayLike, k2: float) -> Array:
    """Theorem 1's V0 = e1^2/2 + e2^2/2 + k2 (1 - cos e3)."""
    return 0.5 * np.square(e1) + 0.5 * np.square(e2) + k2 * (1.0 - np.cos(e3))


def obstacle_distance(
    x_m: ArrayLike, y_m: ArrayLike, x_o_m: ArrayLike, y_o_m: ArrayLike, *,
    ops: Ops = NUMPY_OPS,
) -> Array:
    """Eq. (10): ||D_t|| = ||MO||, vehicle centre to obstacle centre."""
    return ops.hypot(ops.sub(x_o_m, x_m), ops.sub(y_o_m, y_m))


def obstacle_distance_rate(
    vx_mps: ArrayLike, vy_mps: ArrayLike, dx_m: ArrayLike, dy_m: ArrayLike, d_m: ArrayLike,
    *, ops: Ops = NUMPY_OPS,
) -> Array:
    """Eq. (11): d||D_t||/dt = -(x_m' (x_o - x_m) + y_m' (y_o - y_m)) / ||D_t||.

    (dx_m, dy_m) = O - M. At ||D_t|| = 0 the rate is undefined; 0 is returned there.
    """
    o = ops
    d = o.asarray(d_m)
    dot = o.mul(vx_mps, dx_m) + o.mul(vy_mps, dy_m)
    return o.where(d > 0.0, -dot / o.where(d > 0.0, d, 1.0), 0.0)


def risk_radius(
    r_ob_m: ArrayLike, r_mc_m: float, margin_m: float, *, ops: Ops = NUMPY_OPS
) -> Array:
    """Eq. (12)-(13): R = R_safe + R_ob with R_safe = R_mc + margin >= R_mc."""
    return ops.asarray(r_ob_m) + (r_mc_m + max(margin_m, 0.0))


def tangent_angle(r_m: ArrayLike, d_m: ArrayLike, *, ops: Ops = NUMPY_OPS) -> Array:
    """Eq. (15): beta+ = asin(R / ||D_t||) in [0, pi/2]; beta- = -beta+.

    Inside the risk circle (||D_t|| <= R) the tangent does not exist; pi/2 is returned, so the
    cone test of Eq. (22) (which needs beta+ < pi/2) is false there.
    """
    o = ops
    d = o.asarray(d_m)
    outside = d > r_m
    ratio = o.div(r_m, o.where(outside, d, 1.0))
    return o.where(outside, o.asin(o.minimum(o.maximum(ratio, 0.0), 1.0)), HALF_PI)


def los_angle(
    x_m: ArrayLike, y_m: ArrayLike, x_o_m: ArrayLike, y_o_m: ArrayLike, *,
    ops: Ops = NUMPY_OPS,
) -> Array:
    """Eq. (18): psi_mo, the direction of MO, with the quadrant-correct atan2, in (-pi, pi]."""
    return ops.atan2(ops.sub(y_o_m, y_m), ops.sub(x_o_m, x_m))


def detection_angle(
    psi_m_rad: ArrayLike, psi_mo_rad: ArrayLike, *, ops: Ops = NUMPY_OPS
) -> Array:
    """Eq. (17): alpha = psi_m - psi_mo, the angle from D_t to v_m, wrapped to (-pi, pi]."""
    return wrap_pi(ops.sub(psi_m_rad, psi_mo_rad))


def in_collision_cone(
    alpha_rad: ArrayLike, beta_plus_rad: ArrayLike, *, ops: Ops = NUMPY_OPS
) -> NDArray[np.bool_]:
    """Eq. (16)/(22): 0 <= alpha < beta+ or beta- < alpha < 0, i.e. |alpha| < beta+ < pi/2."""
    beta = ops.asarray(beta_plus_rad)
    return (ops.abs(alpha_rad) < beta) & (beta < HALF_PI)


def avoidance_active(
    alpha_rad: ArrayLike, beta_plus_rad: ArrayLike, d_m: ArrayLike, d_active_m: float, *,
    ops: Ops = NUMPY_OPS,
) -> NDArray[np.bool_]:
    """Eq. (22) and (23): the heading is inside the collision cone and ||D_t|| <= D_active."""
    return in_collision_cone(alpha_rad, beta_plus_rad, ops=ops) & (
        ops.asarray(d_m) <= d_active_m
    )


def avoidance_completed(alpha_rad: ArrayLike, *, ops: Ops = NUMPY_OPS) -> NDArray[np.bool_]:
    """Definition 5, Eq. (19)-(20): the projection of D_t on v_m is negative, cos(alpha) < 0."""
    return ops.cos(alpha_rad) < 0.0


def outside_cone(
    alpha_rad: ArrayLike, beta_plus_rad: ArrayLike, *, ops: Ops = NUMPY_OPS
) -> NDArray[np.bool_]:
    """Remark 1, Eq. (21): beta+ <= alpha < pi/2 or -pi/2 < alpha <= beta-."""
    a = ops.abs(alpha_rad)
    return (a >= beta_plus_rad) & (a < HALF_PI)


def side_from_alpha(alpha_rad: ArrayLike, *, ops: Ops = NUMPY_OPS) -> NDArray[np.int8]:
    """Definition 4: alpha >= 0 -> LEFT (+1, alpha tracks beta+), alpha < 0 -> RIGHT (-1)."""
    return ops.int8(ops.where(ops.asarray(alpha_rad) >= 0.0, 1, -1))


def avoidance_error(
    side: ArrayLike, beta_plus_rad: ArrayLike, alpha_rad: ArrayLike, *,
    ops: Ops = NUMPY_OPS,
) -> Array:
    """Eq. (24): e = beta(+/-) - alpha, with beta(side) = side * beta+ (side = +1 or -1)."""
    return ops.mul(side, beta_plus_rad) - ops.asarray(alpha_rad)


def avoidance_denominator(
    d_m: ArrayLike, r_m: ArrayLike, k_avoid: float, dt_s: float, *, ops: Ops = NUMPY_OPS
) -> Array:
    """||D_t|| cos(beta) = sqrt(D^2 - R^2) of Eq. (30), bounded below by k dt.

    With omega = omega_avoid the error obeys de/dt = -k e / sqrt(D^2 - R^2) (Eq. 29-30); a
    controller sampled every dt makes e(n+1) = (1 - k dt / sqrt(D^2 - R^2)) e(n), unstable once
    sqrt(D^2 - R^2) < k dt / 2 (docs/guidance.md). The bound k dt makes the step dead-beat at worst
    (e(n+1) = 0) instead of divergent, and keeps the denominator away from zero at the tangent.
    """
    o = ops
    gap = o.maximum(o.mul(d_m, d_m) - o.mul(r_m, r_m), 0.0)
    return o.maximum(o.sqrt(gap), k_avoid * dt_s)


def avoidance_law(
    v_m_mps: ArrayLike,
    e_rad: ArrayLike,
    d_m: ArrayLike,
    r_m: ArrayLike,
    k_avoid: float,
    dt_s: float,
    *,
    ops: Ops = NUMPY_OPS,
) -> Array:
    """Eq. (30) (Theorem 2): omega_avoid = (v_m sin e + k e) / (||D_t|| cos beta).

    The denominator is regularised by :func:`avoidance_denominator`; the caller saturates.
    """
    o = ops
    e = o.asarray(e_rad)
    num = o.mul(v_m_mps, o.sin(e)) + k_avoid * e
    return num / avoidance_denominator(d_m, r_m, k_avoid, dt_s, ops=o)


def circle_touches(
    d_m: ArrayLike, cr_m: ArrayLike, r_m: ArrayLike, gap_m: float
) -> NDArray[np.bool_]:
    """Paper-notes 4: the risk circle (distance d from the merged circle's centre, radius r)
    comes within gap_m of the merged circle (radius cr) and reaches out of it (floats or
    arrays)."""
    return (d_m < cr_m + r_m + gap_m) & (d_m + r_m > cr_m + 1e-9)


def enclosing_circle(
    d_k_m: ArrayLike, cr_m: ArrayLike, r_k_m: ArrayLike, *, ops: Ops = NUMPY_OPS
) -> tuple[Array, Array]:
    """The smallest circle holding the merged circle (radius cr) and a risk circle (r_k at
    distance d_k): radius (d_k + cr + r_k) / 2, or r_k when that one holds the other; and the
    fraction of the way towards the risk circle's centre the merged centre moves."""
    o = ops
    encloses = r_k_m >= d_k_m + cr_m
    r_new = o.where(encloses, r_k_m, 0.5 * (d_k_m + cr_m + r_k_m))
    shift = o.where(encloses, 1.0, (r_new - cr_m) / o.where(d_k_m > 0.0, d_k_m, 1.0))
    return r_new, shift


def merge_circles(
    cx_m: Array,
    cy_m: Array,
    cr_m: Array,
    x_o_m: Array,
    y_o_m: Array,
    r_m: Array,
    candidates: NDArray[np.bool_],
    gap_m: float,
    passes: int,
) -> tuple[Array, Array, Array]:
    """Grow the circles (cx, cy, cr), shape (N,), to enclose the candidate risk circles
    (N, M) that come within gap_m of them (docs/guidance.md: no threading between obstacles
    whose risk circles nearly touch).

    Each pass encloses the one candidate reaching farthest out of the current circle
    (:func:`enclosing_circle`). A fixed number of passes (not a loop over obstacles) bounds
    the work. :func:`merge_circles_one` is the same for one vehicle in floats.
    """
    for _ in range(passes):
        dx = x_o_m - cx_m[:, None]
        dy = y_o_m - cy_m[:, None]
        d = np.hypot(dx, dy)
        reach = d + r_m
        touching = candidates & circle_touches(d, cr_m[:, None], r_m, gap_m)
        if not touching.any():
            break
        k = np.argmax(np.where(touching, reach, -np.inf), axis=1)
        rows = np.arange(k.shape[0])
        grow = touching[rows, k]
        r_new, shift = enclosing_circle(d[rows, k], cr_m, r_m[rows, k])
        cx_m = np.where(grow, cx_m + dx[rows, k] * shift, cx_m)
        cy_m = np.where(grow, cy_m + dy[rows, k] * shift, cy_m)
        cr_m = np.where(grow, r_new, cr_m)
    return cx_m, cy_m, cr_m


def merge_circles_one(
    cx_m: float,
    cy_m: float,
    cr_m: float,
    x_o_m: list[float],
    y_o_m: list[float],
    r_m: list[float],
    candidates: list[bool],
    gap_m: float,
    passes: int,
) -> tuple[float, float, float]:
    """:func:`merge_circles` for one vehicle: floats and (M,) lists, the same passes."""
    hypot = math.hypot
    for _ in range(passes):
        best = -1
        best_reach = -math.inf
        for j, use in enumerate(candidates):
            if not use:
                continue
            d = hypot(x_o_m[j] - cx_m, y_o_m[j] - cy_m)
            reach = d + r_m[j]
            # Strictly greater: the first of equal reaches wins, as np.argmax.
            if circle_touches(d, cr_m, r_m[j], gap_m) and reach > best_reach:
                best, best_reach = j, reach
        if best < 0:
            break
        dx = x_o_m[best] - cx_m
        dy = y_o_m[best] - cy_m
        r_new, shift = enclosing_circle(hypot(dx, dy), cr_m, r_m[best], ops=SCALAR_OPS)
        cx_m = cx_m + dx * shift
        cy_m = cy_m + dy * shift
        cr_m = r_new
    return cx_m, cy_m, cr_m


def segment_clear(
    x_m: ArrayLike,
    y_m: ArrayLike,
    x_t_m: ArrayLike,
    y_t_m: ArrayLike,
    x_o_m: ArrayLike,
    y_o_m: ArrayLike,
    r_m: ArrayLike,
    *,
    ops: Ops = NUMPY_OPS,
) -> NDArray[np.bool_]:
    """True where the straight segment M -> T stays outside the risk circle (O, R).

    Guards the final approach of Eq. (31), which steers straight at T (docs/guidance.md).
    """
    o = ops
    sx = o.sub(x_t_m, x_m)
    sy = o.sub(y_t_m, y_m)
    ox = o.sub(x_o_m, x_m)
    oy = o.sub(y_o_m, y_m)
    length2 = sx * sx + sy * sy
    u = o.clip((ox * sx + oy * sy) / o.where(length2 > 0.0, length2, 1.0), 0.0, 1.0)
    return o.hypot(ox - u * sx, oy - u * sy) > r_m


def barrier_approach_limit(
    vx_mps: ArrayLike,
    vy_mps: ArrayLike,
    dx_m: ArrayLike,
    dy_m: ArrayLike,
    d_m: ArrayLike,
    r_m: ArrayLike,
    rate_per_s: float,
    lag_s: float,
    *,
    ops: Ops = NUMPY_OPS,
) -> Array:
    """The safety layer's bound: the largest commanded approach speed toward a risk circle.

    h = ||D_t|| - R (Eq. 10, 12) is the clearance; c = v . D_t / ||D_t|| the measured approach
    speed (Eq. 11: dh/dt = -c). The autopilot's velocity loop is a first-order lag of lag_s
    (tau) on the commanded velocity, so the vehicle still closes tau c after a command of zero:
    the barrier acts on h2 = h - tau c. With dv/dt = (v_cmd - v) / tau and the line of sight
    turning at -v_perp / ||D_t||, dh2/dt = -c_cmd + tau |v_perp|^2 / ||D_t||, hence

        c_cmd <= rate (h - tau c) + tau |v_perp|^2 / ||D_t||

    keeps dh2/dt >= -rate h2 (h2 >= 0 is forward invariant, and h2 >= 0 with c > 0 gives
    h > 0). The last term is the centripetal credit of riding the circle: the service's
    velocity command leads the heading by omega tau, inward, by exactly that much
    (docs/guidance.md, the safety layer). (dx_m, dy_m) = O - M; 0 where ||D_t|| = 0.
    """
    o = ops
    d = o.asarray(d_m)
    dd = o.where(d > 0.0, d, 1.0)
    vx = o.asarray(vx_mps)
    vy = o.asarray(vy_mps)
    c = (o.mul(vx, dx_m) + o.mul(vy, dy_m)) / dd
    perp2 = o.maximum(vx * vx + vy * vy - c * c, 0.0)
    return rate_per_s * (d - r_m - lag_s * c) + lag_s * perp2 / dd
