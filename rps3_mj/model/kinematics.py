"""Closed-form inverse kinematics, Jacobians and guarded Newton forward kinematics of the 3-RPS.

Conventions (README, "Conventions"):

* Base frame XYZ at the base centre, Z up, X toward the revolute joint P1; SI units, radians.
* Pose ``q = [Xc, Yc, Zc, phi, theta, psi]`` (m, rad): platform centre C in the base frame and
  x-y-z Euler angles, ``T = Rx(phi) Ry(theta) Rz(psi)`` maps body (xyz) to base (XYZ) components.
* Independent coordinates ``x = (phi, theta, Zc)``; ``Xc, Yc, psi`` follow from the loop
  closure, eqs. (8)-(10) of the paper.
* Leg i (i = 1, 2, 3) joins ``P_i = R (cos a_i, sin a_i, 0)`` to
  ``B_i = C + T b_i``, ``b_i = r (cos a_i, sin a_i, 0)``, ``a_i = 0, 120, 240 deg``.
  Its revolute axis ``u_i = (-sin a_i, cos a_i, 0)`` is tangent to the base circle, so B_i stays
  in the plane ``u_i . B = 0``.
* Pseudo-velocity ``S = l_dot`` (leg extension rates, m/s).

Every function takes arrays with arbitrary leading batch dimensions: ``(..., 3)`` for x or
leg quantities, ``(..., 6)`` for poses, and returns arrays with the same leading dimensions.

These are the validated entry points over the physics core :mod:`rps3_mj.model.core`, which
computes every quantity of a state once (input checks happen here, the core does none). Forward
kinematics (:func:`forward_kinematics`, :func:`task_from_legs`) is one guarded, batched Newton
iteration in x. Nothing here imports MuJoCo.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj import inputs
from rps3_mj.errors import ForwardKinematicsError, SingularityError
from rps3_mj.model import checks, core
from rps3_mj.model.params import Params

__all__ = [
    "LEG_ANGLES",
    "X_INDEX",
    "X_NAMES",
    "X_UNITS",
    "ball_accelerations",
    "ball_positions",
    "ball_velocities",
    "base_points",
    "body_rate_matrix",
    "check_pose",
    "check_workspace",
    "constraint_jacobian",
    "constraint_residual",
    "euler_angles",
    "euler_rate_bias",
    "euler_rate_matrix",
    "forward_kinematics",
    "full_pose",
    "full_pose_accelerations",
    "full_pose_rates",
    "home_pose",
    "inverse_jacobian",
    "leg_accelerations",
    "leg_jacobian",
    "leg_lengths",
    "leg_rates",
    "leg_unit_vectors",
    "leg_vectors",
    "natural_complement",
    "natural_complement_rate",
    "plane_constraint_jacobian",
    "platform_points",
    "reachability_bound",
    "revolute_axes",
    "rotation",
    "task_from_legs",
    "task_jacobian",
]

#: Angular positions a_i of legs 1, 2, 3 on the base and platform circles (rad).
LEG_ANGLES = np.deg2rad([0.0, 120.0, 240.0])
#: Indices of the independent coordinates (phi, theta, Zc) inside q.
X_INDEX = (3, 4, 2)
_XI = list(X_INDEX)
#: Names of the independent coordinates x, in order (the one spelling: column names,
#: dictionary keys, messages).
X_NAMES = ("phi", "theta", "Zc")
#: SI units of the independent coordinates x (in the names of columns that carry them).
X_UNITS = ("rad", "rad", "m")

#: Default bound on the condition number of the (column-scaled) inverse Jacobian.
COND_MAX = checks.COND_MAX


def _pose(
    q: ArrayLike, params: Params, what: int, vel: ArrayLike | None = None, vel_name: str = "S"
) -> tuple[NDArray[np.float64], core.Data]:
    """Validated q (and rates) -> (q array, filled data)."""
    qa = inputs.batch(q, 6, "q")
    va = None
    if vel is not None:
        va = inputs.batch(vel, np.shape(vel)[-1] if np.ndim(vel) else 3, vel_name)
        inputs.same_batch(qa, va, "q", vel_name)
    return qa, core.fill(core.model(params), qa, va, what=what)


# --------------------------------------------------------------------------------------------
# rotations
# --------------------------------------------------------------------------------------------
def _trig(e: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    return (
        np.cos(e[..., 0]),
        np.sin(e[..., 0]),
        np.cos(e[..., 1]),
        np.sin(e[..., 1]),
        np.cos(e[..., 2]),
        np.sin(e[..., 2]),
    )


def _matrix(rows: tuple[Any, ...], batch: tuple[int, ...]) -> NDArray[np.float64]:
    out = np.empty(batch + (3, 3))
    for i in range(3):
        for j in range(3):
            out[..., i, j] = rows[i][j]
    return out


def rotation(eul: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix ``T = Rx(phi) Ry(theta) Rz(psi)`` (eq. 1), body -> base frame.

    Args:
        eul: (..., 3) Euler angles [phi, theta, psi] (rad).

    Returns:
        (..., 3, 3) rotation matrices.
    """
    e = np.asarray(eul, dtype=float)
    return _matrix(core.rotation_rows(*_trig(e)), e.shape[:-1])


