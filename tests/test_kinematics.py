"""Kinematics against independent checks: finite differences, identities, constraints."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PARAMS, random_tasks, task_points
from hypothesis import given, settings

from rps3_mj import ForwardKinematicsError, Params, SingularityError, WorkspaceError
from rps3_mj.model import kinematics as K

RNG_SEED = 20170621


def _fd(f, x0, h):
    """Central finite difference of f at x0 along each unit vector: columns d f / d x_j."""
    cols = [(f(x0 + h * e) - f(x0 - h * e)) / (2 * h) for e in np.eye(len(x0))]
    return np.stack(cols, axis=-1)


def test_rotation_is_x_y_z_sequence():
    rng = np.random.default_rng(RNG_SEED)
    e = rng.uniform(-1, 1, 3)

    def R(axis, a):
        c, s = np.cos(a), np.sin(a)
        m = {
            0: [[1, 0, 0], [0, c, -s], [0, s, c]],
            1: [[c, 0, s], [0, 1, 0], [-s, 0, c]],
            2: [[c, -s, 0], [s, c, 0], [0, 0, 1]],
        }[axis]
        return np.array(m)

    # Independent construction from elementary rotations: exact up to rounding (~1e-16).
    np.testing.assert_allclose(K.rotation(e), R(0, e[0]) @ R(1, e[1]) @ R(2, e[2]), atol=1e-15)


def test_euler_rate_matrix_against_rotation_derivative():
    rng = np.random.default_rng(RNG_SEED)
    e, ed = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    h = 1e-6
    Td = (K.rotation(e + h * ed) - K.rotation(e - h * ed)) / (2 * h)
    Wx = Td @ K.rotation(e).T  # skew(omega), base frame
    w = np.array([Wx[2, 1], Wx[0, 2], Wx[1, 0]])
    # central difference, h = 1e-6: truncation ~h^2 = 1e-12, rounding ~1e-16/h = 1e-10
    np.testing.assert_allclose(K.euler_rate_matrix(e) @ ed, w, atol=1e-9)
    np.testing.assert_allclose(Wx, -Wx.T, atol=1e-9)
    # eq. (3) bias: alpha = E e'' + E_dot e'; compare with d/dt (E(e(t)) e'(t)) at e'' = 0
    dEw = (K.euler_rate_matrix(e + h * ed) - K.euler_rate_matrix(e - h * ed)) / (2 * h) @ ed
    np.testing.assert_allclose(K.euler_rate_bias(e, ed), dEw, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(task_points())
def test_full_pose_satisfies_constraints(x):
    for p in PARAMS.values():
        q = K.full_pose(x, p)
        B = K.ball_positions(q, p)
        # B1 in Y = 0, B2 in Y = -sqrt(3) X, B3 in Y = sqrt(3) X (conventions). Coordinates are
        # O(1 m): rounding in a handful of products -> a few 1e-16 m; allow 1e-15.
        s3 = np.sqrt(3.0)
        np.testing.assert_allclose(
            [B[0, 1], B[1, 1] + s3 * B[1, 0], B[2, 1] - s3 * B[2, 0]], 0.0, atol=1e-15
        )
        np.testing.assert_allclose(K.constraint_residual(q, p), 0.0, atol=1e-15)
        # eq. (10): t12 = t21
        T = K.rotation(q[3:])
        assert abs(T[0, 1] - T[1, 0]) < 1e-15


def test_batched_shapes_and_equivalence(params):
    rng = np.random.default_rng(RNG_SEED)
    x = random_tasks(rng, 12).reshape(3, 4, 3)
    q = K.full_pose(x, params)
    assert q.shape == (3, 4, 6)
    assert K.leg_lengths(q, params).shape == (3, 4, 3)
    assert K.inverse_jacobian(q, params).shape == (3, 4, 6, 6)
    assert K.natural_complement(q, params).shape == (3, 4, 6, 3)
    # batched evaluation equals element-wise evaluation bit for bit (same float operations)
    np.testing.assert_array_equal(K.full_pose(x[1, 2], params), q[1, 2])
    np.testing.assert_allclose(
        K.inverse_jacobian(q[2, 3], params), K.inverse_jacobian(q, params)[2, 3], rtol=0, atol=1e-15
    )


def test_inverse_jacobian_rows_against_finite_differences(params):
    """Rows 1-3 are dl/dq; rows 4-6 are derivatives of the paper's constraint functions."""
    rng = np.random.default_rng(RNG_SEED)
    r = params.r
    for x in random_tasks(rng, 20):
        q = K.full_pose(x, params)
        Jinv = K.inverse_jacobian(q, params)
        h = 1e-6  # central differences of O(1) smooth functions: error ~h^2 + 1e-16/h ~ 1e-10
        W_fd = _fd(lambda qq: np.linalg.norm(K.leg_vectors(qq, params), axis=-1), q, h)
        np.testing.assert_allclose(Jinv[:3], W_fd, atol=1e-8)

        def g(qq):
            T = K.rotation(qq[3:])
            f, t = qq[3], qq[4]
            return np.array(
                [
                    -2 * (qq[0] - r / 2 * (T[0, 0] - T[1, 1])),  # eq. (8), scaled by -2
                    qq[1] - r * np.cos(qq[4]) * np.sin(qq[5]),  # eq. (9), t21 = t12
                    qq[5] - np.arctan(-np.sin(f) * np.sin(t) / (np.cos(f) + np.cos(t))),  # (10)
                ]
            )

        A_fd = _fd(g, q, h)
        scale6 = ((np.cos(q[3]) + np.cos(q[4])) ** 2 + np.sin(q[3]) ** 2 * np.sin(q[4]) ** 2) / (
            1 + np.cos(q[3]) * np.cos(q[4])
        )
        A_fd[2] *= scale6  # row 6 of eq. (15) is defined up to this factor
        np.testing.assert_allclose(Jinv[3:], A_fd, atol=1e-8)


