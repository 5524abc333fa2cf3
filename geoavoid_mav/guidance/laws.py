"""The paper's equations, one function each, in the paper's frame (ENU, psi CCW from east).

Every function is pure numpy and broadcasts: vehicle quantities have shape (N,), obstacle
quantities (N, M); pass vehicle arrays as ``x[:, None]`` against obstacle arrays. Angles are
radians, wrapped to (-pi, pi] with :func:`geoavoid_mav.frames.wrap_pi` where the paper takes a
difference of headings. No function divides by a quantity that can be zero.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from geoavoid_mav.frames import wrap_pi

Array = NDArray[np.float64]

HALF_PI = 0.5 * np.pi


def tracking_errors(
    x_m: ArrayLike,
    y_m: ArrayLike,
    psi_rad: ArrayLike,
    x_r_m: ArrayLike,
    y_r_m: ArrayLike,
    psi_r_rad: ArrayLike,
) -> tuple[Array, Array, Array]:
    """Eq. (7): the reference point's position error rotated into the vehicle's heading frame.

    e1 is along the vehicle's heading, e2 to its left, e3 = psi_r - psi_m wrapped to (-pi, pi].
    """
    psi = np.asarray(psi_rad, dtype=np.float64)
    dx = np.subtract(x_r_m, x_m)
    dy = np.subtract(y_r_m, y_m)
    c = np.cos(psi)
    s = np.sin(psi)
    return c * dx + s * dy, c * dy - s * dx, wrap_pi(np.subtract(psi_r_rad, psi))


def tracking_law(
    e1: ArrayLike,
    e2: ArrayLike,
    e3: ArrayLike,
    v_r_mps: ArrayLike,
    omega_r_rad_s: ArrayLike,
    k1: float,
    k2: float,
    k3: float,
) -> tuple[Array, Array]:
    """Eq. (8) (Theorem 1): v_m = v_r cos e3 + k1 e1, omega = omega_r + v_r e2/k2 + k3 sin e3/k2.

    With these, dV0/dt = -k1 e1^2 - k3 sin^2 e3 <= 0 for V0 = e1^2/2 + e2^2/2 + k2 (1 - cos e3).
    """
    v_r = np.asarray(v_r_mps, dtype=np.float64)
    v_m = v_r * np.cos(e3) + k1 * np.asarray(e1)
    omega = np.asarray(omega_r_rad_s) + (v_r / k2) * np.asarray(e2) + (k3 / k2) * np.sin(e3)
    return v_m, omega


def lyapunov_v0(e1: ArrayLike, e2: ArrayLike, e3: ArrayLike, k2: float) -> Array:
    """Theorem 1's V0 = e1^2/2 + e2^2/2 + k2 (1 - cos e3)."""
    return 0.5 * np.square(e1) + 0.5 * np.square(e2) + k2 * (1.0 - np.cos(e3))


def obstacle_distance(x_m: ArrayLike, y_m: ArrayLike, x_o_m: ArrayLike, y_o_m: ArrayLike) -> Array:
    """Eq. (10): ||D_t|| = ||MO||, vehicle centre to obstacle centre."""
    return np.hypot(np.subtract(x_o_m, x_m), np.subtract(y_o_m, y_m))


def obstacle_distance_rate(
    vx_mps: ArrayLike, vy_mps: ArrayLike, dx_m: ArrayLike, dy_m: ArrayLike, d_m: ArrayLike
) -> Array:
    """Eq. (11): d||D_t||/dt = -(x_m' (x_o - x_m) + y_m' (y_o - y_m)) / ||D_t||.

    (dx_m, dy_m) = O - M. At ||D_t|| = 0 the rate is undefined; 0 is returned there.
    """
    d = np.asarray(d_m, dtype=np.float64)
    dot = np.multiply(vx_mps, dx_m) + np.multiply(vy_mps, dy_m)
    return np.where(d > 0.0, -dot / np.where(d > 0.0, d, 1.0), 0.0)