def euler_angles(T: ArrayLike) -> NDArray[np.float64]:
    """x-y-z Euler angles of a rotation matrix, the inverse of :func:`rotation`.

    Args:
        T: (..., 3, 3) rotation matrices ``Rx(phi) Ry(theta) Rz(psi)``.

    Returns:
        (..., 3) [phi, theta, psi] (rad), with ``|theta|`` <= pi/2 (unique for ``|theta|`` < pi/2).
    """
    Ta = np.asarray(T, dtype=float)
    phi = np.arctan2(-Ta[..., 1, 2], Ta[..., 2, 2])
    theta = np.arctan2(Ta[..., 0, 2], np.hypot(Ta[..., 1, 2], Ta[..., 2, 2]))
    psi = np.arctan2(-Ta[..., 0, 1], Ta[..., 0, 0])
    return np.stack([phi, theta, psi], axis=-1)


def euler_rate_matrix(eul: ArrayLike) -> NDArray[np.float64]:
    """Matrix E of eq. (2): base-frame angular velocity ``omega = E [phi', theta', psi']``.

    Args:
        eul: (..., 3) Euler angles [phi, theta, psi] (rad).

    Returns:
        (..., 3, 3).
    """
    e = np.asarray(eul, dtype=float)
    cf, sf, ct, st, _, _ = _trig(e)
    return _matrix(core.euler_rate_rows(cf, sf, ct, st), e.shape[:-1])


def euler_rate_bias(eul: ArrayLike, eul_dot: ArrayLike) -> NDArray[np.float64]:
    """``E_dot eul_dot``: the velocity-dependent part of the angular acceleration, eq. (3).

    ``alpha = E eul_ddot + euler_rate_bias(eul, eul_dot)`` in the base frame (rad/s^2).
    """
    e = np.asarray(eul, dtype=float)
    ed = np.asarray(eul_dot, dtype=float)
    cf, sf, ct, st, _, _ = _trig(e)
    b = core.euler_rate_bias_terms(cf, sf, ct, st, ed[..., 0], ed[..., 1], ed[..., 2])
    out = np.empty(np.broadcast_shapes(e.shape, ed.shape))
    for k in range(3):
        out[..., k] = b[k]
    return out


def body_rate_matrix(eul: ArrayLike) -> NDArray[np.float64]:
    """``E_b = T^T E``: body-frame angular velocity ``omega_b = E_b [phi', theta', psi']``."""
    e = np.asarray(eul, dtype=float)
    _, _, ct, st, cp, sp = _trig(e)
    return _matrix(core.body_rate_rows(ct, st, cp, sp), e.shape[:-1])