def test_natural_complement_identities(params):
    rng = np.random.default_rng(RNG_SEED)
    q = K.full_pose(random_tasks(rng, 50), params)
    N = K.natural_complement(q, params)
    W = K.leg_jacobian(q, params)
    # N solves J^-1 N = [I; 0] by LU; cond(J^-1) < 1e3 here -> residual ~1e-13 at most
    np.testing.assert_allclose(
        np.swapaxes(N, -1, -2) @ np.swapaxes(W, -1, -2),
        np.broadcast_to(np.eye(3), (50, 3, 3)),
        atol=1e-13,
    )  # eq. (35)
    np.testing.assert_allclose(K.constraint_jacobian(q, params) @ N, 0.0, atol=1e-13)
    np.testing.assert_allclose(K.plane_constraint_jacobian(q, params) @ N, 0.0, atol=1e-13)


def test_N_is_tangent_to_the_manifold(params):
    """Independent of J^-1: q'(S) from differentiating full_pose along a leg-rate direction."""
    rng = np.random.default_rng(RNG_SEED)
    for x in random_tasks(rng, 10):
        q = K.full_pose(x, params)
        N = K.natural_complement(q, params)
        # Jx^-1 from finite differences of l(full_pose(x)), h=1e-6 -> ~1e-9
        Jx = _fd(lambda xx: K.leg_lengths(K.full_pose(xx, params), params), x, 1e-6)
        dq_dx = _fd(lambda xx: K.full_pose(xx, params), x, 1e-6)
        np.testing.assert_allclose(N, dq_dx @ np.linalg.inv(Jx), atol=1e-7)
        np.testing.assert_allclose(K.task_jacobian(q, params), Jx, atol=1e-7)


