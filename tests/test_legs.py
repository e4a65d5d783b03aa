"""Legs with mass: LegParams (defaults from the committed meshes) and the extended dynamics."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from rps3_mj import LegParams, Params
from rps3_mj.model import legs as L

ROOT = Path(__file__).resolve().parents[1]
STL = ROOT / "models" / "assets" / "leg_cylinder.stl"


# ----------------------------------------------------------------------------------------------
# LegParams
def test_defaults_are_the_committed_mesh_in_solid_aluminium():
    """LegParams() = trimesh mass properties of models/assets/leg_cylinder.stl at 2700 kg/m^3."""
    from_stl = LegParams.from_meshes(mesh=STL)
    for f in dataclasses.fields(LegParams):
        # the STL stores float32 vertices: ~1e-7 relative on volumes and inertias
        assert getattr(from_stl, f.name) == pytest.approx(getattr(LegParams(), f.name), rel=1e-6), (
            f.name
        )
    # the in-memory mesh reproduces the hard-coded defaults exactly (same floating-point path)
    assert LegParams.from_meshes() == LegParams()


def test_defaults_against_closed_forms_of_a_solid_cylinder():
    """A 24-gon prism: volume = (24 sin(2 pi/24) / (2 pi)) pi r^2 h; inertias of a solid
    cylinder with the polygon's second moment (r^2/2 -> 24-gon factor, within 2 %)."""
    p = LegParams()
    k = 24 * math.sin(2 * math.pi / 24) / (2 * math.pi)
    h = L.CYLINDER_LENGTH
    for body, radius in (("cylinder", L.CYLINDER_RADIUS), ("rod", L.ROD_RADIUS)):
        m = getattr(p, f"{body}_mass")
        # polygon area formula is exact: only rounding
        assert m == pytest.approx(L.DENSITY * k * math.pi * radius**2 * h, rel=1e-12)
        assert getattr(p, f"{body}_com") == pytest.approx(h / 2, rel=1e-12)
        # the polygon's polar moment differs from the circle's by < 2 % for 24 sections
        assert getattr(p, f"{body}_inertia_axial") == pytest.approx(0.5 * m * radius**2, rel=2e-2)
        assert getattr(p, f"{body}_inertia_transverse") == pytest.approx(
            m * (3 * radius**2 + h**2) / 12, rel=2e-2
        )
    assert p.mass == pytest.approx(2.106, abs=1e-3)


def test_scaling():
    p = LegParams()
    s = p.scaled(2.0)
    assert s.cylinder_mass == 2 * p.cylinder_mass and s.rod_inertia_axial == 2 * p.rod_inertia_axial
    assert s.cylinder_com == p.cylinder_com and s.rod_com == p.rod_com
    assert p.with_mass(3.0).mass == pytest.approx(3.0, rel=1e-15)
    assert p.scaled(0.0).mass == 0.0
    with pytest.raises(ValueError, match="factor"):
        p.scaled(-1.0)
    with pytest.raises(ValueError, match="massless"):
        p.scaled(0.0).with_mass(1.0)


@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(LegParams)])
def test_bad_values_name_the_field(field):
    with pytest.raises(ValueError, match=f"LegParams.{field}"):
        LegParams(**{field: math.nan})
    if "com" not in field:  # centre-of-mass distances may be negative (behind the pivot)
        with pytest.raises(ValueError, match=f"LegParams.{field}"):
            LegParams(**{field: -1.0})


def test_triangle_inequality_and_params_field():
    with pytest.raises(ValueError, match=r"rod_inertia_axial.*triangle"):
        LegParams(rod_inertia_transverse=1e-3, rod_inertia_axial=3e-3)
    with pytest.raises(ValueError, match=r"Params\.legs must be a LegParams"):
        Params(legs={"rod_mass": 1.0})  # type: ignore[arg-type]
    assert Params().legs is None  # the paper's massless legs
    p = Params(legs=LegParams())
    assert p.replace(m_p=40.0).legs == LegParams()
    assert p.to_dict()["legs"]["rod_mass"] == LegParams().rod_mass
    hash(p)  # frozen, usable as a cache key


