"""ORACLE (tests only): the batched kinematics as they were before the physics core (commit a661523).

Slow and obvious: every quantity from its own numpy expression, each function recomputing what
it needs. tests/ compare the core (rps3_mj.model.core) against it. Not part of the library.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj import ForwardKinematicsError, Params, SingularityError, WorkspaceError

__all__ = [
    "LEG_ANGLES",
    "X_INDEX",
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
    "revolute_axes",
    "rotation",
    "task_jacobian",
]

#: Angular positions a_i of legs 1, 2, 3 on the base and platform circles (rad).
LEG_ANGLES = np.deg2rad([0.0, 120.0, 240.0])
#: Indices of the independent coordinates (phi, theta, Zc) inside q.
X_INDEX = (3, 4, 2)

#: Default bound on the condition number of the (column-scaled) inverse Jacobian.
COND_MAX = 1e8


# --------------------------------------------------------------------------------------------
# input checking
# --------------------------------------------------------------------------------------------
def _as_array(a: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    """``a`` as a float array with trailing dimension ``n``; ValueError otherwise."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise ValueError(f"trailing dimension of {name} must be {n}, got shape {np.shape(a)}")
    if not np.all(np.isfinite(arr)):
        idx = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} must be finite, got {arr[tuple(idx)]!r} at index {tuple(idx)}")
    return arr


def _same_batch(a: NDArray, b: NDArray, na: str, nb: str) -> None:
    if a.shape[:-1] != b.shape[:-1]:
        try:
            np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
        except ValueError:
            raise ValueError(
                f"batch shapes of {na} {a.shape[:-1]} and {nb} {b.shape[:-1]} do not broadcast"
            ) from None


def _cross(a: NDArray, b: NDArray) -> NDArray:
    """Cross product over the last axis with broadcasting (np.cross is ~10x slower on tiny
    arrays because of its axis handling)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _first(mask: NDArray[np.bool_]) -> tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(mask)[0])


# --------------------------------------------------------------------------------------------
# rotations
# --------------------------------------------------------------------------------------------
def rotation(eul: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix ``T = Rx(phi) Ry(theta) Rz(psi)`` (eq. 1), body -> base frame.

    Args:
        eul: (..., 3) Euler angles [phi, theta, psi] (rad).

    Returns:
        (..., 3, 3) rotation matrices.
    """
    e = np.asarray(eul, dtype=float)
    cf, sf = np.cos(e[..., 0]), np.sin(e[..., 0])
    ct, st = np.cos(e[..., 1]), np.sin(e[..., 1])
    cp, sp = np.cos(e[..., 2]), np.sin(e[..., 2])
    T = np.empty(e.shape[:-1] + (3, 3))
    T[..., 0, 0] = ct * cp
    T[..., 0, 1] = -ct * sp
    T[..., 0, 2] = st
    T[..., 1, 0] = cf * sp + sf * st * cp
    T[..., 1, 1] = cf * cp - sf * st * sp
    T[..., 1, 2] = -sf * ct
    T[..., 2, 0] = sf * sp - cf * st * cp
    T[..., 2, 1] = sf * cp + cf * st * sp
    T[..., 2, 2] = cf * ct
    return T


