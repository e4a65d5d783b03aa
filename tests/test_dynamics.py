"""Dynamics against independent checks: Lagrange by finite differences, Appendix A's M, the
reduced model by projection, power balance, and inverse/forward consistency."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PARAMS, random_tasks, task_points
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from rps3_mj import Params, SingularityError, WorkspaceError
from rps3_mj.model import dynamics as D
from rps3_mj.model import kinematics as K

SEED = 49217


def _state(params, rng):
    """A random consistent state (q, q', S) over the test workspace."""
    x = random_tasks(rng, 1)[0]
    xd = rng.uniform(-1.0, 1.0, 3) * [1.0, 1.0, 0.3]
    q, qd = K.full_pose_rates(x, xd, params)
    return q, qd, K.leg_rates(q, qd, params)


def test_mass_matrix_matches_appendix_A(params):
    """Appendix A.1/A.4-A.6 (which use the body-frame angular velocity) as an independent source."""
    rng = np.random.default_rng(SEED)
    p = params
    for _ in range(10):
        q = rng.uniform(-0.6, 0.6, 6)
        t, s = q[4], q[5]
        M = D.mass_matrix(q, p)
        ref = np.zeros((6, 6))
        ref[:3, :3] = p.m_p * np.eye(3)
        ref[3, 3] = (
            p.Ixx * (np.cos(t) * np.cos(s)) ** 2
            + p.Iyy * (np.cos(t) * np.sin(s)) ** 2
            + p.Izz * np.sin(t) ** 2
        )
        ref[3, 4] = ref[4, 3] = (p.Ixx - p.Iyy) * np.cos(t) * np.sin(s) * np.cos(s)
        ref[4, 4] = p.Ixx * np.sin(s) ** 2 + p.Iyy * np.cos(s) ** 2
        ref[3, 5] = ref[5, 3] = p.Izz * np.sin(t)
        ref[5, 5] = p.Izz
        np.testing.assert_allclose(M, ref, atol=1e-13)  # closed forms, rounding only


def test_V_is_lagrange_of_the_kinetic_energy(params):
    """M q'' + V = d/dt dK/dq' - dK/dq + dU/dq, all derivatives by finite differences of K."""
    rng = np.random.default_rng(SEED)

    def kin_energy(q, qd):
        return D.energy(q, qd, params)[0]

    def dK_dqd(q, qd, h=1e-5):
        return np.array(
            [(kin_energy(q, qd + h * e) - kin_energy(q, qd - h * e)) / (2 * h) for e in np.eye(6)]
        )

    for _ in range(6):
        q, qd, qdd = rng.uniform(-0.5, 0.5, 6), rng.normal(size=6), rng.normal(size=6)
        t = 1e-4
        ddt = (
            dK_dqd(q + qd * t + 0.5 * qdd * t * t, qd + qdd * t)
            - dK_dqd(q - qd * t + 0.5 * qdd * t * t, qd - qdd * t)
        ) / (2 * t)
        h = 1e-5
        dK_dq = np.array(
            [(kin_energy(q + h * e, qd) - kin_energy(q - h * e, qd)) / (2 * h) for e in np.eye(6)]
        )
        lhs = ddt - dK_dq + np.array([0, 0, params.m_p * params.g, 0, 0, 0])
        M, V = D.lagrangian_model(q, qd, params)
        # nested central differences: truncation ~t^2 + h^2 ~ 1e-8 relative; rounding
        # ~1e-16 K / (h t) ~ 1e-5 absolute for K ~ 10 J. Forces are O(10-500).
        np.testing.assert_allclose(M @ qdd + V, lhs, atol=1e-4)


@settings(max_examples=40, deadline=None)
@given(task_points(), st.tuples(*[st.floats(-1, 1)] * 3).map(np.array))
def test_reduced_mass_is_spd_and_equals_projection(x, s):
    for p in PARAMS.values():
        q = K.full_pose(x, p)
        Mt, _Vt = D.reduced_model(q, s, p)
        N = K.natural_complement(q, p)
        M, _V = D.lagrangian_model(q, N @ s, p)
        np.testing.assert_allclose(Mt, N.T @ M @ N, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(Mt, Mt.T, atol=1e-9)
        assert np.all(np.linalg.eigvalsh(Mt) > 0.0)


def test_reduced_bias_with_finite_difference_N_dot(params):
    """V~ = N^T M N_dot S + N^T V with N_dot from differences of N along the motion."""
    rng = np.random.default_rng(SEED)
    for _ in range(10):
        q, qd, S = _state(params, rng)
        x, xd = q[list(K.X_INDEX)], qd[list(K.X_INDEX)]
        h = 1e-6
        Nf = lambda tt: K.natural_complement(K.full_pose(x + xd * tt, params), params)  # noqa
        Ndot = (Nf(h) - Nf(-h)) / (2 * h)  # error ~h^2 + 1e-16/h ~ 1e-10
        M, V = D.lagrangian_model(q, qd, params)
        N = K.natural_complement(q, params)
        _Mt, Vt = D.reduced_model(q, S, params)
        # the path x + xd t has x'' = 0 but N_dot depends only on q and q' = N S: exact
        np.testing.assert_allclose(Vt, N.T @ (M @ Ndot @ S + V), atol=1e-6)


def test_gravity_compensation_is_static_balance(params):
    """At rest, V~ = F holds the platform: N^T [0,0,m g,0,0,0] (virtual work)."""
    q = K.full_pose([0.0, 0.0, 0.5], params)
    _Mt, Vt = D.reduced_model(q, np.zeros(3), params)
    # level symmetric pose: each leg carries m g / 3 vertically, along n_i: F_i n_iz = m g / 3
    n = K.leg_unit_vectors(q, params)
    np.testing.assert_allclose(Vt * n[:, 2], params.m_p * params.g / 3, rtol=1e-12)


def test_inverse_of_forward_dynamics(params):
    rng = np.random.default_rng(SEED)
    x = random_tasks(rng, 40)
    q = K.full_pose(x, params)
    S = rng.uniform(-0.5, 0.5, (40, 3))
    F = rng.uniform(-500.0, 1500.0, (40, 3))
    Sd = D.forward_dynamics(q, S, F, params)
    # M~ is well conditioned (cond < 1e3): round trip ~1e-13 relative
    np.testing.assert_allclose(D.inverse_dynamics(q, S, Sd, params), F, rtol=1e-11, atol=1e-9)


def power_balance(params):
    """Integrate the reduced model under time-varying leg forces for 0.4 s and return
    (energy change - work of the leg forces, work, largest manifold drift) (J, J, m)."""
    x0 = np.array([0.1, -0.1, 0.55])
    q0, qd0 = K.full_pose_rates(x0, np.array([0.4, -0.3, 0.05]), params)
    S0 = K.leg_rates(q0, qd0, params)
    Fg = D.inverse_dynamics(q0, np.zeros(3), np.zeros(3), params)

    def force(t):
        return Fg + np.array([40 * np.sin(3 * t), -30.0, 25 * np.cos(2 * t)])

    def rhs(t, y):
        q, S = y[:6], y[6:9]
        # Runge-Kutta stage points lie off the curved manifold by O(h^2) (measured 1.6e-6 m);
        # the accepted steps stay on it (checked by the caller).
        Sd = D.forward_dynamics(q, S, force(t), params, manifold_tol=1e-4)
        return np.concatenate([K.natural_complement(q, params) @ S, Sd, [force(t) @ S]])

    sol = solve_ivp(
        rhs, (0.0, 0.4), np.concatenate([q0, S0, [0.0]]), method="DOP853", rtol=1e-11, atol=1e-12
    )
    q1, S1, work = sol.y[:6, -1], sol.y[6:9, -1], sol.y[9, -1]

    def total(q, S):
        Kin, U = D.energy(q, K.natural_complement(q, params) @ S, params)
        return Kin + U

    dE = total(q1, S1) - total(q0, S0)
    return dE - work, work, float(np.max(np.abs(K.constraint_residual(q1, params))))


#: integrator tolerance 1e-11 relative over ~300 steps -> energy error ~1e-8 J
POWER_TOL = 1e-6


def test_power_balance_along_simulated_motion(params):
    """F . S = d/dt (K + U): the work of the leg forces equals the change in energy."""
    err, work, drift = power_balance(params)
    assert abs(work) > 1.0  # the check is not trivial
    assert abs(err) < POWER_TOL * max(1.0, abs(work))
    # the 6-D integration of q' = N S drifts from the manifold only at the integrator tolerance
    assert drift < 1e-9


def test_power_balance_detects_a_wrong_V(params, monkeypatch):
    """The eq. (22) misprint -- rotational energy with the FIXED-frame angular velocity --
    injected into the kernel (its numpy execution; compiled code cannot be patched): the body
    rates become the base-frame rates, so M and the energy are the misprint's, and V (Euler's
    equations) no longer belongs to that energy: the power balance fails."""
    from rps3_mj.model import core

    real_E = core.euler_rate_rows
    last = {}

    def E_remembered(cf, sf, ct, st):
        last["E"] = real_E(cf, sf, ct, st)
        return last["E"]

    def fixed_frame(ct, st, cp, sp):  # the kernel computes E just before E_b
        return last["E"]

    with core.backend("numpy"):
        monkeypatch.setattr(core, "euler_rate_rows", E_remembered)
        monkeypatch.setattr(core, "body_rate_rows", fixed_frame)
        err, work, _ = power_balance(params)
    assert abs(err) > 1e3 * POWER_TOL * max(1.0, abs(work))


def test_reduced_model_rejects_bad_input():
    p = Params()
    q = K.full_pose([0.1, 0.0, 0.5], p)
    with pytest.raises(ValueError, match="trailing dimension of S must be 3"):
        D.reduced_model(q, np.zeros(4), p)
    with pytest.raises(ValueError, match="F must be finite"):
        D.forward_dynamics(q, np.zeros(3), [0.0, np.nan, 0.0], p)
    with pytest.raises(ValueError, match="trailing dimension of S_dot"):
        D.inverse_dynamics(q, np.zeros(3), np.zeros(2), p)
    with pytest.raises(WorkspaceError, match="off the constraint manifold"):
        D.reduced_model(q + [0, 0.02, 0, 0, 0, 0], np.zeros(3), p)
    with pytest.raises(WorkspaceError, match="Zc"):
        D.reduced_model(K.full_pose([0.1, 0.0, 0.5], p) * [1, 1, -1, 1, 1, 1], np.zeros(3), p)
    q_sing = K.full_pose([np.pi / 2 - 1e-9, np.pi / 2 - 1e-9, 0.5], p)
    with pytest.raises(SingularityError):
        D.forward_dynamics(q_sing, np.zeros(3), np.zeros(3), p)
    with pytest.raises(ValueError, match="batch shapes"):
        D.reduced_model(np.stack([q, q]), np.zeros((3, 3)), p)