def test_from_meshes_rejects_bad_input():
    import trimesh

    with pytest.raises(ValueError, match="density"):
        LegParams.from_meshes(density=0.0)
    open_tube = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=8)
    open_tube.update_faces(np.arange(len(open_tube.faces)) > 3)  # punch a hole
    with pytest.raises(ValueError, match="watertight"):
        LegParams.from_meshes(mesh=open_tube)


# ----------------------------------------------------------------------------------------------
# the extended dynamics
from conftest import PARAMS, random_tasks, task_points  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from oracle_legs import leg_inertia_terms  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from rps3_mj.control.controllers import (  # noqa: E402
    FeedbackLinearization,
    FLGains,
    SlidingModeController,
    SMCGains,
    TaskState,
)
from rps3_mj.control.references import ReferenceSample  # noqa: E402
from rps3_mj.model import dynamics as D  # noqa: E402
from rps3_mj.model import kinematics as K  # noqa: E402
from rps3_mj.model.task_dynamics import TaskModel  # noqa: E402

SEED = 8113
#: realistic leg masses (kg per leg): light, 1 kg, the mesh default (2.106 kg), the study's top
MASSES = (0.1, 1.0, LegParams().mass, 3.0)
#: Ixx != Iyy platform with the default (mesh) legs
ASYM_LEGS = PARAMS["asym"].replace(legs=LegParams())


@pytest.fixture(params=list(PARAMS), ids=list(PARAMS))
def legged(request) -> Params:
    return PARAMS[request.param].replace(legs=LegParams())


def oracle_energy(x, xd, p):
    """Kinetic and potential energy in x = (phi, theta, Zc) coordinates, body by body.

    The test's own oracle (not the library's beta formulation): each leg's cylinder centre of
    mass moves with d_c n', the rod's with l' n + (l - d_r) n'; both bodies turn with
    omega = n x n'; n' = (B' - l' n) / l from the (separately validated) ball velocities.
    The platform's energy is the massless model's (validated in test_dynamics).
    """
    g = p.legs
    q, qd = K.full_pose_rates(x, xd, p)
    Kp, Up = D.energy(q, qd, p.replace(legs=None))
    Lv = K.leg_vectors(q, p)
    l = np.linalg.norm(Lv, axis=-1)
    n = Lv / l[..., None]
    Bd = K.ball_velocities(q, qd, p)
    ld = np.sum(Bd * n, axis=-1)
    nd = (Bd - ld[..., None] * n) / l[..., None]
    w = np.cross(n, nd)
    vc = g.cylinder_com * nd
    vr = ld[..., None] * n + (l - g.rod_com)[..., None] * nd
    Kl = 0.5 * (
        g.cylinder_mass * np.sum(vc**2, -1)
        + g.rod_mass * np.sum(vr**2, -1)
        + (g.cylinder_inertia_transverse + g.rod_inertia_transverse) * np.sum(w**2, -1)
    )
    zc = g.cylinder_com * n[..., 2]
    zr = (l - g.rod_com) * n[..., 2]
    Ul = p.g * (g.cylinder_mass * zc + g.rod_mass * zr)
    return Kp + Kl.sum(-1), Up + Ul.sum(-1)


def leg_space_forces(q, S, Sd, p):
    """F = M~ S' + V~ from the massless model plus the legs' S-coordinate form
    (``tests/oracle_oracle_legs.leg_inertia_terms``) evaluated on the public kinematics: the reference the core's
    kernel (x coordinates) is compared with, and where the wrong-formula checks inject."""
    Lv = K.leg_vectors(q, p)
    l = np.linalg.norm(Lv, axis=-1)
    N = K.natural_complement(q, p)
    qd = N @ S
    dB = np.moveaxis(K.ball_velocities(np.broadcast_to(q, (3, 6)), N.T, p), 0, -1)
    Bdd0 = K.ball_accelerations(q, qd, K.natural_complement_rate(q, S, p), p)
    Ml, Vl = leg_inertia_terms(
        p.legs, p.g, K.revolute_axes(), l, Lv / l[:, None], K.ball_velocities(q, qd, p), dB, Bdd0
    )
    return D.inverse_dynamics(q, S, Sd, p.replace(legs=None)) + Ml @ Sd + Vl


