"""The physics core (rps3_mj.model.core) against the oracles kept in the tests.

The oracles are the implementations the core replaced (commit a661523): the batched kinematics
and dynamics (tests/oracle_kinematics.py, tests/oracle_dynamics.py: N from the 6x6 J^-1,
M~ = N^T M N) and the scalar TaskModel (tests/oracle_task_model.py: task-space route in plain
floats). Both are slow and obvious; the core must agree with them to rounding, with Ixx != Iyy
so that errors in the (Ixx - Iyy) terms cannot hide. Also: the numba-compiled and the numpy
execution of the one kernel agree, and batches of parameter sets equal sets evaluated one by one.
"""

from __future__ import annotations

import numpy as np
import oracle_dynamics as OD
import oracle_kinematics as OK
import pytest
from conftest import PARAMS, random_tasks
from oracle_task_model import TaskModel as OracleTaskModel

from rps3_mj import LegParams, Params
from rps3_mj.model import core

SEED = 1311
ASYM = Params(R=0.42, r=0.27, m_p=37.0, Ixx=3.0, Iyy=5.5, Izz=7.0)
CASES = {**PARAMS, "asym2": ASYM}

#: Agreement with the oracles: the same closed forms evaluated in another order (or N from a 6x6
#: LU instead of two 3x3 inverses). Measured <= 1e-15 relative; cond(J^-1) < 30 over the test
#: workspace bounds the amplification of rounding to < 1e-13. 1e-12 leaves a margin.
RTOL = 1e-12

FIELDS = (
    "res",
    "den",
    "det_Jx",
    "l",
    "cond_bound",
    "q",
    "qd",
    "x",
    "xd",
    "S",
    "Jx",
    "Jx_inv",
    "Jd_xd",
    "Mx",
    "bx",
    "Mt",
    "Vt",
    "T",
    "E",
    "Eb",
    "rho",
    "B",
    "L",
    "n",
    "Bd",
    "n_dot",
    "B_ddot0",
    "W",
    "A_plane",
    "A_paper",
    "Q",
    "N",
    "NdS",
    "qdd0",
    "Mr",
    "V",
    "omega",
    "omega_b",
)


def _rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


def _states(params: Params, n: int = 60):
    rng = np.random.default_rng(SEED)
    x = random_tasks(rng, n)
    xd = rng.normal(0.0, [1.0, 1.0, 0.3], (n, 3))
    q, qd, qdd0 = OK.full_pose_accelerations(x, xd, np.zeros_like(x), params)
    S = OK.leg_rates(q, qd, params)
    F = rng.uniform(-200.0, 900.0, (n, 3))
    return x, xd, q, qd, qdd0, S, F


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("backend", core.BACKENDS)
def test_core_matches_batched_oracle(name, backend):
    p = CASES[name]
    x, xd, q, qd, qdd0, S, F = _states(p)
    d = core.fill(
        core.model(p), q, S, forces=F, what=core.POSE | core.TASK | core.ALL, backend=backend
    )
    dt = core.fill(
        core.model(p), x, xd, task=True, what=core.POSE | core.TASK | core.ALL, backend=backend
    )
    Mt, Vt = OD.reduced_model(q, S, p)
    M, V = OD.lagrangian_model(q, qd, p)
    want = {
        "q": q,
        "qd": qd,
        "S": S,
        "T": OK.rotation(q[:, 3:]),
        "E": OK.euler_rate_matrix(q[:, 3:]),
        "Eb": OK.body_rate_matrix(q[:, 3:]),
        "B": OK.ball_positions(q, p),
        "L": OK.leg_vectors(q, p),
        "l": OK.leg_lengths(q, p),
        "n": OK.leg_unit_vectors(q, p),
        "Bd": OK.ball_velocities(q, qd, p),
        "W": OK.leg_jacobian(q, p),
        "A_plane": OK.plane_constraint_jacobian(q, p),
        "A_paper": OK.constraint_jacobian(q, p),
        "N": OK.natural_complement(q, p),
        "NdS": OK.natural_complement_rate(q, S, p),
        "Jx": OK.task_jacobian(q, p),
        "Jd_xd": OK.leg_accelerations(q, qd, qdd0, p),
        "M": M,
        "V": V,
        "Mt": Mt,
        "Vt": Vt,
    }
    for field, ref in want.items():
        assert _rel(getattr(d, field), ref) < RTOL, (field, "pose form")
        assert _rel(getattr(dt, field), ref) < RTOL, (field, "task form")
    assert _rel(d.S_dot, OD.forward_dynamics(q, S, F, p)) < RTOL
    assert _rel(d.Jinv, OK.inverse_jacobian(q, p)) < RTOL