def risk_radius(r_ob_m: ArrayLike, r_mc_m: float, margin_m: float) -> Array:
    """Eq. (12)-(13): R = R_safe + R_ob with R_safe = R_mc + margin >= R_mc."""
    return np.asarray(r_ob_m, dtype=np.float64) + (r_mc_m + max(margin_m, 0.0))


def tangent_angle(r_m: ArrayLike, d_m: ArrayLike) -> Array:
    """Eq. (15): beta+ = asin(R / ||D_t||) in [0, pi/2]; beta- = -beta+.

    Inside the risk circle (||D_t|| <= R) the tangent does not exist; pi/2 is returned, so the
    cone test of Eq. (22) (which needs beta+ < pi/2) is false there.
    """
    d = np.asarray(d_m, dtype=np.float64)
    outside = d > r_m
    ratio = np.divide(r_m, np.where(outside, d, 1.0))
    return np.where(outside, np.arcsin(np.minimum(np.maximum(ratio, 0.0), 1.0)), HALF_PI)


def los_angle(x_m: ArrayLike, y_m: ArrayLike, x_o_m: ArrayLike, y_o_m: ArrayLike) -> Array:
    """Eq. (18): psi_mo, the direction of MO, with the quadrant-correct atan2, in (-pi, pi]."""
    return np.arctan2(np.subtract(y_o_m, y_m), np.subtract(x_o_m, x_m))


def detection_angle(psi_m_rad: ArrayLike, psi_mo_rad: ArrayLike) -> Array:
    """Eq. (17): alpha = psi_m - psi_mo, the angle from D_t to v_m, wrapped to (-pi, pi]."""
    return wrap_pi(np.subtract(psi_m_rad, psi_mo_rad))


def in_collision_cone(alpha_rad: ArrayLike, beta_plus_rad: ArrayLike) -> NDArray[np.bool_]:
    """Eq. (16)/(22): 0 <= alpha < beta+ or beta- < alpha < 0, i.e. |alpha| < beta+ < pi/2."""
    beta = np.asarray(beta_plus_rad)
    return (np.abs(alpha_rad) < beta) & (beta < HALF_PI)


def avoidance_active(
    alpha_rad: ArrayLike, beta_plus_rad: ArrayLike, d_m: ArrayLike, d_active_m: float
) -> NDArray[np.bool_]:
    """Eq. (22) and (23): the heading is inside the collision cone and ||D_t|| <= D_active."""
    return in_collision_cone(alpha_rad, beta_plus_rad) & (np.asarray(d_m) <= d_active_m)


def avoidance_completed(alpha_rad: ArrayLike) -> NDArray[np.bool_]:
    """Definition 5, Eq. (19)-(20): the projection of D_t on v_m is negative, cos(alpha) < 0."""
    return np.cos(alpha_rad) < 0.0


def outside_cone(alpha_rad: ArrayLike, beta_plus_rad: ArrayLike) -> NDArray[np.bool_]:
    """Remark 1, Eq. (21): beta+ <= alpha < pi/2 or -pi/2 < alpha <= beta-."""
    a = np.abs(alpha_rad)
    return (a >= beta_plus_rad) & (a < HALF_PI)


def side_from_alpha(alpha_rad: ArrayLike) -> NDArray[np.int8]:
    """Definition 4: alpha >= 0 -> LEFT (+1, alpha tracks beta+), alpha < 0 -> RIGHT (-1)."""
    return np.where(np.asarray(alpha_rad) >= 0.0, 1, -1).astype(np.int8)


def avoidance_error(side: ArrayLike, beta_plus_rad: ArrayLike, alpha_rad: ArrayLike) -> Array:
    """Eq. (24): e = beta(+/-) - alpha, with beta(side) = side * beta+ (side = +1 or -1)."""
    return np.multiply(side, beta_plus_rad) - np.asarray(alpha_rad)