def lagrange_residual(p, rng, n_states=6, forces=None):
    """max |d/dt dL/dx' - dL/dx - J_x^T F| over random states (N or N m), L from
    :func:`oracle_energy` by nested central differences, F = forces(q, S, S', p) (default
    ``dynamics.inverse_dynamics``); and the largest leg contribution to J_x^T F (to show the
    check is not trivial)."""
    forces = (lambda q, S, Sd, p: D.inverse_dynamics(q, S, Sd, p)) if forces is None else forces
    worst, legs_part = 0.0, 0.0
    eye = np.eye(3)

    def lag(x, xd):
        Kin, U = oracle_energy(x, xd, p)
        return Kin - U

    def dL_dxd(x, xd, h=1e-5):
        return np.stack([(lag(x, xd + h * e) - lag(x, xd - h * e)) / (2 * h) for e in eye], -1)

    for _ in range(n_states):
        x = random_tasks(rng, 1)[0]
        xd = rng.normal(0.0, [1.0, 1.0, 0.3])
        xdd = rng.normal(0.0, [3.0, 3.0, 1.0])
        t, h = 1e-4, 1e-5
        ddt = (
            dL_dxd(x + xd * t + 0.5 * xdd * t * t, xd + xdd * t)
            - dL_dxd(x - xd * t + 0.5 * xdd * t * t, xd - xdd * t)
        ) / (2 * t)
        dL_dx = np.array([(lag(x + h * e, xd) - lag(x - h * e, xd)) / (2 * h) for e in eye])
        q, qd, qdd = K.full_pose_accelerations(x, xd, xdd, p)
        S, Sd = K.leg_rates(q, qd, p), K.leg_accelerations(q, qd, qdd, p)
        Jx = K.task_jacobian(q, p)
        F = forces(q, S, Sd, p)
        F0 = D.inverse_dynamics(q, S, Sd, p.replace(legs=None))
        worst = max(worst, float(np.max(np.abs(ddt - dL_dx - Jx.T @ F))))
        legs_part = max(legs_part, float(np.max(np.abs(Jx.T @ (F - F0)))))
    return worst, legs_part


# nested central differences: truncation ~t^2 + h^2 ~ 1e-8 relative; rounding ~1e-16 L / (h t)
# ~ 1e-5 for L ~ 10 J; generalised forces are O(10-500)
LAGRANGE_TOL = 1e-4


def test_lagrange_equations_by_finite_differences_of_the_energy(legged):
    worst, legs_part = lagrange_residual(legged, np.random.default_rng(SEED))
    assert legs_part > 1.0  # the legs change the forces by > 1 N (m): the check sees them
    assert worst < LAGRANGE_TOL


def test_lagrange_check_detects_a_wrong_leg_term(monkeypatch):
    """The leg-space reference passes the check; injected into it: the legs' centrifugal and
    Coriolis coefficient J'(l) dropped (as if J were constant), then the rod's centre of mass
    measured from P_i instead of B_i: the check fails."""
    p = ASYM_LEGS
    assert lagrange_residual(p, np.random.default_rng(SEED), 3, leg_space_forces)[0] < LAGRANGE_TOL
    real = L.leg_coefficients
    monkeypatch.setattr(
        L, "leg_coefficients", lambda legs, l: (real(legs, l)[0], 0.0 * l, real(legs, l)[2])
    )
    # measured 3.5e-2 (the legs' Coriolis forces are ~0.1 N at these rates)
    assert (
        lagrange_residual(p, np.random.default_rng(SEED), 3, leg_space_forces)[0]
        > 100 * LAGRANGE_TOL
    )

    def from_P(legs, l):
        return real(legs, np.full_like(l, 2.0 * legs.rod_com))

    monkeypatch.setattr(L, "leg_coefficients", from_P)
    assert (
        lagrange_residual(p, np.random.default_rng(SEED), 3, leg_space_forces)[0]
        > 100 * LAGRANGE_TOL
    )


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_core_kernel_legs_equal_the_leg_space_form(legged, backend):
    """The core's kernel adds the legs in task space (x coordinates); oracle_legs.leg_inertia_terms
    is the same Lagrangian in S coordinates: the two agree to rounding on both backends."""
    from rps3_mj.model import core

    rng = np.random.default_rng(SEED)
    x = random_tasks(rng, 25)
    xd = rng.normal(0.0, [1.0, 1.0, 0.3], (25, 3))
    xdd = rng.normal(0.0, [3.0, 3.0, 1.0], (25, 3))
    d = core.fill(core.model(legged), x, xd, task=True, accel=xdd, backend=backend)
    d0 = core.fill(
        core.model(legged.replace(legs=None)), x, xd, task=True, accel=xdd, backend=backend
    )
    np.testing.assert_allclose(d.S_dot, d0.S_dot, rtol=1e-12, atol=1e-12)  # kinematics only
    for k in range(len(x)):
        ref = leg_space_forces(d.q[k], d.S[k], d.S_dot[k], legged)
        # two formulations, each rounding x cond(J^-1) (< 1e3 here): 1e-10 relative
        np.testing.assert_allclose(d.F[k], ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())
    assert np.max(np.abs(d.F - d0.F)) > 1.0  # the legs matter