def _trajectory(params, t):
    """A smooth trajectory x(t) and its exact derivatives."""
    w = np.array([2.0, 3.0, 1.5])
    a = np.array([0.3, 0.25, 0.1])
    x = np.array([0.05, -0.05, 0.55]) + a * np.sin(w * t + [0.0, 1.0, 2.0])
    xd = a * w * np.cos(w * t + [0.0, 1.0, 2.0])
    xdd = -a * w**2 * np.sin(w * t + [0.0, 1.0, 2.0])
    return x, xd, xdd


def test_pose_rates_and_accelerations_against_finite_differences(params):
    for t in np.linspace(0, 2, 7):
        x, xd, xdd = _trajectory(params, t)
        _q, qd, qdd = K.full_pose_accelerations(x, xd, xdd, params)
        qf = lambda tt: K.full_pose(_trajectory(params, tt)[0], params)  # noqa: E731
        h = 1e-5  # first derivative: ~h^2 = 1e-10; second: h^2 + 1e-16/h^2 ~ 1e-6
        np.testing.assert_allclose(qd, (qf(t + h) - qf(t - h)) / (2 * h), atol=1e-8)
        h2 = 1e-4
        np.testing.assert_allclose(qdd, (qf(t + h2) - 2 * qf(t) + qf(t - h2)) / h2**2, atol=1e-5)


def leg_acceleration_error(params) -> float:
    """The check of eqs. (16)-(18): max |l'' (analytic) - l'' (second difference of l(t))| (m/s^2)
    along the smooth trajectory. h = 1e-4: truncation h^2 ~ 1e-8 plus rounding 1e-16/h^2 ~ 1e-8."""
    worst = 0.0
    h2 = 1e-4
    for t in np.linspace(0, 2, 9):
        x, xd, xdd = _trajectory(params, t)
        q, qd, qdd = K.full_pose_accelerations(x, xd, xdd, params)
        lf = lambda tt: K.leg_lengths(K.full_pose(_trajectory(params, tt)[0], params), params)  # noqa
        fd = (lf(t + h2) - 2 * lf(t) + lf(t - h2)) / h2**2
        worst = max(worst, float(np.max(np.abs(K.leg_accelerations(q, qd, qdd, params) - fd))))
    return worst