def avoidance_denominator(
    d_m: ArrayLike, r_m: ArrayLike, k_avoid: float, dt_s: float
) -> Array:
    """||D_t|| cos(beta) = sqrt(D^2 - R^2) of Eq. (30), bounded below by k dt.

    With omega = omega_avoid the error obeys de/dt = -k e / sqrt(D^2 - R^2) (Eq. 29-30); a
    controller sampled every dt makes e(n+1) = (1 - k dt / sqrt(D^2 - R^2)) e(n), unstable once
    sqrt(D^2 - R^2) < k dt / 2 (paper-notes 3). The bound k dt makes the step dead-beat at worst
    (e(n+1) = 0) instead of divergent, and keeps the denominator away from zero at the tangent.
    """
    gap = np.maximum(np.square(d_m) - np.square(r_m), 0.0)
    return np.maximum(np.sqrt(gap), k_avoid * dt_s)


def avoidance_law(
    v_m_mps: ArrayLike,
    e_rad: ArrayLike,
    d_m: ArrayLike,
    r_m: ArrayLike,
    k_avoid: float,
    dt_s: float,
) -> Array:
    """Eq. (30) (Theorem 2): omega_avoid = (v_m sin e + k e) / (||D_t|| cos beta).

    The denominator is regularised by :func:`avoidance_denominator`; the caller saturates.
    """
    e = np.asarray(e_rad, dtype=np.float64)
    num = np.multiply(v_m_mps, np.sin(e)) + k_avoid * e
    return num / avoidance_denominator(d_m, r_m, k_avoid, dt_s)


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
    (N, M) that come within gap_m of them (paper-notes 4: no threading between obstacles
    whose risk circles nearly touch).

    Each pass encloses the one candidate reaching farthest out of the current circle: the
    smallest circle holding both has radius (d + cr + r_k) / 2 and its centre on the line of
    centres. A fixed number of passes (not a loop over obstacles) bounds the work.
    """
    for _ in range(passes):
        dx = x_o_m - cx_m[:, None]
        dy = y_o_m - cy_m[:, None]
        d = np.hypot(dx, dy)
        reach = d + r_m
        touching = candidates & (d < cr_m[:, None] + r_m + gap_m) & (reach > cr_m[:, None] + 1e-9)
        if not touching.any():
            break
        k = np.argmax(np.where(touching, reach, -np.inf), axis=1)
        rows = np.arange(k.shape[0])
        grow = touching[rows, k]
        d_k = d[rows, k]
        r_k = r_m[rows, k]
        encloses = r_k >= d_k + cr_m  # the candidate holds the whole current circle
        r_new = np.where(encloses, r_k, 0.5 * (d_k + cr_m + r_k))
        shift = np.where(encloses, 1.0, (r_new - cr_m) / np.where(d_k > 0.0, d_k, 1.0))
        cx_m = np.where(grow, cx_m + dx[rows, k] * shift, cx_m)
        cy_m = np.where(grow, cy_m + dy[rows, k] * shift, cy_m)
        cr_m = np.where(grow, r_new, cr_m)
    return cx_m, cy_m, cr_m


def segment_clear(
    x_m: ArrayLike,
    y_m: ArrayLike,
    x_t_m: ArrayLike,
    y_t_m: ArrayLike,
    x_o_m: ArrayLike,
    y_o_m: ArrayLike,
    r_m: ArrayLike,
) -> NDArray[np.bool_]:
    """True where the straight segment M -> T stays outside the risk circle (O, R).

    Guards the final approach of Eq. (31), which steers straight at T (paper-notes 5).
    """
    sx = np.subtract(x_t_m, x_m)
    sy = np.subtract(y_t_m, y_m)
    ox = np.subtract(x_o_m, x_m)
    oy = np.subtract(y_o_m, y_m)
    length2 = sx * sx + sy * sy
    u = np.clip((ox * sx + oy * sy) / np.where(length2 > 0.0, length2, 1.0), 0.0, 1.0)
    return np.hypot(ox - u * sx, oy - u * sy) > r_m
