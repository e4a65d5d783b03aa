"""Lagrangian dynamics of the 3-RPS: the 6-D model (eq. 23) and the reduced model
``M~(q) S' + V~(q, S) = F`` (eq. 36), with the paper's massless legs (``params.legs is None``)
or with leg bodies of mass (``params.legs``: :mod:`rps3_mj.model.legs` adds each leg's kinetic
and potential energy; ``M~ = N^T M N + M~_leg``, ``V~ = N^T (M N_dot S + V) + V~_leg``).

The kinetic energy uses the BODY-frame angular velocity ``omega_b = T^T E eul'`` (the paper's
eq. 22 writes the fixed-frame one, which is wrong for Ixx != Izz)::

    K = 1/2 m_p |C'|^2 + 1/2 omega_b^T diag(Ixx, Iyy, Izz) omega_b,   U = m_p g Zc.

Lagrange's equations in q = [C, eul] give ``M(q) q'' + V(q, q') = W^T F + A^T lambda`` with

    M = blockdiag(m_p I_3, E_b^T I E_b),
    V = [0, 0, m_p g, E_b^T (I E_b_dot eul' + omega_b x I omega_b)],

the rotational part being Euler's equations projected on the Euler-angle rates (virtual work
``tau_b . delta theta_b = tau_b . E_b delta eul``). ``E_b_dot eul' = T^T (E_dot eul')``
because ``T_dot^T omega = 0``. Premultiplying by N^T (``N^T W^T = I``, ``A N = 0``) with
``q' = N S`` and ``q'' = N S' + N_dot S`` eliminates lambda:

    M~ = N^T M N,   V~ = N^T (M N_dot S + V).

These are the validated entry points over the physics core :mod:`rps3_mj.model.core`, which
evaluates every quantity of a state once (one kernel, numba-compiled or numpy); the reduced model
is computed there in task space (``M~ = J_x^-T Mx J_x^-1``, equal to ``N^T M N``).

Shapes: q (..., 6) [Xc, Yc, Zc (m), phi, theta, psi (rad)] in the base frame; S, S', F (..., 3)
leg rates (m/s), leg accelerations (m/s^2), leg forces (N, > 0 extends the leg). Nothing here
imports MuJoCo.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj import inputs
from rps3_mj.model import checks, core
from rps3_mj.model import legs as leg_bodies
from rps3_mj.model.kinematics import X_INDEX, revolute_axes
from rps3_mj.model.params import Params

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

_XI = list(X_INDEX)


def _six(q: ArrayLike, qd: ArrayLike | None, params: Params, what: int) -> core.Data:
    qa = inputs.batch(q, 6, "q")
    qda = None
    if qd is not None:
        qda = inputs.batch(qd, 6, "qd")
        inputs.same_batch(qa, qda, "q", "qd")
    return core.fill(core.model(params), qa, qda if qda is not None else np.zeros(6), what=what)


def mass_matrix(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """6-D mass matrix M(q) of eq. (23), (..., 6, 6), in q = [C, eul] coordinates.

    ``M = blockdiag(m_p I_3, E_b^T diag(Ixx, Iyy, Izz) E_b)`` (kg, kg m^2, kg m).
    """
    return _six(q, None, params, core.ALL).M


def bias_forces(q: ArrayLike, qd: ArrayLike, params: Params) -> NDArray[np.float64]:
    """6-D velocity and gravity forces V(q, q') of eq. (23), (..., 6) (N, N m).

    ``V = [0, 0, m_p g, E_b^T (I E_b_dot eul' + omega_b x I omega_b)]``.
    """
    return _six(q, qd, params, core.ALL).V


def lagrangian_model(
    q: ArrayLike, qd: ArrayLike, params: Params
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The 6-D Lagrangian model of eq. (23): ``(M(q) (..., 6, 6), V(q, q') (..., 6))``.

    The platform's terms only (as :func:`mass_matrix`, :func:`bias_forces`): ``params.legs``
    enters the reduced model (:func:`reduced_model`) and :func:`energy`, not these.
    """
    d = _six(q, qd, params, core.ALL)
    return d.M, d.V


def energy(
    q: ArrayLike, qd: ArrayLike, params: Params
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kinetic and potential energy (J) of the mechanism: ``(K (...), U (...))``.

    Platform: ``K = 1/2 m_p |C'|^2 + 1/2 omega_b^T I omega_b`` with the body-frame angular
    velocity, ``U = m_p g Zc`` (zero at the base plane). With ``params.legs`` set, plus the
    legs' energy (:func:`rps3_mj.model.legs.leg_energy`).
    """
    qa = inputs.batch(q, 6, "q")
    qda = inputs.batch(qd, 6, "qd")
    inputs.same_batch(qa, qda, "q", "qd")
    d = core.fill(core.model(params), qa, qda, what=core.ALL)
    wb = d.omega_b
    Ivec = np.array([params.Ixx, params.Iyy, params.Izz])
    qdb = np.broadcast_to(qda, d.shape + (6,))
    K = 0.5 * params.m_p * np.sum(qdb[..., :3] ** 2, axis=-1) + 0.5 * np.sum(Ivec * wb**2, -1)
    U = params.m_p * params.g * np.broadcast_to(qa, d.shape + (6,))[..., 2] * np.ones(K.shape)
    if params.legs is not None:
        Kl, Ul = leg_bodies.leg_energy(params.legs, params.g, revolute_axes(), d.l, d.n, d.Bd)
        K, U = K + Kl, U + Ul
    return K, U


def _reduced_data(
    q: ArrayLike, S: ArrayLike, params: Params, manifold_tol: float, what: int, **extra: Any
) -> core.Data:
    """Validated (q, S) -> data with the workspace, manifold, stroke and J^-1 checks."""
    qa = inputs.batch(q, 6, "q")
    Sa = inputs.batch(S, 3, "S")
    inputs.same_batch(qa, Sa, "q", "S")
    d = core.fill(core.model(params), qa, Sa, what=what | core.COND, **extra)
    qb = np.broadcast_to(qa, d.shape + (6,))
    checks.domain(d, qb[..., _XI])
    checks.manifold(d, manifold_tol)
    checks.stroke(d.l, d.model)
    checks.conditioning(d, qb, checks.COND_MAX)
    return d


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
        ``V_tilde`` (..., 3) = N^T (M N_dot S + V) (N), gravity included. With
        ``params.legs`` set, plus the legs' terms (the core's; tested against an independent
        reference, ``tests/oracle_legs.py``).

    Raises:
        ValueError: wrong shapes or non-finite input.
        WorkspaceError: q outside the workspace or off the constraint manifold.
        SingularityError: J^-1 (near) singular at q.
    """
    d = _reduced_data(q, S, params, manifold_tol, core.TASK)
    return d.Mt, d.Vt


def forward_dynamics(
    q: ArrayLike, S: ArrayLike, F: ArrayLike, params: Params, *, manifold_tol: float = 1e-6
) -> NDArray[np.float64]:
    """Leg accelerations ``S' = M~^-1 (F - V~)`` (..., 3) (m/s^2) for leg forces F (N).

    Raises as :func:`reduced_model`; ValueError for a wrong-shaped or non-finite F.

    A batch of states with one parameter set is first tried in one compiled pass that
    evaluates every check's predicate next to the kernel (:func:`core.screened_forward`);
    when any state does not pass them all, the validated path below decides and raises.
    """
    fast = core.screened_forward(
        params, q, S, F, manifold_tol=manifold_tol, cond_max=checks.COND_MAX
    )
    if fast is not None:
        return fast
    Fa = inputs.batch(F, 3, "F")
    return _reduced_data(q, S, params, manifold_tol, 0, forces=Fa).S_dot


def inverse_dynamics(
    q: ArrayLike, S: ArrayLike, S_dot: ArrayLike, params: Params, *, manifold_tol: float = 1e-6
) -> NDArray[np.float64]:
    """Leg forces ``F = M~ S' + V~`` (..., 3) (N) that produce leg accelerations S' (m/s^2).

    Raises as :func:`reduced_model`; ValueError for a wrong-shaped or non-finite S_dot.
    """
    Sda = inputs.batch(S_dot, 3, "S_dot")
    return _reduced_data(q, S, params, manifold_tol, 0, accel=Sda).F


def pose_accelerations(
    q: ArrayLike, S: ArrayLike, S_dot: ArrayLike, params: Params
) -> NDArray[np.float64]:
    """Pose accelerations ``q'' = N S' + N_dot S`` (..., 6), eq. (29).

    Raises:
        SingularityError: J^-1 (near) singular at q.
    """
    qa = inputs.batch(q, 6, "q")
    Sa = inputs.batch(S, 3, "S")
    Sda = inputs.batch(S_dot, 3, "S_dot")
    inputs.same_batch(qa, Sa, "q", "S")
    d = core.fill(core.model(params), qa, Sa, what=core.ALL | core.COND)
    checks.conditioning(d, np.broadcast_to(qa, d.shape + (6,)), checks.COND_MAX)
    return (d.N @ Sda[..., None])[..., 0] + d.NdS