@pytest.mark.parametrize("name", list(CASES) + ["legs", "asym_legs"])
def test_core_matches_scalar_task_model_oracle(name):
    """Including legs with mass: the core adds legs.leg_inertia_terms (leg space S), the oracle
    its own task-space leg terms."""
    p = {
        "legs": Params(legs=LegParams()),
        "asym_legs": ASYM.replace(legs=LegParams().with_mass(3.0)),
    }.get(name) or CASES[name]
    x, xd, *_ = _states(p, 25)
    d = core.fill(core.model(p), x, xd, task=True)
    tm = OracleTaskModel(p)
    for k in range(len(x)):
        m = tm.terms(x[k], xd[k])
        Mt_k, Vt_k = OracleTaskModel.reduced(m)
        for got, ref in (
            (d.Mx[k], m.Mx),
            (d.bx[k], m.bx),
            (d.Jx[k], m.J),
            (d.l[k], m.l),
            (d.Jd_xd[k], m.Jd_xd),
            (d.q[k], m.q),
            (d.qd[k], m.qd),
            (d.Mt[k], Mt_k),
            (d.Vt[k], Vt_k),
        ):
            assert _rel(got, ref) < RTOL


@pytest.mark.skipif(core.default_backend() != "numba", reason="numba not installed")
def test_numba_and_numpy_paths_agree():
    """One kernel source, two executions: compiled scalar loop vs vectorized numpy."""
    p = ASYM
    x, xd, q, qd, _, S, F = _states(p, 40)
    for pos, vel, task in ((q, S, False), (x, xd, True), (q, qd, False)):
        a = core.fill(
            core.model(p),
            pos,
            vel,
            task=task,
            what=core.ALL | core.POSE | core.TASK,
            backend="numba",
        )
        b = core.fill(
            core.model(p),
            pos,
            vel,
            task=task,
            what=core.ALL | core.POSE | core.TASK,
            backend="numpy",
        )
        # numba calls libm, numpy its own SIMD sin/cos: the angles may differ by an ulp, which
        # cond(J^-1) < 30 amplifies to < 1e-14 relative
        for field in FIELDS:
            np.testing.assert_allclose(
                getattr(a, field), getattr(b, field), rtol=1e-13, atol=1e-13, err_msg=field
            )
    a = core.fill(core.model(p), q, S, forces=F, backend="numba").S_dot
    b = core.fill(core.model(p), q, S, forces=F, backend="numpy").S_dot
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_batch_of_parameter_sets_equals_one_by_one():
    sets = [Params(), ASYM, Params.paper_uncertain()]
    rng = np.random.default_rng(SEED)
    x = random_tasks(rng, 3)
    xd = rng.normal(0.0, 0.5, (3, 3))
    F = rng.uniform(100.0, 500.0, (3, 3))
    batch = core.fill(core.Model.stack(sets), x, xd, task=True, forces=F)
    for k, p in enumerate(sets):
        one = core.fill(core.model(p), x[k], xd[k], task=True, forces=F[k])
        for field in ("Mt", "Vt", "Jx", "Jd_xd", "Mx", "bx", "xdd", "S_dot", "q"):
            np.testing.assert_array_equal(getattr(batch, field)[k], getattr(one, field))
    # one state against all parameter sets: the model's batch shape broadcasts
    many = core.fill(core.Model.stack(sets), x[0], xd[0], task=True)
    assert many.Mt.shape == (3, 3, 3)
    np.testing.assert_array_equal(
        many.Mt[1], core.fill(core.model(ASYM), x[0], xd[0], task=True).Mt
    )


