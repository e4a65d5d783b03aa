"""ORACLE (tests only): the batched dynamics as they were before the physics core (commit a661523):
M~ = N^T M N and V~ = N^T (M N_dot S + V) through the 6x6 inverse Jacobian. Not part of the library."""

from __future__ import annotations

import numpy as np
import oracle_kinematics as kin
from numpy.typing import ArrayLike, NDArray

from rps3_mj import Params

__all__ = [
    "bias_forces",
    "energy",
    "forward_dynamics",
    "inverse_dynamics",
    "lagrangian_model",
    "mass_matrix",
    "pose_accelerations",
    "reduced_model",
]


def _inertia(params: Params) -> NDArray[np.float64]:
    return np.diag([params.Ixx, params.Iyy, params.Izz])


def mass_matrix(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """6-D mass matrix M(q) of eq. (23), (..., 6, 6), in q = [C, eul] coordinates.

    ``M = blockdiag(m_p I_3, E_b^T diag(Ixx, Iyy, Izz) E_b)`` (kg, kg m^2, kg m).
    """
    qa = kin._as_array(q, 6, "q")
    Eb = kin.body_rate_matrix(qa[..., 3:])
    M = np.zeros(qa.shape[:-1] + (6, 6))
    M[..., :3, :3] = params.m_p * np.eye(3)
    M[..., 3:, 3:] = np.swapaxes(Eb, -1, -2) @ _inertia(params) @ Eb
    return M


def bias_forces(q: ArrayLike, qd: ArrayLike, params: Params) -> NDArray[np.float64]:
    """6-D velocity and gravity forces V(q, q') of eq. (23), (..., 6) (N, N m).

    ``V = [0, 0, m_p g, E_b^T (I E_b_dot eul' + omega_b x I omega_b)]``.
    """
    qa = kin._as_array(q, 6, "q")
    qda = kin._as_array(qd, 6, "qd")
    kin._same_batch(qa, qda, "q", "qd")
    eul, euld = qa[..., 3:], qda[..., 3:]
    T = kin.rotation(eul)
    Tt = np.swapaxes(T, -1, -2)
    Eb = Tt @ kin.euler_rate_matrix(eul)
    wb = (Eb @ euld[..., None])[..., 0]
    ab0 = (Tt @ kin.euler_rate_bias(eul, euld)[..., None])[..., 0]
    Ivec = np.array([params.Ixx, params.Iyy, params.Izz])
    tau_b = Ivec * ab0 + np.cross(wb, Ivec * wb)
    V = np.zeros(np.broadcast_shapes(qa.shape, qda.shape))
    V[..., 2] = params.m_p * params.g
    V[..., 3:] = (np.swapaxes(Eb, -1, -2) @ tau_b[..., None])[..., 0]
    return V


def lagrangian_model(
    q: ArrayLike, qd: ArrayLike, params: Params
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The 6-D Lagrangian model of eq. (23): ``(M(q) (..., 6, 6), V(q, q') (..., 6))``."""
    return mass_matrix(q, params), bias_forces(q, qd, params)


def energy(
    q: ArrayLike, qd: ArrayLike, params: Params
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kinetic and potential energy (J) of the platform: ``(K (...), U (...))``.

    ``K = 1/2 m_p |C'|^2 + 1/2 omega_b^T I omega_b`` with the body-frame angular velocity;
    ``U = m_p g Zc`` (zero at the base plane).
    """
    qa = kin._as_array(q, 6, "q")
    qda = kin._as_array(qd, 6, "qd")
    wb = (kin.body_rate_matrix(qa[..., 3:]) @ qda[..., 3:, None])[..., 0]
    Ivec = np.array([params.Ixx, params.Iyy, params.Izz])
    K = 0.5 * params.m_p * np.sum(qda[..., :3] ** 2, axis=-1) + 0.5 * np.sum(Ivec * wb**2, -1)
    U = params.m_p * params.g * qa[..., 2] * np.ones(K.shape)
    return K, U


def reduced_model(
    q: ArrayLike, S: ArrayLike, params: Params, *, manifold_tol: float = 1e-6
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Reduced model of eq. (36): ``M~ S' + V~ = F``.

    Args:
        q: (..., 6) pose on the constraint manifold (build it with ``kinematics.full_pose``).
        S: (..., 3) leg extension rates (m/s).
        params: manipulator parameters.
        manifold_tol: largest accepted distance of a ball joint from its leg plane (m).

    Returns:
        ``M_tilde`` (..., 3, 3) = N^T M N (kg), symmetric positive definite, and
        ``V_tilde`` (..., 3) = N^T (M N_dot S + V) (N), gravity included.

    Raises:
        ValueError: wrong shapes or non-finite input.
        WorkspaceError: q outside the workspace or off the constraint manifold.
        SingularityError: J^-1 (near) singular at q.
    """
    qa = kin._as_array(q, 6, "q")
    Sa = kin._as_array(S, 3, "S")
    kin._same_batch(qa, Sa, "q", "S")
    kin.check_pose(qa, params, manifold_tol=manifold_tol)
    batch = np.broadcast_shapes(qa.shape[:-1], Sa.shape[:-1])
    qa = np.broadcast_to(qa, batch + (6,))
    Sa = np.broadcast_to(Sa, batch + (3,))
    N = kin.natural_complement(qa, params)  # checks the conditioning of J^-1
    qd = (N @ Sa[..., None])[..., 0]
    M, V = lagrangian_model(qa, qd, params)
    Nt = np.swapaxes(N, -1, -2)
    Mt = Nt @ M @ N
    Mt = 0.5 * (Mt + np.swapaxes(Mt, -1, -2))
    NdS = kin.natural_complement_rate(qa, Sa, params, N=N)
    Vt = (Nt @ ((M @ NdS[..., None])[..., 0] + V)[..., None])[..., 0]
    return Mt, Vt


def forward_dynamics(
    q: ArrayLike, S: ArrayLike, F: ArrayLike, params: Params, *, manifold_tol: float = 1e-6
) -> NDArray[np.float64]:
    """Leg accelerations ``S' = M~^-1 (F - V~)`` (..., 3) (m/s^2) for leg forces F (N).

    Raises as :func:`reduced_model`; ValueError for a wrong-shaped or non-finite F.
    """
    Fa = kin._as_array(F, 3, "F")
    Mt, Vt = reduced_model(q, S, params, manifold_tol=manifold_tol)
    return np.linalg.solve(Mt, (Fa - Vt)[..., None])[..., 0]


def inverse_dynamics(
    q: ArrayLike, S: ArrayLike, S_dot: ArrayLike, params: Params, *, manifold_tol: float = 1e-6
) -> NDArray[np.float64]:
    """Leg forces ``F = M~ S' + V~`` (..., 3) (N) that produce leg accelerations S' (m/s^2).

    Raises as :func:`reduced_model`; ValueError for a wrong-shaped or non-finite S_dot.
    """
    Sda = kin._as_array(S_dot, 3, "S_dot")
    Mt, Vt = reduced_model(q, S, params, manifold_tol=manifold_tol)
    return (Mt @ Sda[..., None])[..., 0] + Vt


def pose_accelerations(
    q: ArrayLike, S: ArrayLike, S_dot: ArrayLike, params: Params
) -> NDArray[np.float64]:
    """Pose accelerations ``q'' = N S' + N_dot S`` (..., 6), eq. (29)."""
    Sda = kin._as_array(S_dot, 3, "S_dot")
    N = kin.natural_complement(q, params)
    return (N @ Sda[..., None])[..., 0] + kin.natural_complement_rate(q, S, params, N=N)
