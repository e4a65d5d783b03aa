"""Analytic model vs MuJoCo, fast form of validate/model_vs_mujoco.py (the same check functions,
rps3_mj.studies.model_vs_mujoco)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rps3_mj.mj import analysis, builder, loader
from rps3_mj.model import dynamics as dyn
from rps3_mj.studies import model_vs_mujoco as mvm

P = mvm.ASYM  # Ixx != Iyy


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return builder.build(P, visual=False)


@pytest.fixture(scope="module")
def states() -> list:
    return mvm.random_states(np.random.default_rng(7), 100, P)


def test_kinematics(model: mujoco.MjModel, states: list) -> None:
    k = mvm.kinematics_check(model, states[:20], P)
    assert k["site_vs_B"] < 1e-12  # rounding (measured 4e-16 m)
    assert k["loop_gap"] < 1e-12  # rounding (measured 7e-16 m)
    assert k["leg_length"] < 1e-12
    assert k["fk_vs_pose"] < 1e-9  # Newton FK stopping tolerance (measured 2e-12)


def test_jacobians(model: mujoco.MjModel, states: list) -> None:
    j = mvm.jacobian_check(model, states[:20], P)
    assert j["N"] < 1e-10 and j["W_N_mj"] < 1e-10  # measured 3e-15: rounding only


def test_forward_and_inverse_dynamics(model: mujoco.MjModel, states: list) -> None:
    """>= 100 states. Floor: the 1e-8 kg leg inertia, 3.4e-10 relative (it scales with the leg
    mass, so it is physics, not noise); mj_forward adds the residual constraint softness
    (measured max 4.1e-9 over 200 states). Bounds: 1e-8 (2.5x the worst measured) and the
    issue's 1e-6 target is met with 100x margin."""
    d = mvm.dynamics_check(model, states, P)
    assert d["rigid"].max() < 1e-9  # measured 3.4e-10
    assert d["forward"].max() < 1e-8  # measured 4.1e-9
    assert d["inverse"].max() < 5e-9  # measured 6.4e-10
    assert d["gravity"].max() < 1e-12  # static: no leg inertia involved (measured 5e-15)


def test_default_weighting_is_rubber(states: list) -> None:
    """Why stiffen_loops exists: with MuJoCo's default body_invweight0 the accelerations are
    off by orders of magnitude (measured 1e6 relative)."""
    m = builder.build(P, visual=False, invweight_scale=None)
    d = mujoco.MjData(m)
    q, S, F = states[0]
    a = dyn.forward_dynamics(q, S, F, P)
    assert mvm.relative_error(analysis.slide_accelerations(m, d, q, S, F), a) > 1.0


def test_open_loop_agreement(model: mujoco.MjModel) -> None:
    """0.3 s of mj_step (RK4, 1e-3 s) vs the analytic model (DOP853, rtol 1e-12) under the same
    piecewise-constant forces. Measured max pose error 3e-10 over 1 s (the open-loop
    instability amplifies errors ~e^(1.5 t)); bound 1e-8."""
    q0, S0, F0 = mvm.open_loop_start(P)
    _ts, q_ref = mvm.analytic_rollout(q0, S0, F0, 20.0, 0.3, P)
    r = mvm.mujoco_rollout(model, q0, S0, F0, 20.0, 0.3)
    assert np.abs(r["q"] - q_ref).max() < 1e-8
    assert r["gap"].max() < 5e-9  # measured 6e-10 m (loop-error time constant 2 ms)
    assert r["warnings"] == 0


def test_warning_free_rollout() -> None:
    r = mvm.warning_free_rollout(loader.load(), T=1.0)
    assert r["finite"]
    assert all(v == 0 for v in r["warnings"].values()), r["warnings"]
    assert r["max_loop_gap"] < 1e-8  # measured ~1e-9 m under +/-50 N noise
    assert 0.3 < r["final_Zc"] < 0.7  # stayed in the workspace


def test_same_seed_same_trajectory() -> None:
    m = loader.load()
    a = mvm.warning_free_rollout(m, T=0.2, seed=3)
    b = mvm.warning_free_rollout(m, T=0.2, seed=3)
    assert a == b


def test_leg_mass_threshold_interpolates_log_log() -> None:
    """Errors growing as m^2 between swept masses 1 and 10 kg (0.1 % -> 10 %) cross 1 % at
    sqrt(10) kg; a sweep that starts above or never reaches 1 % has no threshold."""
    row = lambda m, e: [m, e, e, 0.0, e, e, 0.0]  # noqa: E731  (all error columns equal)
    t = mvm.leg_mass_thresholds([row(1.0, 1e-3), row(10.0, 1e-1)])
    assert all(v == pytest.approx(np.sqrt(10.0), rel=1e-12) for v in t.values())
    assert set(mvm.leg_mass_thresholds([row(1.0, 0.5), row(10.0, 0.9)]).values()) == {None}
    assert set(mvm.leg_mass_thresholds([row(1.0, 1e-4), row(10.0, 1e-3)]).values()) == {None}
