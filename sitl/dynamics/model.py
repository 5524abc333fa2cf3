"""The equations of motion, written once for both backends of ``geoavoid_mav.util.ops``.

- :func:`make_derivative`: Eq. (1) (rigid body in frame E, ENU) driven by the rotor forces and
  torques of Eq. (2) (with the arm length l in U2, U3; see ``sitl.dynamics.params``), plus a
  first-order motor lag and a linear drag on the air-relative velocity.
- :func:`make_rk4_step`: one classical fourth-order Runge-Kutta step of fixed length h with the
  motor command and the wind held over the step (zero-order hold, as a digital controller does).
- :func:`make_ground_contact`: the ground z = 0; a vehicle that reaches it stops there.
- :func:`make_rotor_forces`: Eq. (2) itself, (W1..W4) -> (U1..U4).

Each factory binds the parameters and the backend's functions into a closure once, so the scalar
path pays no attribute look-ups per call. States are tuples of 16 components (floats, or arrays
of shape (N,)) in the layout of ``sitl.dynamics.state``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from geoavoid_mav.util.ops import Num, Ops
from sitl.dynamics.params import AirframeParams

State = Sequence[Num]  # 16 components; a tuple or a list
Motors = tuple[Num, Num, Num, Num]
Wind = tuple[Num, Num, Num]  # air velocity in frame E, m/s
Derivative = Callable[[State, Motors, Wind], State]
Stepper = Callable[[State, Motors, Wind], State]


def make_rotor_forces(params: AirframeParams) -> Callable[[Motors], tuple[Num, Num, Num, Num]]:
    """Eq. (2): motor speeds (rad/s) -> (U1 thrust N, U2 roll, U3 pitch, U4 yaw torque N m)."""
    b = params.thrust_coeff_n_s2
    lb = params.arm_length_m * params.thrust_coeff_n_s2
    d = params.torque_coeff_n_m_s2

    def rotor_forces(w: Motors) -> tuple[Num, Num, Num, Num]:
        w1s = w[0] * w[0]
        w2s = w[1] * w[1]
        w3s = w[2] * w[2]
        w4s = w[3] * w[3]
        return (
            b * (w1s + w2s + w3s + w4s),
            lb * (w4s - w2s),
            lb * (w3s - w1s),
            d * (w1s - w2s + w3s - w4s),
        )

    return rotor_forces


def make_derivative(params: AirframeParams, ops: Ops) -> Derivative:
    """d/dt of the 16-component state: Eq. (1) with Eq. (2), motor lag and drag.

    Translational rows of Eq. (1), with drag c (v - v_wind) / m added::

        x'' = U1/m (cos phi sin theta cos psi + sin phi sin psi)
        y'' = U1/m (cos phi sin theta sin psi - sin phi cos psi)
        z'' = U1/m cos phi cos theta - g

    Rotational rows::

        phi''   = (Iyy - Izz)/Ixx theta' psi' + U2/Ixx
        theta'' = (Izz - Ixx)/Iyy phi' psi'   + U3/Iyy
        psi''   = (Ixx - Iyy)/Izz theta' phi' + U4/Izz

    Motors: W_i' = (W_cmd,i - W_i) / tau.
    """
    sin, cos = ops.sin, ops.cos
    b = params.thrust_coeff_n_s2
    lb = params.arm_length_m * b
    d = params.torque_coeff_n_m_s2
    inv_m = 1.0 / params.mass_kg
    g = params.g_mps2
    cxy = params.drag_xy_n_s_m * inv_m
    cz = params.drag_z_n_s_m * inv_m
    ixx, iyy, izz = params.ixx_kg_m2, params.iyy_kg_m2, params.izz_kg_m2
    a_phi = (iyy - izz) / ixx
    a_theta = (izz - ixx) / iyy
    a_psi = (ixx - iyy) / izz
    inv_ixx, inv_iyy, inv_izz = 1.0 / ixx, 1.0 / iyy, 1.0 / izz
    inv_tau = 1.0 / params.motor_time_constant_s

    def derivative(s: State, w_cmd: Motors, wind: Wind) -> State:
        (_x, _y, _z, vx, vy, vz, phi, theta, psi, p, q, r, w1, w2, w3, w4) = s
        sphi = sin(phi)
        cphi = cos(phi)
        sth = sin(theta)
        cth = cos(theta)
        spsi = sin(psi)
        cpsi = cos(psi)
        w1s = w1 * w1
        w2s = w2 * w2
        w3s = w3 * w3
        w4s = w4 * w4
        f = b * (w1s + w2s + w3s + w4s) * inv_m  # U1 / m
        u2 = lb * (w4s - w2s)
        u3 = lb * (w3s - w1s)
        u4 = d * (w1s - w2s + w3s - w4s)
        cphi_sth = cphi * sth
        return (
            vx,
            vy,
            vz,
            f * (cphi_sth * cpsi + sphi * spsi) - cxy * (vx - wind[0]),
            f * (cphi_sth * spsi - sphi * cpsi) - cxy * (vy - wind[1]),
            f * cphi * cth - g - cz * (vz - wind[2]),
            p,
            q,
            r,
            a_phi * q * r + u2 * inv_ixx,
            a_theta * p * r + u3 * inv_iyy,
            a_psi * q * p + u4 * inv_izz,
            (w_cmd[0] - w1) * inv_tau,
            (w_cmd[1] - w2) * inv_tau,
            (w_cmd[2] - w3) * inv_tau,
            (w_cmd[3] - w4) * inv_tau,
        )

    return derivative


def make_rk4_step(params: AirframeParams, ops: Ops, h_s: float) -> Stepper:
    """One classical RK4 step of h_s seconds (the fixed step of the physics clock)."""
    derivative = make_derivative(params, ops)
    half = 0.5 * h_s
    sixth = h_s / 6.0

    def rk4_step(s: State, w_cmd: Motors, wind: Wind) -> State:
        # Lists, not tuples, and zip without the strict check: a third off the scalar step.
        k1 = derivative(s, w_cmd, wind)
        k2 = derivative([a + half * k for a, k in zip(s, k1, strict=False)], w_cmd, wind)
        k3 = derivative([a + half * k for a, k in zip(s, k2, strict=False)], w_cmd, wind)
        k4 = derivative([a + h_s * k for a, k in zip(s, k3, strict=False)], w_cmd, wind)
        return [
            a + sixth * (c1 + 2.0 * (c2 + c3) + c4)
            for a, c1, c2, c3, c4 in zip(s, k1, k2, k3, k4, strict=False)
        ]

    return rk4_step


def make_ground_contact(ops: Ops) -> Callable[[State, State], State]:
    """The ground z = 0 stops the vehicle: at or below it, z = 0, no sinking, no sliding.

    ``ground_contact(s, prev)`` takes the state after a step and the state before it. A vehicle
    in contact is put level and at rest where it was before the step (the landing gear holds
    it: a yaw torque or a tilt within the step must not move it), but an upward velocity
    survives, so that thrust above the weight lifts off on the next step. The scalar path calls
    this only when z <= 0; for arrays it selects per vehicle.
    """
    where, maximum = ops.where, ops.maximum

    def ground_contact(s: State, prev: State) -> State:
        (_x, _y, z, _vx, _vy, vz, _phi, _theta, _psi, _p, _q, _r, w1, w2, w3, w4) = s
        on = z <= 0.0
        zero = 0.0 * z
        return (
            where(on, prev[0], s[0]), where(on, prev[1], s[1]), where(on, zero, z),
            where(on, zero, s[3]), where(on, zero, s[4]), where(on, maximum(vz, zero), vz),
            where(on, zero, s[6]), where(on, zero, s[7]), where(on, prev[8], s[8]),
            where(on, zero, s[9]), where(on, zero, s[10]), where(on, zero, s[11]),
            w1, w2, w3, w4,
        )

    return ground_contact