def test_leg_rates_and_accelerations_along_trajectory(params):
    """eqs. (12)-(13) and corrected (16)-(18) against differences of l(t)."""
    for t in np.linspace(0, 2, 9):
        x, xd, xdd = _trajectory(params, t)
        q, qd, qdd = K.full_pose_accelerations(x, xd, xdd, params)
        lf = lambda tt: K.leg_lengths(K.full_pose(_trajectory(params, tt)[0], params), params)  # noqa
        h = 1e-5
        S = K.leg_rates(q, qd, params)
        np.testing.assert_allclose(S, (lf(t + h) - lf(t - h)) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(S, K.leg_jacobian(q, params) @ qd, atol=1e-14)
        # q'' = N S' + N_dot S (eq. 29) with the analytic N_dot S
        Sd = K.leg_accelerations(q, qd, qdd, params)
        N = K.natural_complement(q, params)
        np.testing.assert_allclose(
            N @ Sd + K.natural_complement_rate(q, S, params), qdd, atol=1e-12
        )
    assert leg_acceleration_error(params) < 1e-5


def test_wrong_n_dot_would_be_caught(params, monkeypatch):
    """The leg-acceleration check fires for the common misprint n' = (B' - (B'.n) n) / l^2,
    injected into the kernel's one formula (its numpy execution: compiled code cannot be
    patched)."""
    from rps3_mj.model import core

    def dot(a, b):
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    def wrong(n, l, Bd, Bdd):  # the kernel's leg acceleration with the misprinted n'
        s = dot(n, Bd)
        return dot(n, Bdd) + (dot(Bd, Bd) - s * s) / l**2

    with core.backend("numpy"):
        assert leg_acceleration_error(params) < 1e-5  # the numpy path passes as is
        monkeypatch.setattr(core, "_leg_acceleration", wrong)
        assert leg_acceleration_error(params) > 1e-3  # far above the 1e-5 tolerance


def test_plain_word_errors():
    """Messages name the argument and the entry in plain words (no numpy reprs)."""
    p = Params()
    with pytest.raises(ValueError, match=r"^x must be finite; x\[0\] is nan$"):
        K.full_pose([np.nan, 0.0, 0.5], p)
    with pytest.raises(ValueError, match=r"^q must be finite; q\[1, 2\] is inf$"):
        K.leg_lengths([[0, 0, 0.5, 0, 0, 0], [0, 0, np.inf, 0, 0, 0]], p)
    with pytest.raises(ValueError) as e:
        K.forward_kinematics([0.5, -0.5, 0.5], p)
    assert "np.float64" not in str(e.value) and "l[1] is -0.5" in str(e.value)
    with pytest.raises(WorkspaceError) as e:
        K.full_pose([0.1, 0.0, -0.2], p)
    assert "np.float64" not in str(e.value) and "Zc = -0.2 m" in str(e.value)


@settings(max_examples=80, deadline=None)
@given(task_points())
def test_forward_kinematics_inverts_inverse_kinematics(x):
    for p in PARAMS.values():
        q = K.full_pose(x, p)
        l = K.leg_lengths(q, p)
        q_fk = K.forward_kinematics(l, p)
        # Newton converges quadratically to |G - l| <= 1e-12 m; cond(J^-1) < 1e3 -> pose error
        # below 1e-9 (m or rad)
        np.testing.assert_allclose(q_fk, q, atol=1e-9)
        np.testing.assert_allclose(K.leg_lengths(q_fk, p), l, atol=1e-12)


def test_forward_kinematics_batched_and_from_guess(params):
    rng = np.random.default_rng(RNG_SEED)
    x = random_tasks(rng, 25)
    q = K.full_pose(x, params)
    q_fk = K.forward_kinematics(K.leg_lengths(q, params), params, guess=q + 0.01)
    np.testing.assert_allclose(q_fk, q, atol=1e-9)


def test_forward_kinematics_refuses_mirror_assembly_mode(params):
    q = K.full_pose([0.1, 0.2, 0.5], params)
    l = K.leg_lengths(q, params)
    mirror_guess = q * np.array([1, 1, -1, 1, 1, 1])  # below the base
    with pytest.raises(ForwardKinematicsError, match=r"assembly mode|singularity") as e:
        K.forward_kinematics(l, params, guess=mirror_guess)
    assert e.value.iterations >= 0 and np.isfinite(e.value.residual)


def test_forward_kinematics_unreachable_lengths_raise(params):
    # legs of 1 cm cannot span the revolute-joint and ball-joint triangles (sides sqrt(3) R and
    # sqrt(3) r): refused up front, in plain words, with the shortfall as the residual
    with pytest.raises(ForwardKinematicsError, match=r"outside the reachable set.*l1 \+ l2") as e:
        K.forward_kinematics([0.01, 0.01, 0.01], params, max_iter=30)
    assert e.value.residual == pytest.approx(np.sqrt(3) * abs(params.R - params.r) - 0.02)
    with pytest.raises(ForwardKinematicsError, match="differ more than the geometry allows"):
        K.forward_kinematics([0.2, 2.0, 0.5], params)
    # lengths that pass the cheap bound: Newton's failure says what may be wrong
    with pytest.raises(ForwardKinematicsError, match=r"did not converge.*reachable set"):
        K.forward_kinematics([0.5, 0.9, 0.5], params, max_iter=3)


@settings(max_examples=60, deadline=None)
@given(task_points())
def test_reachability_bound_holds_for_every_pose(x):
    """The bound is a necessary condition: every pose's leg lengths satisfy it."""
    for p in PARAMS.values():
        short, _ = K.reachability_bound(K.leg_lengths(K.full_pose(x, p), p), p)
        assert short <= 0.0


def test_task_from_legs_inverts_legs_and_rates(params):
    rng = np.random.default_rng(RNG_SEED)
    x = random_tasks(rng, 20)
    xd = rng.uniform(-1, 1, (20, 3))
    q, qd = K.full_pose_rates(x, xd, params)
    l, S = K.leg_lengths(q, params), K.leg_rates(q, qd, params)
    xe, xde = K.task_from_legs(l, S, params, guess=x + 0.02)
    # Newton to 1e-12 m, cond(J_x) < 1e3: 1e-9 in x; x' = J_x^-1 S at that x: 1e-9 relative
    np.testing.assert_allclose(xe, x, atol=1e-9)
    np.testing.assert_allclose(xde, xd, atol=1e-9)
    x1, xd1 = K.task_from_legs(l[3], S[3], params, guess=x[3])  # single state, converged guess
    np.testing.assert_allclose(x1, x[3], atol=1e-12)
    np.testing.assert_allclose(xd1, xd[3], atol=1e-9)  # as the batch above
    # the guard: a guess below the base converges to the mirror pose, which is refused
    with pytest.raises(ForwardKinematicsError, match=r"assembly mode|singularity"):
        K.task_from_legs(l[3], S[3], params, guess=x[3] * [1, 1, -1])


def test_workspace_errors(params):
    with pytest.raises(WorkspaceError, match="Zc") as e:
        K.full_pose([[0, 0, 0.5], [0.1, 0.1, -0.2]], params)
    assert e.value.index == (1,) and e.value.quantity == "Zc"
    with pytest.raises(WorkspaceError, match=r"cos\(phi\) \+ cos\(theta\)"):
        K.full_pose([2.0, 1.5, 0.5], params)
    q = K.full_pose([0.1, 0.1, 0.5], params)
    with pytest.raises(WorkspaceError, match="off the constraint manifold"):
        K.check_workspace(q + [0.01, 0, 0, 0, 0, 0], params)
    K.check_workspace(q, params)
    stroke = params.replace(l_min=0.3, l_max=0.52)
    with pytest.raises(WorkspaceError, match="l_max"):
        K.leg_lengths(K.full_pose([0.0, 0.0, 0.7], stroke), stroke)
    with pytest.raises(WorkspaceError, match="l_min"):
        K.leg_lengths(K.full_pose([0.0, 0.0, 0.05], stroke), stroke)


def test_singular_configuration_raises():
    p = Params()
    # phi = theta = pi/2 - tiny: cos(phi) + cos(theta) -> 0+, the constraint rows blow up
    q = K.full_pose([np.pi / 2 - 1e-9, np.pi / 2 - 1e-9, 0.5], p)
    with pytest.raises(SingularityError, match="condition number") as e:
        K.inverse_jacobian(q, p)
    assert e.value.cond > K.COND_MAX


def test_bad_input_shapes_and_nan():
    p = Params()
    with pytest.raises(ValueError, match="trailing dimension of x must be 3"):
        K.full_pose([0.0, 0.5], p)
    with pytest.raises(ValueError, match="trailing dimension of q must be 6"):
        K.leg_lengths(np.zeros(5), p)
    with pytest.raises(ValueError, match="q must be finite"):
        K.inverse_jacobian([0, 0, np.nan, 0, 0, 0], p)
    with pytest.raises(ValueError, match="l must be finite"):
        K.forward_kinematics([0.5, np.inf, 0.5], p)
    with pytest.raises(ValueError, match="positive"):
        K.forward_kinematics([0.5, -0.5, 0.5], p)


def test_euler_angles_invert_rotation():
    rng = np.random.default_rng(RNG_SEED)
    e = rng.uniform(-1.5, 1.5, (200, 3))  # |theta| < pi/2: the x-y-z angles are unique
    # atan2 of rotation entries: rounding only (~1e-15 rad; worst near |theta| -> pi/2)
    np.testing.assert_allclose(K.euler_angles(K.rotation(e)), e, atol=1e-12)