# --------------------------------------------------------------------------------------------
# geometry
# --------------------------------------------------------------------------------------------
_UNIT_RING = np.stack([np.cos(LEG_ANGLES), np.sin(LEG_ANGLES), np.zeros(3)], axis=-1)
_UNIT_RING.setflags(write=False)
_AXES = np.stack([-np.sin(LEG_ANGLES), np.cos(LEG_ANGLES), np.zeros(3)], axis=-1)
_AXES.setflags(write=False)


def base_points(params: Params) -> NDArray[np.float64]:
    """(3, 3) revolute-joint positions P_i (rows, base frame, m)."""
    return params.R * _UNIT_RING


def platform_points(params: Params) -> NDArray[np.float64]:
    """(3, 3) ball-joint positions b_i (rows, platform body frame, m)."""
    return params.r * _UNIT_RING


def revolute_axes() -> NDArray[np.float64]:
    """(3, 3) unit revolute axes u_i (rows, base frame), tangent to the base circle."""
    return _AXES.copy()


def home_pose(params: Params, Zc: float = 0.5) -> NDArray[np.float64]:
    """(6,) level home pose ``q = [0, 0, Zc, 0, 0, 0]`` (default Zc = 0.5 m).

    At the paper's parameters the legs are then ``sqrt((R - r)^2 + Zc^2) = 0.51 m`` long and
    inclined 11 degrees inward. This is the default forward-kinematics guess.
    """
    return np.array([0.0, 0.0, float(Zc), 0.0, 0.0, 0.0])


def _task(
    x: ArrayLike,
    params: Params,
    what: int,
    xd: ArrayLike | None = None,
    xdd: ArrayLike | None = None,
) -> core.Data:
    """Validated x (and rates) -> filled data; WorkspaceError outside the domain."""
    xa = inputs.batch(x, 3, "x")
    xda = None if xd is None else inputs.batch(xd, 3, "xd")
    if xda is not None:
        inputs.same_batch(xa, xda, "x", "xd")
    d = core.fill(core.model(params), xa, xda, task=True, what=what)
    checks.domain(d, np.broadcast_to(xa, d.shape + (3,)))
    return d


def full_pose(x: ArrayLike, params: Params) -> NDArray[np.float64]:
    """Full pose from the independent coordinates, eqs. (8)-(10).

    Args:
        x: (..., 3) [phi, theta (rad), Zc (m)].
        params: manipulator parameters.

    Returns:
        (..., 6) q = [Xc, Yc, Zc, phi, theta, psi] with
        ``psi = atan2(-sin(phi) sin(theta), cos(phi) + cos(theta))``,
        ``Xc = r/2 (t11 - t22)``, ``Yc = -r t21``.

    Raises:
        ValueError: wrong shape or non-finite x (e.g. "x must be finite; x[0] is nan").
        WorkspaceError: ``cos(phi) + cos(theta) <= 0`` (the loop closure has no solution on
            this branch) or ``Zc <= 0`` (platform at or below the base).
    """
    return _task(x, params, core.POSE).q


