"""An independent reference of the legs' terms of eq. (36) (numpy, written from the
Lagrangian of each leg in its own coordinates (beta_i, l_i)), against which the physics core's
compiled legs terms are tested (tests/test_legs.py). Not part of the package: the package has
one implementation, the core's."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj import LegParams
from rps3_mj.model import legs as legs_module  # by module: a test patches leg_coefficients


def leg_inertia_terms(
    legs: LegParams,
    g: float,
    axes: ArrayLike,
    l: ArrayLike,
    n: ArrayLike,
    B_dot: ArrayLike,
    dB: ArrayLike,
    B_ddot0: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The legs' ``M~_leg`` (..., 3, 3) and ``V~_leg`` (..., 3) of eq. (36), in v = S.

    Leg i's inertia and gravity forces on its own coordinates (beta_i, l_i) (module docstring),
    mapped through ``beta' = G S``, ``l' = S`` by virtual power: the legs add
    ``M~_leg S' + V~_leg`` to the left side of ``M~ S' + V~ = F``.

    Args:
        legs: leg mass properties; g: gravity (m/s^2, along -Z).
        axes: (3, 3) revolute axes t_i (rows, base frame; ``kinematics.revolute_axes()``); the
            radial unit vector of leg i is ``t_i x Z``.
        l: (..., 3) leg lengths (m); n: (..., 3, 3) leg unit vectors (rows i, base frame).
        B_dot: (..., 3, 3) ball-joint velocities (m/s, base frame).
        dB: (..., 3, 3, 3) ball-joint velocity Jacobians ``dB_i'/dS_j`` ([..., i, :, j], base
            frame).
        B_ddot0: (..., 3, 3) ball-joint accelerations at ``S' = 0`` (m/s^2, base frame).

    Returns:
        ``M~_leg`` (kg) symmetric positive semidefinite and ``V~_leg`` (N, velocity and gravity
        forces).
    """
    l = np.asarray(l, dtype=float)
    n = np.asarray(n, dtype=float)
    Bd = np.asarray(B_dot, dtype=float)
    dB = np.asarray(dB, dtype=float)
    t = np.asarray(axes, dtype=float)
    e = np.cross(t, n)  # e_beta = t_i x n_i: d n_i / d beta_i
    S = np.sum(Bd * n, axis=-1)  # l'
    beta_d = np.sum(Bd * e, axis=-1) / l  # beta'
    G = np.sum(e[..., None] * dB, axis=-2) / l[..., None]  # (..., 3, 3) d beta / dS
    b_beta = (np.sum(np.asarray(B_ddot0, dtype=float) * e, axis=-1) - 2.0 * beta_d * S) / l
    J, half_dJ, h = legs_module.leg_coefficients(legs, l)
    sin_b = n[..., 0] * t[:, 1] - n[..., 1] * t[:, 0]  # n . (t x Z)
    cos_b = n[..., 2]
    Q_beta = J * b_beta + 2.0 * half_dJ * S * beta_d - g * h * sin_b
    Q_l = -half_dJ * beta_d**2 + g * legs.rod_mass * cos_b
    Gt = np.swapaxes(G, -1, -2)
    M = Gt @ (J[..., None] * G) + legs.rod_mass * np.eye(3)
    b = (Gt @ Q_beta[..., None])[..., 0] + Q_l
    return M, b
