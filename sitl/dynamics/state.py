"""The vehicle state of Eq. (1) plus the four motor speeds, and its layout as a flat vector.

Flat layout (the scalar path keeps a tuple of 16 floats, the batch path a tuple of 16 arrays of
shape (N,), exposed as an (N, 16) array)::

    0 x_m      1 y_m      2 z_m          position, frame E (ENU: x east, y north, z up)
    3 vx_mps   4 vy_mps   5 vz_mps       velocity, frame E
    6 phi_rad  7 theta_rad 8 psi_rad     Euler angles (Z-Y-X), body FLU in frame E
    9 phi_dot  10 theta_dot 11 psi_dot   Euler-angle rates, rad/s
    12..15 motor speeds W1..W4, rad/s    Eq. (2) numbering (see sitl.dynamics.params)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from geoavoid_mav import frames

STATE_SIZE = 16
IX, IY, IZ = 0, 1, 2
IVX, IVY, IVZ = 3, 4, 5
IPHI, ITHETA, IPSI = 6, 7, 8
IP, IQ, IR = 9, 10, 11
IW1 = 12

StateTuple = tuple[float, ...]


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Truth state of the simulated quadcopter at one instant.

    Frame E is the paper's: x east, y north, z up (metres from the world origin; the ground is
    z = 0). Euler angles are the paper's Z-Y-X set of Eq. (1): ``psi_rad`` is the heading,
    counter-clockwise from east, in (-pi, pi]; ``phi_rad`` (roll, positive right side down) and
    ``theta_rad`` (pitch, positive nose down, which accelerates forward) rotate the body FLU
    axes (x forward, y left, z up). Eq. (1) treats the Euler-angle rates as the body rates, so
    ``*_dot_rad_s`` are both (exact at level attitude, a small-angle approximation otherwise).
    """

    x_m: float
    y_m: float
    z_m: float
    vx_mps: float
    vy_mps: float
    vz_mps: float
    phi_rad: float
    theta_rad: float
    psi_rad: float
    phi_dot_rad_s: float
    theta_dot_rad_s: float
    psi_dot_rad_s: float
    motor_rad_s: tuple[float, float, float, float]  # W1..W4 of Eq. (2)

    @classmethod
    def from_tuple(cls, s: StateTuple) -> VehicleState:
        psi = s[8]
        if not -math.pi < psi <= math.pi:  # wrap only when needed: wrap_pi costs an ulp
            psi = frames.wrap_pi(float(psi))
        return cls(
            s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], psi,
            s[9], s[10], s[11], (s[12], s[13], s[14], s[15]),
        )

    def to_tuple(self) -> StateTuple:
        return (
            self.x_m, self.y_m, self.z_m, self.vx_mps, self.vy_mps, self.vz_mps,
            self.phi_rad, self.theta_rad, self.psi_rad,
            self.phi_dot_rad_s, self.theta_dot_rad_s, self.psi_dot_rad_s, *self.motor_rad_s,
        )

    @property
    def speed_xy_mps(self) -> float:
        return math.hypot(self.vx_mps, self.vy_mps)


def resting_state(x_m: float, y_m: float, psi_rad: float) -> StateTuple:
    """On the ground at (x, y), level, motors stopped."""
    return (x_m, y_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, psi_rad, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def hover_state(x_m: float, y_m: float, z_m: float, psi_rad: float, hover_rad_s: float
                ) -> StateTuple:
    """In the air at rest, level, motors at the hover speed sqrt(m g / 4 b)."""
    w = hover_rad_s
    return (x_m, y_m, z_m, 0.0, 0.0, 0.0, 0.0, 0.0, psi_rad, 0.0, 0.0, 0.0, w, w, w, w)