def test_library_energy_matches_the_oracle(legged):
    rng = np.random.default_rng(SEED)
    x = random_tasks(rng, 30)
    xd = rng.normal(0.0, [1.0, 1.0, 0.3], (30, 3))
    q, qd = K.full_pose_rates(x, xd, legged)
    Kin, U = D.energy(q, qd, legged)
    Ko, Uo = oracle_energy(x, xd, legged)
    np.testing.assert_allclose(Kin, Ko, rtol=1e-12)  # two closed forms: rounding only
    np.testing.assert_allclose(U, Uo, rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(task_points(), st.tuples(*[st.floats(-1, 1)] * 3).map(np.array), st.floats(0.0, 3.0))
def test_reduced_mass_with_legs_is_spd_and_grows(x, s, mass):
    """M~ symmetric positive definite; the legs add a positive semidefinite matrix (their
    kinetic energy is >= 0 for every S)."""
    for base in PARAMS.values():
        p = base.replace(legs=LegParams().with_mass(mass))
        q = K.full_pose(x, p)
        Mt, _ = D.reduced_model(q, s, p)
        M0, _ = D.reduced_model(q, s, base)
        np.testing.assert_allclose(Mt, Mt.T, atol=1e-9)
        assert np.all(np.linalg.eigvalsh(Mt) > 0.0)
        assert np.all(np.linalg.eigvalsh(Mt - M0) > -1e-10 * np.abs(M0).max())


def test_massless_legs_are_the_paper_model(params):
    """LegParams scaled to zero mass = Params(legs=None), to rounding."""
    rng = np.random.default_rng(SEED)
    q = K.full_pose(random_tasks(rng, 20), params)
    S = rng.uniform(-0.5, 0.5, (20, 3))
    Mt, Vt = D.reduced_model(q, S, params.replace(legs=LegParams().scaled(0.0)))
    M0, V0 = D.reduced_model(q, S, params)
    np.testing.assert_array_equal(Mt, M0)
    np.testing.assert_allclose(Vt, V0, rtol=1e-15, atol=1e-12)


def test_static_hold_carries_the_legs_weight(legged):
    """At rest in the level pose the legs' weight costs actuator force, equally per leg."""
    q = K.full_pose([0.0, 0.0, 0.5], legged)
    F = D.inverse_dynamics(q, np.zeros(3), np.zeros(3), legged)
    F0 = D.inverse_dynamics(q, np.zeros(3), np.zeros(3), legged.replace(legs=None))
    # the legs are not free: their weight is held partly by the hinge, partly by the ball joint
    # (which passes it to the other legs through the platform); it costs force, never helps
    assert np.all(F > F0)
    np.testing.assert_allclose(F, F[0], rtol=1e-12)  # symmetric pose: equal forces


def test_power_balance_along_simulated_motion(legged):
    """F . S = d/dt (K + U), K and U from the oracle energy."""
    p = legged
    x0 = np.array([0.1, -0.1, 0.55])
    q0, qd0 = K.full_pose_rates(x0, np.array([0.4, -0.3, 0.05]), p)
    S0 = K.leg_rates(q0, qd0, p)
    Fg = D.inverse_dynamics(q0, np.zeros(3), np.zeros(3), p)

    def force(t):
        return Fg + np.array([40 * np.sin(3 * t), -30.0, 25 * np.cos(2 * t)])

    def rhs(t, y):
        q, S = y[:6], y[6:9]
        # RK stage points lie O(h^2) off the curved manifold (see test_dynamics)
        Sd = D.forward_dynamics(q, S, force(t), p, manifold_tol=1e-4)
        return np.concatenate([K.natural_complement(q, p) @ S, Sd, [force(t) @ S]])

    sol = solve_ivp(
        rhs, (0.0, 0.4), np.concatenate([q0, S0, [0.0]]), method="DOP853", rtol=1e-11, atol=1e-12
    )
    q1, S1, work = sol.y[:6, -1], sol.y[6:9, -1], sol.y[9, -1]

    def total(q, S):
        qd = K.natural_complement(q, p) @ S
        Kin, U = oracle_energy(q[list(K.X_INDEX)], qd[list(K.X_INDEX)], p)
        return Kin + U

    dE = total(q1, S1) - total(q0, S0)
    assert abs(work) > 1.0  # the check is not trivial
    # integrator tolerance 1e-11 relative over ~300 steps -> energy error ~1e-8 J
    assert abs(dE - work) < 1e-6 * max(1.0, abs(work))
    # and the massless model's forces would not balance the legged energy
    p0 = p.replace(legs=None)
    sol0 = solve_ivp(
        lambda t, y: np.concatenate(
            [
                K.natural_complement(y[:6], p0) @ y[6:9],
                D.forward_dynamics(y[:6], y[6:9], force(t), p0, manifold_tol=1e-4),
                [force(t) @ y[6:9]],
            ]
        ),
        (0.0, 0.4),
        np.concatenate([q0, S0, [0.0]]),
        method="DOP853",
        rtol=1e-11,
        atol=1e-12,
    )
    dE0 = total(sol0.y[:6, -1], sol0.y[6:9, -1]) - total(q0, S0)
    assert abs(dE0 - sol0.y[9, -1]) > 1e3 * 1e-6 * max(1.0, abs(work))


# ----------------------------------------------------------------------------------------------
# the fast single-state model and the controllers follow params.legs
def test_task_model_with_legs_matches_reduced_model(legged):
    rng = np.random.default_rng(SEED)
    tm = TaskModel(legged)
    for _ in range(20):
        x = random_tasks(rng, 1)[0]
        xd = rng.normal(0.0, [1.0, 1.0, 0.3])
        m = tm.terms(x, xd)
        Mt, Vt = TaskModel.reduced(m)
        q, _qd = K.full_pose_rates(x, xd, legged)
        Mr, Vr = D.reduced_model(q, m.S, legged)
        # two evaluations of the same equations (3x3 vs 6x6 solve): rounding x cond(J^-1)
        np.testing.assert_allclose(Mt, Mr, rtol=1e-9, atol=1e-9 * np.abs(Mr).max())
        np.testing.assert_allclose(Vt, Vr, rtol=1e-9, atol=1e-9 * np.abs(Vr).max())


@pytest.mark.parametrize(
    "make",
    [
        lambda p: FeedbackLinearization(p, FLGains.critically_damped(15.0)),
        lambda p: SlidingModeController(
            p, SMCGains(gamma=15.0, eta=2.0, beta=30.0, eps=(8.0, 8.0, 10.0), boundary=0.02)
        ),
    ],
    ids=["fl", "smc"],
)
def test_controllers_that_know_the_legs_get_their_acceleration(make):
    """A controller built with Params(legs=...) commands forces that give exactly its commanded
    leg accelerations on the legged model; the massless-leg controller misses them."""
    state = TaskState(x=np.array([0.08, -0.06, 0.48]), xd=np.array([0.1, 0.3, -0.02]))
    ref = ReferenceSample(
        x=np.array([0.05, -0.03, 0.52]),
        xd=np.array([0.2, -0.1, 0.05]),
        xdd=np.array([-0.4, 0.3, 0.1]),
    )
    q, qd = K.full_pose_rates(state.x, state.xd, ASYM_LEGS)
    S = K.leg_rates(q, qd, ASYM_LEGS)
    knows = make(ASYM_LEGS).compute(0.3, state, ref)
    blind = make(ASYM_LEGS.replace(legs=None)).compute(0.3, state, ref)
    np.testing.assert_allclose(
        D.forward_dynamics(q, S, knows.F, ASYM_LEGS), knows.S_dot_star, rtol=1e-9, atol=1e-9
    )  # rounding of two model evaluations
    miss = D.forward_dynamics(q, S, blind.F, ASYM_LEGS) - blind.S_dot_star
    assert np.max(np.abs(miss)) > 1e-2  # m/s^2: 2 kg legs are not negligible


# ----------------------------------------------------------------------------------------------
# against MuJoCo
def legged_mujoco_model(p: Params):
    """The MuJoCo model of ``p`` with physical legs, loops stiffened.

    Uses ``mjmodel.build(p)`` when the builder makes the legs of ``p.legs``; otherwise (builder
    without physical legs) writes them into its output: leg body masses, inertias and centres
    of mass (cylinder frame at P_i, rod frame at B_i, both with z along the leg), gravcomp off,
    then recomputes the derived constants and stiffens the loops as ``build`` does.
    """
    import mujoco

    from rps3_mj.mj import builder

    lg = p.legs
    m = builder.build(p, visual=False)
    cyl = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"leg{k}_cylinder") for k in (1, 2, 3)]
    rod = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"leg{k}_rod") for k in (1, 2, 3)]
    if np.allclose(m.body_mass[cyl], lg.cylinder_mass, rtol=1e-12):
        return m
    m = builder.build(p.replace(legs=None), visual=False, leg_gravcomp=False, invweight_scale=None)
    for c, r in zip(cyl, rod, strict=True):
        m.body_mass[c], m.body_mass[r] = lg.cylinder_mass, lg.rod_mass
        m.body_ipos[c], m.body_ipos[r] = [0.0, 0.0, lg.cylinder_com], [0.0, 0.0, -lg.rod_com]
        m.body_iquat[c] = m.body_iquat[r] = [1.0, 0.0, 0.0, 0.0]
        m.body_inertia[c] = [lg.cylinder_inertia_transverse] * 2 + [lg.cylinder_inertia_axial]
        m.body_inertia[r] = [lg.rod_inertia_transverse] * 2 + [lg.rod_inertia_axial]
    mujoco.mj_setConst(m, mujoco.MjData(m))
    return builder.stiffen_loops(m)