def euler_angles(T: ArrayLike) -> NDArray[np.float64]:
    """x-y-z Euler angles of a rotation matrix, the inverse of :func:`rotation`.

    Args:
        T: (..., 3, 3) rotation matrices ``Rx(phi) Ry(theta) Rz(psi)``.

    Returns:
        (..., 3) [phi, theta, psi] (rad), with |theta| <= pi/2 (unique for |theta| < pi/2).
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
    cf, sf = np.cos(e[..., 0]), np.sin(e[..., 0])
    ct, st = np.cos(e[..., 1]), np.sin(e[..., 1])
    E = np.zeros(e.shape[:-1] + (3, 3))
    E[..., 0, 0] = 1.0
    E[..., 0, 2] = st
    E[..., 1, 1] = cf
    E[..., 1, 2] = -sf * ct
    E[..., 2, 1] = sf
    E[..., 2, 2] = cf * ct
    return E


def euler_rate_bias(eul: ArrayLike, eul_dot: ArrayLike) -> NDArray[np.float64]:
    """``E_dot eul_dot``: the velocity-dependent part of the angular acceleration, eq. (3).

    ``alpha = E eul_ddot + euler_rate_bias(eul, eul_dot)`` in the base frame (rad/s^2).
    """
    e = np.asarray(eul, dtype=float)
    ed = np.asarray(eul_dot, dtype=float)
    cf, sf = np.cos(e[..., 0]), np.sin(e[..., 0])
    ct, st = np.cos(e[..., 1]), np.sin(e[..., 1])
    fd, td, pd = ed[..., 0], ed[..., 1], ed[..., 2]
    out = np.empty(np.broadcast_shapes(e.shape, ed.shape))
    out[..., 0] = td * pd * ct
    out[..., 1] = -fd * td * sf - fd * pd * cf * ct + td * pd * sf * st
    out[..., 2] = fd * td * cf - fd * pd * sf * ct - td * pd * cf * st
    return out


def body_rate_matrix(eul: ArrayLike) -> NDArray[np.float64]:
    """``E_b = T^T E``: body-frame angular velocity ``omega_b = E_b [phi', theta', psi']``."""
    return np.swapaxes(rotation(eul), -1, -2) @ euler_rate_matrix(eul)


# --------------------------------------------------------------------------------------------
# geometry
# --------------------------------------------------------------------------------------------
_UNIT_RING = np.stack([np.cos(LEG_ANGLES), np.sin(LEG_ANGLES), np.zeros(3)], axis=-1)
_UNIT_RING.setflags(write=False)
_AXES = np.stack([-np.sin(LEG_ANGLES), np.cos(LEG_ANGLES), np.zeros(3)], axis=-1)
_AXES.setflags(write=False)


def _ring(radius: float) -> NDArray[np.float64]:
    return radius * _UNIT_RING


def base_points(params: Params) -> NDArray[np.float64]:
    """(3, 3) revolute-joint positions P_i (rows, base frame, m)."""
    return _ring(params.R)


def platform_points(params: Params) -> NDArray[np.float64]:
    """(3, 3) ball-joint positions b_i (rows, platform body frame, m)."""
    return _ring(params.r)


def revolute_axes() -> NDArray[np.float64]:
    """(3, 3) unit revolute axes u_i (rows, base frame), tangent to the base circle."""
    return _AXES.copy()


def home_pose(params: Params, Zc: float = 0.5) -> NDArray[np.float64]:
    """(6,) level home pose ``q = [0, 0, Zc, 0, 0, 0]`` (default Zc = 0.5 m).

    At the paper's parameters the legs are then ``sqrt((R - r)^2 + Zc^2) = 0.51 m`` long and
    inclined 11 degrees inward. This is the default forward-kinematics guess.
    """
    return np.array([0.0, 0.0, float(Zc), 0.0, 0.0, 0.0])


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
        WorkspaceError: ``cos(phi) + cos(theta) <= 0`` (the loop closure has no solution on
            this branch) or ``Zc <= 0`` (platform at or below the base).
    """
    xa = _as_array(x, 3, "x")
    phi, theta, z = xa[..., 0], xa[..., 1], xa[..., 2]
    den = np.cos(phi) + np.cos(theta)
    if np.any(den <= 0.0):
        i = _first(den <= 0.0)
        raise WorkspaceError(
            f"cos(phi) + cos(theta) = {den[i]:.3g} <= 0 at x{list(i)} = {xa[i].tolist()}: the "
            f"loop-closure constraints (eq. 10) have no solution there",
            quantity="cos(phi)+cos(theta)",
            value=float(den[i]),
            index=i,
        )
    if np.any(z <= 0.0):
        i = _first(z <= 0.0)
        raise WorkspaceError(
            f"Zc = {z[i]:.3g} m <= 0 at x{list(i)}: the platform must be above the base",
            quantity="Zc",
            value=float(z[i]),
            index=i,
        )
    psi = np.arctan2(-np.sin(phi) * np.sin(theta), den)
    T = rotation(np.stack([phi, theta, psi], axis=-1))
    q = np.empty(xa.shape[:-1] + (6,))
    q[..., 0] = 0.5 * params.r * (T[..., 0, 0] - T[..., 1, 1])
    q[..., 1] = -params.r * T[..., 1, 0]
    q[..., 2] = z
    q[..., 3] = phi
    q[..., 4] = theta
    q[..., 5] = psi
    return q


def _dependent_split(q: NDArray, params: Params) -> tuple[NDArray, NDArray]:
    """Columns of the plane-constraint Jacobian for dependent (Xc, Yc, psi) and x."""
    A = plane_constraint_jacobian(q, params)
    return A[..., :, [0, 1, 5]], A[..., :, list(X_INDEX)]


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
    xda = _as_array(xd, 3, "xd")
    q = full_pose(x, params)
    batch = np.broadcast_shapes(q.shape[:-1], xda.shape[:-1])
    q = np.broadcast_to(q, batch + (6,)).copy()
    xda = np.broadcast_to(xda, batch + (3,))
    Ay, Ax = _dependent_split(q, params)
    yd = -np.linalg.solve(Ay, (Ax @ xda[..., None]))[..., 0]
    qd = _assemble(yd, xda)
    return q, qd


def _assemble(y: NDArray, xv: NDArray) -> NDArray:
    out = np.empty(np.broadcast_shapes(y.shape, xv.shape)[:-1] + (6,))
    out[..., 0] = y[..., 0]
    out[..., 1] = y[..., 1]
    out[..., 5] = y[..., 2]
    out[..., 3] = xv[..., 0]
    out[..., 4] = xv[..., 1]
    out[..., 2] = xv[..., 2]
    return out


def full_pose_accelerations(
    x: ArrayLike, xd: ArrayLike, xdd: ArrayLike, params: Params
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Pose, rates and accelerations from the independent coordinates and their derivatives.

    Args:
        x, xd, xdd: (..., 3) [phi, theta, Zc] and first and second time derivatives.

    Returns:
        q, qd, qdd (..., 6); the dependent accelerations are solved from the second time
        derivative of the plane constraints ``u_i . B_i = 0``.
    """
    xdda = _as_array(xdd, 3, "xdd")
    q, qd = full_pose_rates(x, xd, params)
    Ay, Ax = _dependent_split(q, params)
    bias = _plane_constraint_bias(q, qd, params)
    ydd = -np.linalg.solve(Ay, (Ax @ xdda[..., None])[..., 0][..., None] + bias[..., None])[..., 0]
    return q, qd, _assemble(ydd, xdda)


def ball_positions(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3, 3) ball-joint positions ``B_i = C + T b_i`` (rows i, base frame, m), eq. (4)."""
    qa = _as_array(q, 6, "q")
    T = rotation(qa[..., 3:])
    return qa[..., None, :3] + platform_points(params) @ np.swapaxes(T, -1, -2)


def leg_vectors(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3, 3) leg vectors ``L_i = B_i - P_i`` (rows, base frame, m), eq. (5)."""
    return ball_positions(q, params) - base_points(params)


def _check_stroke(l: NDArray, params: Params) -> None:
    for name, bad in (
        ("l_min", None if params.l_min is None else l < params.l_min),
        ("l_max", None if params.l_max is None else l > params.l_max),
    ):
        if bad is not None and np.any(bad):
            i = _first(bad)
            raise WorkspaceError(
                f"leg {i[-1] + 1} length {l[i]:.4g} m violates {name} = "
                f"{getattr(params, name)} m at batch index {list(i[:-1])}",
                quantity=f"leg{i[-1] + 1} length",
                value=float(l[i]),
                index=i[:-1],
            )


def leg_lengths(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3) leg lengths ``l_i = |B_i - P_i|`` (m), eq. (6).

    Raises:
        WorkspaceError: a leg outside the stroke limits ``params.l_min/l_max`` (when set).
    """
    l = np.linalg.norm(leg_vectors(q, params), axis=-1)
    _check_stroke(l, params)
    return l


def leg_unit_vectors(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3, 3) leg unit vectors ``n_i = L_i / l_i`` (rows, base frame), eq. (7)."""
    L = leg_vectors(q, params)
    return L / np.linalg.norm(L, axis=-1, keepdims=True)


def _omega(q: NDArray, qd: NDArray) -> NDArray:
    return (euler_rate_matrix(q[..., 3:]) @ qd[..., 3:, None])[..., 0]


def ball_velocities(q: ArrayLike, qd: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3, 3) ball-joint velocities ``B_i' = C' + omega x T b_i`` (base frame, m/s), eq. 11.

    Args:
        q: (..., 6) pose; qd: (..., 6) pose rates [Xc', Yc', Zc', phi', theta', psi'].
    """
    qa = _as_array(q, 6, "q")
    qda = _as_array(qd, 6, "qd")
    _same_batch(qa, qda, "q", "qd")
    rho = platform_points(params) @ np.swapaxes(rotation(qa[..., 3:]), -1, -2)  # T b_i rows
    w = _omega(qa, qda)
    return qda[..., None, :3] + _cross(w[..., None, :], rho)


def leg_rates(q: ArrayLike, qd: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3) leg extension rates ``S = l' = B_i' . n_i`` (m/s), eqs. (12)-(13)."""
    return np.sum(ball_velocities(q, qd, params) * leg_unit_vectors(q, params), axis=-1)


def leg_accelerations(
    q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, params: Params
) -> NDArray[np.float64]:
    """(..., 3) leg accelerations ``l'' = B_i'' . n_i + B_i' . n_i'`` (m/s^2), eqs. (16)-(18).

    Uses the corrected eqs. (17)-(18): ``n_i' = (B_i' - (B_i' . n_i) n_i) / l_i`` (P_i fixed),
    so ``B_i' . n_i' = (|B_i'|^2 - (B_i' . n_i)^2) / l_i``.

    Args:
        q, qd, qdd: (..., 6) pose, pose rates and pose accelerations (Euler-angle rates).
    """
    qa = _as_array(q, 6, "q")
    qda = _as_array(qd, 6, "qd")
    qdda = _as_array(qdd, 6, "qdd")
    _same_batch(qa, qda, "q", "qd")
    _same_batch(qa, qdda, "q", "qdd")
    rho = platform_points(params) @ np.swapaxes(rotation(qa[..., 3:]), -1, -2)
    w = _omega(qa, qda)
    alpha = (euler_rate_matrix(qa[..., 3:]) @ qdda[..., 3:, None])[..., 0] + euler_rate_bias(
        qa[..., 3:], qda[..., 3:]
    )
    Bd = qda[..., None, :3] + _cross(w[..., None, :], rho)
    Bdd = (
        qdda[..., None, :3]
        + _cross(alpha[..., None, :], rho)
        + _cross(w[..., None, :], _cross(w[..., None, :], rho))
    )
    L = leg_vectors(qa, params)
    l = np.linalg.norm(L, axis=-1)
    n = L / l[..., None]
    bn = np.sum(Bd * n, axis=-1)
    return np.sum(Bdd * n, axis=-1) + (np.sum(Bd * Bd, axis=-1) - bn**2) / l


# --------------------------------------------------------------------------------------------
# constraints and Jacobians
# --------------------------------------------------------------------------------------------
def constraint_residual(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3) signed distance of each ball joint B_i from its leg plane ``u_i . B_i`` (m).

    Zero on the constraint manifold; these three plane conditions are equivalent to eqs.
    (8)-(10).
    """
    return np.sum(ball_positions(q, params) * revolute_axes(), axis=-1)


def _rows(q: NDArray, vec: NDArray, params: Params) -> NDArray:
    """Rows ``[v_i^T, (T b_i x v_i)^T E]`` for the per-leg vectors ``vec`` (..., 3, 3)."""
    rho = platform_points(params) @ np.swapaxes(rotation(q[..., 3:]), -1, -2)
    out = np.empty(q.shape[:-1] + (3, 6))
    out[..., :3] = vec
    out[..., 3:] = _cross(rho, vec) @ euler_rate_matrix(q[..., 3:])
    return out


def leg_jacobian(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """W = dl/dq of eq. (14), (..., 3, 6): ``l' = W q'`` with Euler-angle rates in q'.

    Row i is ``[n_i^T, (T b_i x n_i)^T E]``; the ``E`` factor makes W a derivative with respect
    to the Euler angles (without it, N^T W^T = I of eq. (35) fails).
    """
    qa = _as_array(q, 6, "q")
    return _rows(qa, leg_unit_vectors(qa, params), params)


def plane_constraint_jacobian(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """(..., 3, 6) Jacobian of the plane constraints ``u_i . B_i = 0`` with respect to q."""
    qa = _as_array(q, 6, "q")
    return _rows(qa, np.broadcast_to(revolute_axes(), qa.shape[:-1] + (3, 3)), params)


def _plane_constraint_bias(q: NDArray, qd: NDArray, params: Params) -> NDArray:
    """``A_dot q'`` of the plane constraints: ``u_i . (E_dot eul' x T b_i + w x (w x T b_i))``."""
    rho = platform_points(params) @ np.swapaxes(rotation(q[..., 3:]), -1, -2)
    w = _omega(q, qd)
    a0 = euler_rate_bias(q[..., 3:], qd[..., 3:])
    acc = _cross(a0[..., None, :], rho) + _cross(w[..., None, :], _cross(w[..., None, :], rho))
    return np.sum(acc * revolute_axes(), axis=-1)


def constraint_jacobian(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """Rows 4-6 of the paper's inverse Jacobian, eq. (15), (..., 3, 6).

    Row 4 is ``-2 d/dq [Xc - r/2 (t11 - t22)]``, row 5 ``d/dq [Yc - r cos(theta) sin(psi)]``
    (eq. 9 with t21 = t12 on the manifold), row 6 ``d/dq [psi - atan(...)]`` of eq. (10)
    scaled by ``((C phi + C theta)^2 + S^2 phi S^2 theta) / (1 + C phi C theta)``.
    """
    qa = _as_array(q, 6, "q")
    r = params.r
    cf, sf = np.cos(qa[..., 3]), np.sin(qa[..., 3])
    ct, st = np.cos(qa[..., 4]), np.sin(qa[..., 4])
    cp, sp = np.cos(qa[..., 5]), np.sin(qa[..., 5])
    A = np.zeros(qa.shape[:-1] + (3, 6))
    A[..., 0, 0] = -2.0
    A[..., 0, 3] = r * (cf * st * sp + sf * cp)
    A[..., 0, 4] = r * (sf * ct * sp - st * cp)
    A[..., 0, 5] = r * (sf * st * cp + sp * (cf - ct))
    A[..., 1, 1] = 1.0
    A[..., 1, 4] = r * st * sp
    A[..., 1, 5] = -r * ct * cp
    A[..., 2, 3] = st
    A[..., 2, 4] = sf
    A[..., 2, 5] = ((cf + ct) ** 2 + sf**2 * st**2) / (1.0 + cf * ct)
    return A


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
    qa = _as_array(q, 6, "q")
    Jinv = np.concatenate([leg_jacobian(qa, params), constraint_jacobian(qa, params)], axis=-2)
    _check_conditioning(Jinv, params, cond_max, "inverse Jacobian J^-1 (eq. 15)")
    return Jinv


def _check_conditioning(Jinv: NDArray, params: Params, cond_max: float, what: str) -> None:
    scale = np.array([1.0, 1.0, 1.0, params.r, params.r, params.r])
    with np.errstate(all="ignore"):
        c = np.linalg.cond(Jinv / scale)
    bad = ~(c <= cond_max)
    if np.any(bad):
        i = _first(bad) if c.ndim else ()
        ci = float(c[i]) if c.ndim else float(c)
        raise SingularityError(
            f"{what} is singular or near singular at batch index {list(i)}: condition number "
            f"{ci:.3g} > {cond_max:.3g}",
            cond=ci,
            index=i,
        )


def natural_complement(
    q: ArrayLike, params: Params, *, cond_max: float = COND_MAX
) -> NDArray[np.float64]:
    """Natural orthogonal complement N (..., 6, 3): first three columns of ``J = (J^-1)^-1``.

    ``q' = N S`` (eq. 26), ``W N = I`` (so ``N^T W^T = I``, eq. 35) and ``A N = 0``.

    Raises:
        SingularityError: as :func:`inverse_jacobian`.
    """
    return _complement(inverse_jacobian(q, params, cond_max=cond_max))


def _complement(Jinv: NDArray) -> NDArray:
    """First three columns of inv(Jinv): solve ``Jinv N = [I; 0]``."""
    rhs = np.zeros(Jinv.shape[:-2] + (6, 3))
    rhs[..., :3, :] = np.eye(3)
    return np.linalg.solve(Jinv, rhs)


def natural_complement_rate(
    q: ArrayLike, S: ArrayLike, params: Params, *, N: ArrayLike | None = None
) -> NDArray[np.float64]:
    """``N_dot S`` (..., 6): the velocity part of ``q'' = N S' + N_dot S`` (eq. 29).

    From ``[W; A_p] q' = [S; 0]`` with the plane constraints A_p (same null space as A):
    ``N_dot S = -[W; A_p]^-1 [W_dot q'; A_p_dot q']`` with ``q' = N S``; ``W_dot q'`` is the
    leg acceleration at zero pose acceleration.

    Args:
        q: (..., 6) pose; S: (..., 3) leg rates (m/s).
        N: the natural complement at q if already computed (skips recomputing it).
    """
    qa = _as_array(q, 6, "q")
    Sa = _as_array(S, 3, "S")
    _same_batch(qa, Sa, "q", "S")
    Nq = natural_complement(qa, params) if N is None else np.asarray(N, dtype=float)
    qd = (Nq @ Sa[..., None])[..., 0]
    qa_b = np.broadcast_to(qa, qd.shape)
    bias = np.concatenate(
        [
            leg_accelerations(qa_b, qd, np.zeros_like(qd), params),
            _plane_constraint_bias(qa_b, qd, params),
        ],
        axis=-1,
    )
    Jp = np.concatenate(
        [leg_jacobian(qa_b, params), plane_constraint_jacobian(qa_b, params)], axis=-2
    )
    return -np.linalg.solve(Jp, bias[..., None])[..., 0]


def task_jacobian(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """J_x = dl/dx (..., 3, 3) on the manifold, x = (phi, theta, Zc): ``S = J_x x'``.

    The inverse of the x-rows of N.

    Raises:
        SingularityError: as :func:`inverse_jacobian`, or when J_x itself is singular.
    """
    N = natural_complement(q, params)
    Nx = N[..., list(X_INDEX), :]
    with np.errstate(all="ignore"):
        c = np.linalg.cond(Nx)
    if np.any(~(c <= COND_MAX)):
        raise SingularityError(
            f"task Jacobian is singular (condition number {np.max(c):.3g})", cond=float(np.max(c))
        )
    return np.linalg.inv(Nx)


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
    qa = _as_array(q, 6, "q")
    check_pose(qa, params, manifold_tol=manifold_tol)
    inverse_jacobian(qa, params, cond_max=cond_max)


def check_pose(q: ArrayLike, params: Params, *, manifold_tol: float = 1e-6) -> None:
    """:func:`check_workspace` without the conditioning check of J^-1 (for callers that build
    J^-1 themselves with :func:`inverse_jacobian`, which checks it)."""
    qa = _as_array(q, 6, "q")
    full_pose(qa[..., list(X_INDEX)], params)  # Zc and cos(phi)+cos(theta) checks
    res = np.abs(constraint_residual(qa, params))
    if np.any(res > manifold_tol):
        i = _first(res > manifold_tol)
        raise WorkspaceError(
            f"pose is off the constraint manifold: ball joint B{i[-1] + 1} is {res[i]:.3g} m "
            f"from its leg plane (> {manifold_tol:g} m) at batch index {list(i[:-1])}; "
            f"use full_pose(x) to build a consistent pose",
            quantity=f"B{i[-1] + 1} plane distance",
            value=float(res[i]),
            index=i[:-1],
        )
    leg_lengths(qa, params)


# --------------------------------------------------------------------------------------------
# forward kinematics
# --------------------------------------------------------------------------------------------
def _paper_constraints(q: NDArray, params: Params) -> NDArray:
    """Constraint values whose Jacobian is (to first order) :func:`constraint_jacobian`."""
    r = params.r
    T = rotation(q[..., 3:])
    cf, ct = np.cos(q[..., 3]), np.cos(q[..., 4])
    sf, st = np.sin(q[..., 3]), np.sin(q[..., 4])
    g = np.empty(q.shape[:-1] + (3,))
    g[..., 0] = -2.0 * (q[..., 0] - 0.5 * r * (T[..., 0, 0] - T[..., 1, 1]))
    g[..., 1] = q[..., 1] - r * ct * np.sin(q[..., 5])
    # psi - psi(phi, theta), wrapped to (-pi, pi], scaled like row 6 of eq. (15).
    dpsi = q[..., 5] - np.arctan2(-sf * st, cf + ct)
    dpsi = (dpsi + np.pi) % (2.0 * np.pi) - np.pi
    g[..., 2] = dpsi * ((cf + ct) ** 2 + sf**2 * st**2) / (1.0 + cf * ct)
    return g


def forward_kinematics(
    l: ArrayLike,
    params: Params,
    guess: ArrayLike | None = None,
    *,
    tol: float = 1e-12,
    max_iter: int = 50,
    max_step: float = 0.2,
) -> NDArray[np.float64]:
    """Forward kinematics by Newton's method on ``G(q) = l`` (eqs. 19-20).

    The residual stacks the leg lengths and the constraint functions of rows 4-6 of eq. (15);
    the iteration matrix is the paper's J^-1. Steps are limited to ``max_step`` (m or rad,
    infinity norm) so that Newton does not leap between assembly modes. The converged pose is
    projected exactly onto the manifold with :func:`full_pose`.

    Args:
        l: (..., 3) leg lengths (m).
        params: manipulator parameters.
        guess: (6,) or (..., 6) initial pose; default :func:`home_pose`.
        tol: convergence threshold on ``max |l(q) - l|`` and the constraint residual (m).
        max_iter: iteration limit.
        max_step: step limit (m / rad).

    Returns:
        (..., 6) pose q.

    Raises:
        ValueError: wrong shape or non-finite lengths.
        ForwardKinematicsError: no convergence within ``max_iter``; a singular iteration
            matrix; or convergence to another assembly mode (platform at or below the base,
            ``cos(phi) + cos(theta) <= 0``, or the sign of det(J_x) differs from the guess's,
            i.e. a singularity was crossed). Carries ``residual``, ``iterations`` and ``q``.
    """
    la = _as_array(l, 3, "l")
    if np.any(la <= 0.0):
        raise ValueError(f"leg lengths must be positive, got {la.tolist()}")
    g0 = home_pose(params) if guess is None else _as_array(guess, 6, "guess")
    q = np.array(np.broadcast_to(g0, la.shape[:-1] + (6,)), dtype=float)
    sign0 = np.sign(
        np.linalg.det(
            np.concatenate([leg_jacobian(q, params), constraint_jacobian(q, params)], axis=-2)
        )
    )
    if np.any(sign0 == 0.0):
        raise ForwardKinematicsError(
            "the forward-kinematics guess is a singular configuration "
            "(det J^-1 = 0); start from another guess",
            residual=float("inf"),
            iterations=0,
            q=q,
        )
    res = np.inf
    it = 0
    for it in range(1, max_iter + 1):
        resid = np.concatenate(
            [np.linalg.norm(leg_vectors(q, params), axis=-1) - la, _paper_constraints(q, params)],
            axis=-1,
        )
        res = float(np.max(np.abs(resid))) if resid.size else 0.0
        if res <= tol:
            it -= 1
            break
        Jinv = np.concatenate([leg_jacobian(q, params), constraint_jacobian(q, params)], axis=-2)
        with np.errstate(all="ignore"):
            c = np.linalg.cond(Jinv)
        if np.any(~(c < 1e14)):
            raise ForwardKinematicsError(
                f"forward kinematics hit a singular J^-1 (condition {np.max(c):.3g}) at "
                f"iteration {it}; residual {res:.3g} m",
                residual=res,
                iterations=it,
                q=q,
            )
        dq = np.linalg.solve(Jinv, resid[..., None])[..., 0]
        big = np.max(np.abs(dq), axis=-1, keepdims=True)
        dq = dq * np.minimum(1.0, max_step / np.maximum(big, 1e-300))
        q = q - dq
        if not np.all(np.isfinite(q)):
            raise ForwardKinematicsError(
                f"forward kinematics diverged (non-finite iterate) at iteration {it}",
                residual=float("inf"),
                iterations=it,
                q=q,
            )
    else:
        raise ForwardKinematicsError(
            f"forward kinematics did not converge in {max_iter} iterations: residual "
            f"{res:.3g} m > tol {tol:g} m",
            residual=res,
            iterations=max_iter,
            q=q,
        )
    x = q[..., list(X_INDEX)]
    den = np.cos(x[..., 0]) + np.cos(x[..., 1])
    if np.any(x[..., 2] <= 0.0) or np.any(den <= 0.0):
        raise ForwardKinematicsError(
            "forward kinematics converged to another assembly mode (platform at or below the "
            "base, or cos(phi)+cos(theta) <= 0); start from a guess closer to the true pose",
            residual=res,
            iterations=it,
            q=q,
        )
    q = full_pose(x, params)
    Jinv = np.concatenate([leg_jacobian(q, params), constraint_jacobian(q, params)], axis=-2)
    if np.any(np.sign(np.linalg.det(Jinv)) != sign0):
        raise ForwardKinematicsError(
            "forward kinematics crossed a singularity (sign of det J^-1 differs from the "
            "guess): the result is another assembly mode; start from a closer guess",
            residual=res,
            iterations=it,
            q=q,
        )
    return q
