"""MuJoCo-side quantities for cross-checking the analytic model: accelerations, inverse forces, N."""

from __future__ import annotations

import copy
from typing import Any

import mujoco
import numpy as np

from rps3_mj.inputs import vector
from rps3_mj.mj.index import ModelIndex
from rps3_mj.mj.state import apply_leg_forces, set_state
from rps3_mj.model import kinematics as kin
from rps3_mj.model.params import Params

__all__ = [
    "inverse_leg_forces",
    "natural_complement",
    "rigid_slide_accelerations",
    "slide_accelerations",
]


def slide_accelerations(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    q: Any,
    S: Any,
    F: Any,
    *,
    params: Params | None = None,
) -> np.ndarray:
    """MuJoCo's leg accelerations ``l_ddot`` (3,) (m/s^2) from ``mj_forward`` at (q, S, F).

    Writes the state with :func:`~rps3_mj.mj.state.set_state` and the controls with :func:`apply_leg_forces`.
    This is MuJoCo's soft-constraint answer (what ``mj_step`` integrates).
    """
    apply_leg_forces(model, data, F)
    set_state(model, data, q, S, params=params)
    ix = ModelIndex.of(model)
    return data.qacc[ix.slide_dof].copy()


def _loop_jacobians(
    model: mujoco.MjModel, data: mujoco.MjData, ix: ModelIndex
) -> tuple[np.ndarray, np.ndarray]:
    """Jacobian (6, nv) of the two connect residuals (tip - ball) and its ``J_dot qvel`` (6,)."""
    rows, bias = [], []
    for k in (1, 2):
        jac = []
        jacdot_v = []
        for site in (ix.tip_sites[k], ix.ball_sites[k]):
            body = int(model.site_bodyid[site])
            jp = np.zeros((3, model.nv))
            mujoco.mj_jacSite(model, data, jp, None, site)
            jd = np.zeros((3, model.nv))
            mujoco.mj_jacDot(model, data, jd, None, data.site_xpos[site], body)
            jac.append(jp)
            jacdot_v.append(jd @ data.qvel)
        rows.append(jac[0] - jac[1])
        bias.append(jacdot_v[0] - jacdot_v[1])
    return np.vstack(rows), np.concatenate(bias)


def rigid_slide_accelerations(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    q: Any,
    S: Any,
    F: Any,
    *,
    params: Params | None = None,
) -> np.ndarray:
    """Leg accelerations (3,) (m/s^2) of the RIGID loops, from MuJoCo's own quantities.

    Solves ``[M J^T; J 0] [qacc; -lambda] = [tau; -J_dot qvel]`` with MuJoCo's joint-space inertia
    (``mj_fullM``), ``tau = qfrc_actuator + qfrc_passive - qfrc_bias`` (gravcomp is passive) and
    the connect Jacobians from ``mj_jacSite``/``mj_jacDot``. Independent of the constraint
    softness (solref/solimp/invweight), so it separates MuJoCo's rigid-body algorithms from its
    constraint model.
    """
    apply_leg_forces(model, data, F)
    set_state(model, data, q, S, params=params)
    ix = ModelIndex.of(model)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    J, jdv = _loop_jacobians(model, data, ix)
    tau = data.qfrc_actuator + data.qfrc_passive - data.qfrc_bias
    nc = J.shape[0]
    K = np.block([[M, J.T], [J, np.zeros((nc, nc))]])
    sol = np.linalg.solve(K, np.concatenate([tau, -jdv]))
    return sol[ix.slide_dof].copy()


def inverse_leg_forces(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    q: Any,
    S: Any,
    S_dot: Any,
    *,
    params: Params | None = None,
) -> tuple[np.ndarray, float]:
    """Leg forces F (3,) (N) that give leg accelerations ``S_dot``, from ``mj_inverse``.

    The joint accelerations are the rigid-loop ones with slide accelerations ``S_dot``
    (``J qacc = -J_dot qvel``); ``mj_inverse`` with constraints disabled gives the generalised
    forces ``qfrc_inverse``, and ``[A_act; J]^T [F; lambda] = qfrc_inverse`` is solved by least
    squares (``A_act`` selects the slide dofs, gear 1).

    ``mj_inverse`` runs on a private copy of ``model`` with the constraints disabled: the
    caller's model is never modified, so other threads may step it meanwhile.

    Returns:
        ``F`` and the least-squares residual norm (N or N m), ~0 when MuJoCo agrees that the
        loops transmit the motion with forces along the legs only.
    """
    S_dot_a = vector(S_dot, 3, "S_dot")
    set_state(model, data, q, S, params=params)
    ix = ModelIndex.of(model)
    J, jdv = _loop_jacobians(model, data, ix)
    nv = model.nv
    # qacc: slide rows fixed, loop rows satisfied
    sel = np.zeros((3, nv))
    sel[np.arange(3), ix.slide_dof] = 1.0
    A = np.vstack([sel, J])
    qacc = np.linalg.solve(A, np.concatenate([S_dot_a, -jdv]))
    unconstrained = copy.copy(model)
    unconstrained.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    data.qacc[:] = qacc
    mujoco.mj_inverse(unconstrained, data)
    qfrc = data.qfrc_inverse.copy()
    # mj_inverse puts passive forces (gravcomp) on the left: qfrc_inverse = M a + bias - passive
    sol, *_ = np.linalg.lstsq(A.T, qfrc, rcond=None)
    residual = float(np.linalg.norm(A.T @ sol - qfrc))
    return sol[:3].copy(), residual


def natural_complement(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """MuJoCo's natural orthogonal complement N (6, 3) at the current qpos: ``q_dot = N S``.

    The loop-consistent joint velocities are the null space of the connect Jacobians
    (``mj_jacSite``), parametrised by the slide rates: ``qvel = G S`` with
    ``[A_slide; J] G = [I; 0]``. The platform's world velocity ``[v; omega]`` follows from
    ``mj_jacBody``, and ``q_dot = [v; E^-1 omega]`` (Euler-angle rates). Runs ``mj_kinematics``
    and ``mj_comPos`` on ``data`` (qvel is not used).
    """

    ix = ModelIndex.of(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    J, _ = _loop_jacobians(model, data, ix)
    sel = np.zeros((3, model.nv))
    sel[np.arange(3), ix.slide_dof] = 1.0
    G = np.linalg.solve(np.vstack([sel, J]), np.vstack([np.eye(3), np.zeros((J.shape[0], 3))]))
    jp = np.zeros((3, model.nv))
    jr = np.zeros((3, model.nv))
    mujoco.mj_jacBody(model, data, jp, jr, ix.platform)
    eul = kin.euler_angles(data.xmat[ix.platform].reshape(3, 3))
    return np.vstack([jp @ G, np.linalg.solve(kin.euler_rate_matrix(eul), jr @ G)])