def mujoco_errors(p: Params, model_params: Params, n: int, seed: int) -> dict[str, np.ndarray]:
    """Relative errors of ``model_params``' forward/inverse dynamics against MuJoCo built from
    ``p``, over n random states (q, S, F): mj_forward, the rigid solve from MuJoCo's own M and
    loop Jacobians, and mj_inverse."""
    import mujoco

    from rps3_mj.mj import analysis

    m = legged_mujoco_model(p)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    out: dict[str, list] = {"forward": [], "rigid": [], "inverse": []}
    for x in random_tasks(rng, n):
        q = K.full_pose(x, p)
        S = rng.uniform(-0.5, 0.5, 3)
        F = rng.uniform(-200.0, 800.0, 3)
        a = D.forward_dynamics(q, S, F, model_params)
        rel = lambda u, v: np.linalg.norm(u - v) / np.linalg.norm(v)  # noqa: E731
        out["forward"].append(rel(analysis.slide_accelerations(m, d, q, S, F, params=p), a))
        out["rigid"].append(rel(analysis.rigid_slide_accelerations(m, d, q, S, F, params=p), a))
        out["inverse"].append(rel(analysis.inverse_leg_forces(m, d, q, S, a, params=p)[0], F))
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("mass", MASSES, ids=[f"{m:.3g}kg" for m in MASSES])
def test_extended_model_matches_mujoco(mass):
    """100 random states per mass, Ixx != Iyy, leg gravity on. The rigid solve from MuJoCo's
    own M, bias forces and loop Jacobians agrees to rounding (measured 2.5e-15); mj_forward
    adds the residual constraint softness (measured max 4.7e-10 at scale 1e-6): bound 1e-8,
    the issue's target."""
    p = PARAMS["asym"].replace(legs=LegParams().with_mass(mass))
    e = mujoco_errors(p, p, 100, seed=int(1000 * mass))
    assert e["rigid"].max() < 1e-12
    assert e["forward"].max() < 1e-8
    assert e["inverse"].max() < 1e-8


def test_mujoco_check_detects_the_massless_model():
    """The same check with the paper's massless-leg model against 2.1 kg legs fails by orders
    of magnitude (the legs are 7 % of the moving mass)."""
    p = ASYM_LEGS
    e = mujoco_errors(p, p.replace(legs=None), 10, seed=5)
    assert e["rigid"].min() > 1e-3