def test_cond_bound_bounds_the_condition_number(params):
    rng = np.random.default_rng(SEED)
    x = np.concatenate(
        [random_tasks(rng, 200), [[np.pi / 2 - 1e-3, np.pi / 2 - 1e-3, 0.5], [1.2, -1.1, 0.3]]]
    )
    d = core.fill(core.model(params), x, task=True, what=core.ALL)
    exact = np.linalg.cond(d.Jinv / [1, 1, 1, params.r, params.r, params.r])
    # ||A||_2 <= ||A||_F <= sqrt(6) ||A||_2 for 6x6 matrices, twice
    assert np.all(d.cond_bound >= exact * (1 - 1e-12))
    assert np.all(d.cond_bound <= 6.0 * exact * (1 + 1e-12))


def test_leg_space_data_for_leg_models(params):
    """JB S = B' (ball-joint Jacobian), n_dot . n = 0, B_ddot0 = B'' at x'' = 0."""
    x, xd, q, _qd, _qdd0, S, _ = _states(params, 10)
    d = core.fill(core.model(params), q, S, what=core.ALL | core.POSE)
    np.testing.assert_allclose(np.einsum("...ijk,...k->...ij", d.JB, S), d.Bd, atol=1e-14)
    np.testing.assert_allclose(np.sum(d.n_dot * d.n, -1), 0.0, atol=1e-14)
    h = 1e-5  # central difference of B along x(t) = x + xd t + 0: error ~h^2 |B'''| ~ 1e-9
    Bp = core.fill(core.model(params), x + h * xd, task=True, what=core.ALL).B
    Bm = core.fill(core.model(params), x - h * xd, task=True, what=core.ALL).B
    B0 = core.fill(core.model(params), x, task=True, what=core.ALL).B
    np.testing.assert_allclose((Bp - 2 * B0 + Bm) / h**2, d.B_ddot0, atol=1e-5)
    np.testing.assert_allclose(d.g, [0.0, 0.0, -params.g])


def test_unfilled_group_is_an_error():
    d = core.fill(core.model(Params()), [0.0, 0.0, 0.5], task=True, what=core.POSE)
    assert d.q.shape == (6,)
    with pytest.raises(AttributeError, match="TASK group"):
        d.Mt
    with pytest.raises(AttributeError, match="no field"):
        d.nonsense


def test_reduced_from_task_is_the_kernel_assembly(params):
    x, xd, *_ = _states(params, 5)
    d = core.fill(core.model(params), x, xd, task=True)
    Mt, Vt = core.reduced_from_task(d.Mx, d.bx, d.Jx_inv, d.Jd_xd)
    np.testing.assert_allclose(Mt, d.Mt, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(Vt, d.Vt, rtol=1e-14, atol=1e-12)


@pytest.mark.skipif(core.default_backend() != "numba", reason="numba not installed")
def test_parallel_kernel_equals_serial(monkeypatch):
    """Large batches run over the cores (prange); every state is independent: bit-identical."""
    p = ASYM
    _x, _xd, q, _qd, _, S, F = _states(p, 64)
    serial = core.fill(core.model(p), q, S, forces=F, what=core.TASK | core.POSE)
    monkeypatch.setattr(core, "PARALLEL_MIN", 16)
    par = core.fill(core.model(p), q, S, forces=F, what=core.TASK | core.POSE)
    for field in ("S_dot", "xdd", "Mt", "Vt", "Jx", "q", "l", "res"):
        np.testing.assert_array_equal(getattr(par, field), getattr(serial, field))