def full_pose_rates(
    x: ArrayLike, xd: ArrayLike, params: Params
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pose and pose rates from independent coordinates and their rates.

    Args:
        x: (..., 3) [phi, theta, Zc]; xd: (..., 3) their rates (rad/s, m/s).

    Returns:
        q (..., 6) and qd (..., 6) = [Xc', Yc', Zc', phi', theta', psi'], the dependent rates
        solved from the time derivative of the loop-closure constraints.
    """
    xda = inputs.batch(xd, 3, "xd")
    d = _task(x, params, core.POSE, xda)
    return d.q, d.qd


def full_pose_accelerations(
    x: ArrayLike, xd: ArrayLike, xdd: ArrayLike, params: Params
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Pose, rates and accelerations from the independent coordinates and their derivatives.

    Args:
        x, xd, xdd: (..., 3) [phi, theta, Zc] and first and second time derivatives.

    Returns:
        q, qd, qdd (..., 6); the dependent accelerations are solved from the second time
        derivative of the plane constraints ``u_i . B_i = 0``: ``q'' = dq/dx x'' + q''(x''=0)``.
    """
    xda = inputs.batch(xd, 3, "xd")
    xdda = inputs.batch(xdd, 3, "xdd")
    d = _task(x, params, core.POSE | core.ALL, xda)
    qdd = (d.Q @ xdda[..., None])[..., 0] + d.qdd0
    return d.q, d.qd, qdd


def ball_positions(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3, 3) ball-joint positions ``B_i = C + T b_i`` (rows i, base frame, m), eq. (4)."""
    return _pose(q, params, core.ALL)[1].B


def leg_vectors(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3, 3) leg vectors ``L_i = B_i - P_i`` (rows, base frame, m), eq. (5)."""
    return _pose(q, params, core.ALL)[1].L


def leg_lengths(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3) leg lengths ``l_i = |B_i - P_i|`` (m), eq. (6).

    Raises:
        WorkspaceError: a leg outside the stroke limits ``params.l_min/l_max`` (when set).
    """
    d = _pose(q, params, core.DIAG)[1]
    checks.stroke(d.l, d.model)
    return d.l


def leg_unit_vectors(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3, 3) leg unit vectors ``n_i = L_i / l_i`` (rows, base frame), eq. (7)."""
    return _pose(q, params, core.ALL)[1].n


def ball_velocities(q: ArrayLike, qd: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3, 3) ball-joint velocities ``B_i' = C' + omega x T b_i`` (base frame, m/s), eq. 11.

    Args:
        q: (..., 6) pose; qd: (..., 6) pose rates [Xc', Yc', Zc', phi', theta', psi'].
    """
    inputs.batch(qd, 6, "qd")
    return _pose(q, params, core.ALL, qd, "qd")[1].Bd


def leg_rates(q: ArrayLike, qd: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3) leg extension rates ``S = l' = B_i' . n_i`` (m/s), eqs. (12)-(13)."""
    inputs.batch(qd, 6, "qd")
    return _pose(q, params, core.POSE, qd, "qd")[1].S


def _fill_accelerations(q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, params: Params) -> core.Data:
    """Validated (q, q', q'') -> the core's per-state data with accelerations (one fill)."""
    qa = inputs.batch(q, 6, "q")
    qda = inputs.batch(qd, 6, "qd")
    qdda = inputs.batch(qdd, 6, "qdd")
    inputs.same_batch(qa, qda, "q", "qd")
    inputs.same_batch(qa, qdda, "q", "qdd")
    return core.fill(core.model(params), qa, qda, qdd=qdda, what=core.DIAG)


def leg_accelerations(
    q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, params: Params
) -> NDArray[np.float64]:
    """(..., 3) leg accelerations ``l'' = B_i'' . n_i + B_i' . n_i'`` (m/s^2), eqs. (16)-(18).

    Uses the corrected eqs. (17)-(18): ``n_i' = (B_i' - (B_i' . n_i) n_i) / l_i`` (P_i fixed),
    so ``B_i' . n_i' = (|B_i'|^2 - (B_i' . n_i)^2) / l_i``.

    Args:
        q, qd, qdd: (..., 6) pose, pose rates and pose accelerations (Euler-angle rates).
    """
    return _fill_accelerations(q, qd, qdd, params).l_ddot


def ball_accelerations(
    q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, params: Params
) -> NDArray[np.float64]:
    """(..., 3, 3) ball-joint accelerations ``B_i'' = C'' + alpha x T b_i + w x (w x T b_i)``
    (base frame, m/s^2), with ``alpha = E eul'' + E_dot eul'`` (eq. 3).

    Args:
        q, qd, qdd: (..., 6) pose, pose rates and pose accelerations (Euler-angle rates).
    """
    return _fill_accelerations(q, qd, qdd, params).B_ddot


# --------------------------------------------------------------------------------------------
# constraints and Jacobians
# --------------------------------------------------------------------------------------------
def constraint_residual(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3) signed distance of each ball joint B_i from its leg plane ``u_i . B_i`` (m).

    Zero on the constraint manifold; these three plane conditions are equivalent to eqs.
    (8)-(10).
    """
    return _pose(q, params, core.DIAG)[1].res


def leg_jacobian(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """W = dl/dq of eq. (14), (..., 3, 6): ``l' = W q'`` with Euler-angle rates in q'.

    Row i is ``[n_i^T, (T b_i x n_i)^T E]``; the ``E`` factor makes W a derivative with respect
    to the Euler angles (without it, N^T W^T = I of eq. (35) fails).
    """
    return _pose(q, params, core.ALL)[1].W


def plane_constraint_jacobian(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3, 6) Jacobian of the plane constraints ``u_i . B_i = 0`` with respect to q."""
    return _pose(q, params, core.ALL)[1].A_plane


def constraint_jacobian(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """Rows 4-6 of the paper's inverse Jacobian, eq. (15), (..., 3, 6).

    Row 4 is ``-2 d/dq [Xc - r/2 (t11 - t22)]``, row 5 ``d/dq [Yc - r cos(theta) sin(psi)]``
    (eq. 9 with t21 = t12 on the manifold), row 6 ``d/dq [psi - atan(...)]`` of eq. (10)
    scaled by ``((C phi + C theta)^2 + S^2 phi S^2 theta) / (1 + C phi C theta)``.
    """
    return _pose(q, params, core.ALL)[1].A_paper


def inverse_jacobian(
    q: ArrayLike, params: Params, *, cond_max: float = COND_MAX
) -> NDArray[np.float64]:
    """The paper's 6x6 inverse Jacobian J^-1 of eq. (15), (..., 6, 6).

    Rows 1-3 are W (eq. 14), rows 4-6 the time derivatives of the constraints
    (:func:`constraint_jacobian`): ``J^-1 q' = [S; 0]`` on the constraint manifold.

    Raises:
        SingularityError: the condition number of J^-1 (columns scaled to a common length
            unit, angles times r) exceeds ``cond_max``.
    """
    qa, d = _pose(q, params, core.ALL | core.COND)
    checks.conditioning(d, qa, cond_max)
    return d.Jinv


def natural_complement(
    q: ArrayLike, params: Params, *, cond_max: float = COND_MAX
) -> NDArray[np.float64]:
    """Natural orthogonal complement N (..., 6, 3): first three columns of ``J = (J^-1)^-1``.

    ``q' = N S`` (eq. 26), ``W N = I`` (so ``N^T W^T = I``, eq. 35) and ``A N = 0``. Computed
    as ``N = (dq/dx) J_x^-1`` with dq/dx from the plane constraints (the same N on the
    manifold).

    Raises:
        SingularityError: as :func:`inverse_jacobian`.
    """
    qa, d = _pose(q, params, core.ALL | core.COND)
    checks.conditioning(d, qa, cond_max)
    return d.N


def natural_complement_rate(
    q: ArrayLike, S: ArrayLike, params: Params, *, N: ArrayLike | None = None
) -> NDArray[np.float64]:
    """``N_dot S`` (..., 6): the velocity part of ``q'' = N S' + N_dot S`` (eq. 29).

    The pose acceleration at ``S' = 0``: the dependent accelerations from the second time
    derivative of the plane constraints, minus ``N J_x_dot x_dot``.

    Args:
        q: (..., 6) pose; S: (..., 3) leg rates (m/s).
        N: accepted for compatibility (the core computes N with everything else); when it is
            None the conditioning of J^-1 is checked as in :func:`natural_complement`.
    """
    qa = inputs.batch(q, 6, "q")
    Sa = inputs.batch(S, 3, "S")
    inputs.same_batch(qa, Sa, "q", "S")
    d = core.fill(core.model(params), qa, Sa, what=core.ALL | core.COND)
    if N is None:
        checks.conditioning(d, qa, COND_MAX)
    return d.NdS


def task_jacobian(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """J_x = dl/dx (..., 3, 3) on the manifold, x = (phi, theta, Zc): ``S = J_x x'``.

    The inverse of the x-rows of N.

    Raises:
        SingularityError: as :func:`inverse_jacobian`, or when J_x itself is singular.
    """
    qa, d = _pose(q, params, core.TASK | core.COND)
    checks.conditioning(d, qa, COND_MAX)
    Jx = d.Jx
    with np.errstate(all="ignore"):
        c = np.linalg.cond(Jx)
    if np.any(~(c <= COND_MAX)):
        raise SingularityError(
            f"task Jacobian is singular (condition number {np.max(c):.3g})", cond=float(np.max(c))
        )
    return Jx


# --------------------------------------------------------------------------------------------
# workspace
# --------------------------------------------------------------------------------------------
def check_workspace(
    q: ArrayLike, params: Params, *, manifold_tol: float = 1e-6, cond_max: float = COND_MAX
) -> None:
    """Raise if a pose is outside the workspace; return None otherwise.

    Checks, in order: finite (..., 6) input; ``Zc > 0``; ``cos(phi) + cos(theta) > 0``;
    distance of every B_i from its leg plane ``<= manifold_tol`` (m); stroke limits; the
    conditioning of J^-1.

    Raises:
        ValueError: wrong shape or non-finite input.
        WorkspaceError: below the base, no loop-closure solution, off the constraint manifold,
            or a leg out of its stroke.
        SingularityError: J^-1 (near) singular.
    """
    qa, d = _pose(q, params, core.COND)
    _judge(d, qa, manifold_tol)
    checks.conditioning(d, qa, cond_max)


def check_pose(q: ArrayLike, params: Params, *, manifold_tol: float = 1e-6) -> None:
    """:func:`check_workspace` without the conditioning check of J^-1."""
    qa, d = _pose(q, params, core.DIAG)
    _judge(d, qa, manifold_tol)


def _judge(d: core.Data, qa: NDArray[np.float64], manifold_tol: float) -> None:
    checks.domain(d, np.broadcast_to(qa, d.shape + (6,))[..., _XI])
    checks.manifold(d, manifold_tol)
    checks.stroke(d.l, d.model)


# --------------------------------------------------------------------------------------------
# forward kinematics
# --------------------------------------------------------------------------------------------
def reachability_bound(l: ArrayLike, params: Params) -> tuple[float, str]:
    """A cheap necessary condition for leg lengths ``l`` (3,) to be reachable at all.

    The ball joints form an equilateral triangle of side sqrt(3) r, the revolute joints one of
    side sqrt(3) R, so by the triangle inequality every pair of legs needs
    ``l_i + l_j >= sqrt(3) |R - r|`` and ``|l_i - l_j| <= sqrt(3) (R + r)``.

    Returns:
        (shortfall in m, explanation): shortfall <= 0 when the condition holds.
    """
    la = np.asarray(l, dtype=float)
    lo = math.sqrt(3.0) * abs(params.R - params.r)
    hi = math.sqrt(3.0) * (params.R + params.r)
    worst, why = -math.inf, ""
    for i, j in ((0, 1), (1, 2), (0, 2)):
        s, dif = float(la[i] + la[j]), float(abs(la[i] - la[j]))
        if lo - s > worst:
            worst, why = (
                lo - s,
                (
                    f"l{i + 1} + l{j + 1} = {s:.4g} m < sqrt(3) |R - r| = "
                    f"{lo:.4g} m (the legs are too short to span the revolute "
                    f"joints and the ball joints)"
                ),
            )
        if dif - hi > worst:
            worst, why = (
                dif - hi,
                (
                    f"|l{i + 1} - l{j + 1}| = {dif:.4g} m > sqrt(3) (R + r) = "
                    f"{hi:.4g} m (the legs differ more than the geometry "
                    f"allows)"
                ),
            )
    return worst, why


def _solve_task(
    m: core.Model,
    l: NDArray[np.float64],
    x0: NDArray[np.float64],
    *,
    tol: float,
    max_iter: int,
    max_step: float,
) -> tuple[core.Data, int, float]:
    """Guarded Newton on ``l(x) = l`` in x = (phi, theta, Zc) (batched, no input checks).

    Returns the data filled at the solution (POSE and TASK groups at zero rates: x, q, l,
    J_x, J_x^-1), the iterations taken and the final max residual (m).
    """
    x = np.array(np.broadcast_to(x0, l.shape), dtype=float)
    d = core.fill(m, x, task=True, what=core.TASK | core.POSE)
    det0 = d.det_Jx
    if np.any(~(np.abs(det0) > 0.0)):
        raise ForwardKinematicsError(
            "the forward-kinematics guess is a singular configuration (det J_x = 0); start "
            "from another guess",
            residual=float("inf"),
            iterations=0,
            q=x,
        )
    sign0 = np.sign(det0)
    res = math.inf
    it = 0
    while True:
        r = d.l - l
        resn = np.max(np.abs(r), axis=-1)
        res = float(np.max(resn)) if resn.size else 0.0
        if res <= tol:
            break
        if it == max_iter:
            worst = int(np.argmax(resn.reshape(-1))) if resn.ndim else 0
            lw = l.reshape(-1, 3)[worst]
            short, why = reachability_bound(lw, m.params if m.shape == () else m.params[0])
            hint = (
                f"; the leg lengths {lw.tolist()} m are outside the reachable set: {why}"
                if short > 0.0
                else "; the leg lengths may be outside the reachable set, or the guess too far "
                "from the pose"
            )
            raise ForwardKinematicsError(
                f"forward kinematics did not converge in {max_iter} iterations: residual "
                f"{res:.3g} m > tol {tol:g} m{hint}",
                residual=res,
                iterations=max_iter,
                q=_q_or_none(m, x),
            )
        it += 1
        with np.errstate(all="ignore"):
            dx = (d.Jx_inv @ r[..., None])[..., 0]
        big = np.max(np.abs(dx), axis=-1, keepdims=True)
        dx = dx * np.minimum(1.0, max_step / np.maximum(big, 1e-300))
        dx[resn <= tol] = 0.0
        x = x - dx
        if not np.all(np.isfinite(x)):
            raise ForwardKinematicsError(
                f"forward kinematics diverged (non-finite iterate) at iteration {it}",
                residual=float("inf"),
                iterations=it,
                q=None,
            )
        d = core.fill(m, x, task=True, what=core.TASK | core.POSE)
    # polish: one more Newton step from the converged iterate (quadratic convergence takes the
    # residual from <= tol to rounding level), then the data at the polished x
    with np.errstate(all="ignore"):
        x = x - (d.Jx_inv @ r[..., None])[..., 0]
    d = core.fill(m, x, task=True, what=core.TASK | core.POSE)
    below = x[..., 2] <= 0.0
    if np.any(below) or np.any(d.den <= 0.0):
        raise ForwardKinematicsError(
            "forward kinematics converged to another assembly mode (platform at or below the "
            "base, or cos(phi)+cos(theta) <= 0); start from a guess closer to the true pose",
            residual=res,
            iterations=it,
            q=_q_or_none(m, x),
        )
    if np.any(np.sign(d.det_Jx) != sign0):
        raise ForwardKinematicsError(
            "forward kinematics crossed a singularity (sign of det J_x differs from the "
            "guess's): the result is another assembly mode; start from a closer guess",
            residual=res,
            iterations=it,
            q=_q_or_none(m, x),
        )
    return d, it, res


def _q_or_none(m: core.Model, x: NDArray[np.float64]) -> NDArray[np.float64] | None:
    with np.errstate(all="ignore"):
        return core.fill(m, x, task=True, what=core.POSE).q


def _check_lengths(l: ArrayLike, name: str = "l") -> NDArray[np.float64]:
    la = inputs.batch(l, 3, name)
    if np.any(la <= 0.0):
        i = checks.first(la <= 0.0)
        raise ValueError(
            f"leg lengths must be positive; {name}[{', '.join(map(str, i))}] is {float(la[i])}"
        )
    return la


def _check_reachable(la: NDArray[np.float64], params: Params) -> None:
    flat = la.reshape(-1, 3)
    for k, lk in enumerate(flat):
        short, why = reachability_bound(lk, params)
        if short > 0.0:
            where = f" at batch index {k}" if la.ndim > 1 else ""
            raise ForwardKinematicsError(
                f"leg lengths {lk.tolist()} m{where} are outside the reachable set of this "
                f"geometry: {why}",
                residual=short,
                iterations=0,
                q=None,
            )


def forward_kinematics(
    l: ArrayLike,
    params: Params,
    guess: ArrayLike | None = None,
    *,
    tol: float = 1e-12,
    max_iter: int = 50,
    max_step: float = 0.2,
) -> NDArray[np.float64]:
    """Forward kinematics: the pose with leg lengths ``l`` (eqs. 19-20), by guarded Newton.

    Newton's method on ``l(full_pose(x)) = l`` in the independent coordinates x (so every
    iterate is on the constraint manifold), iteration matrix J_x = dl/dx. Steps are limited to
    ``max_step`` (m or rad, infinity norm) so that Newton does not leap between assembly modes.

    Args:
        l: (..., 3) leg lengths (m).
        params: manipulator parameters.
        guess: (6,) or (..., 6) initial pose; default :func:`home_pose`.
        tol: convergence threshold on ``max |l(q) - l|`` (m).
        max_iter: iteration limit.
        max_step: step limit (m / rad).

    Returns:
        (..., 6) pose q.

    Raises:
        ValueError: wrong shape, non-finite or non-positive lengths.
        ForwardKinematicsError: lengths outside the reachable set (a cheap triangle-inequality
            bound, :func:`reachability_bound`); no convergence within ``max_iter``; a singular
            guess; or convergence to another assembly mode (platform at or below the base,
            ``cos(phi) + cos(theta) <= 0``, or the sign of det(J_x) differs from the guess's,
            i.e. a singularity was crossed). Carries ``residual``, ``iterations`` and ``q``.
    """
    la = _check_lengths(l)
    g0 = home_pose(params) if guess is None else inputs.batch(guess, 6, "guess")
    _check_reachable(la, params)
    batch = np.broadcast_shapes(la.shape, g0.shape[:-1] + (3,))
    la = np.broadcast_to(la, batch)
    d, _, _ = _solve_task(
        core.model(params), la, g0[..., _XI], tol=tol, max_iter=max_iter, max_step=max_step
    )
    return d.q


def task_from_legs(
    l: ArrayLike,
    S: ArrayLike,
    params: Params,
    guess: ArrayLike,
    *,
    tol: float = 1e-12,
    max_iter: int = 20,
    max_step: float = 0.2,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Leg encoders to the task state: ``x`` with ``l(x) = l`` (guarded Newton from ``guess``,
    as :func:`forward_kinematics`), then ``x_dot = J_x^-1 S``. Batched.

    From a guess one control period old, 1-2 iterations reach ``tol``.

    Args:
        l: (..., 3) measured leg lengths (m); S: (..., 3) measured leg rates (m/s).
        params: the estimator's parameters.
        guess: (..., 3) x guess [phi, theta (rad), Zc (m)].

    Returns:
        x (..., 3), x_dot (..., 3).

    Raises:
        ValueError, ForwardKinematicsError: as :func:`forward_kinematics`.
    """
    la = _check_lengths(l)
    Sa = inputs.batch(S, 3, "S")
    ga = inputs.batch(guess, 3, "guess")
    batch = np.broadcast_shapes(la.shape, Sa.shape, ga.shape)
    la = np.broadcast_to(la, batch)
    Sa = np.broadcast_to(Sa, batch)
    _check_reachable(la, params)
    d, _, _ = _solve_task(core.model(params), la, ga, tol=tol, max_iter=max_iter, max_step=max_step)
    return d.x, (d.Jx_inv @ Sa[..., None])[..., 0]
