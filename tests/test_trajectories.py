"""Sinusoidal references: analytic derivatives, dependent coordinates, feasibility checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rps3_mj import Params, SingularityError, WorkspaceError
from rps3_mj.control.references import SinusoidalReference, check_feasible, jacobian_condition
from rps3_mj.model import kinematics as kin
from rps3_mj.studies import scenarios

REF = SinusoidalReference(
    mean=(0.02, -0.01, 0.5),
    amplitude=(0.1, 0.15, 0.05),
    frequency=(0.5, 0.7, 1.3),
    phase=(0.3, 1.0, -0.2),
)


def test_derivatives_match_finite_differences() -> None:
    t = np.linspace(0.0, 3.0, 31)
    h = 1e-5
    r, rp, rm = REF(t), REF(t + h), REF(t - h)
    # central differences: truncation h^2/6 * |x'''| <= h^2/6 A w^3 (~1e-9) plus rounding
    # eps/h * |x| (~1e-11): 1e-8 absolute
    np.testing.assert_allclose((rp.x - rm.x) / (2 * h), r.xd, atol=1e-8)
    np.testing.assert_allclose((rp.xd - rm.xd) / (2 * h), r.xdd, atol=1e-7)
    assert r.x.shape == (31, 3) and REF(0.5).x.shape == (3,)


def test_pose_follows_constraints() -> None:
    p = Params()
    t = np.linspace(0.0, 2.0, 21)
    h = 1e-6
    q, qd, qdd = REF.pose(t, p)
    np.testing.assert_allclose(kin.constraint_residual(q, p), 0.0, atol=1e-14)
    qp, qdp, _ = REF.pose(t + h, p)
    qm, qdm, _ = REF.pose(t - h, p)
    # central differences of the dependent coordinates; errors as above (h = 1e-6)
    np.testing.assert_allclose((qp - qm) / (2 * h), qd, atol=1e-8)
    np.testing.assert_allclose((qdp - qdm) / (2 * h), qdd, atol=1e-6)


def test_scenario_reference_is_feasible() -> None:
    sc = scenarios.get("nominal")
    f = check_feasible(sc.reference, sc.plant_params, sc.duration, extra_states=[sc.x0])
    assert 0.4 < f.l_min < f.l_max < 0.6
    assert f.cond_max < 2.0
    # the uncertain controller model must also evaluate the reference
    check_feasible(sc.reference, Params.paper_uncertain(), sc.duration)


def test_reference_below_base_is_rejected_with_time() -> None:
    bad = SinusoidalReference(
        mean=(0.0, 0.0, 0.3), amplitude=(0.0, 0.0, 0.4), frequency=(0.0, 0.0, 0.5)
    )
    # Zc = 0.3 + 0.4 sin(pi t) first reaches 0 at t = 1 + asin(0.75)/pi = 1.27 s
    with pytest.raises(WorkspaceError, match=r"t = 1\.2[78]\d s") as info:
        check_feasible(bad, Params(), 3.0, dt=0.001)
    assert info.value.quantity == "Zc"


def test_stroke_limits_are_checked() -> None:
    with pytest.raises(WorkspaceError, match="infeasible"):
        check_feasible(REF, Params(l_min=0.3, l_max=0.5), 2.0)


def test_too_close_to_singularity_is_rejected() -> None:
    with pytest.raises(SingularityError, match="condition number"):
        check_feasible(REF, Params(), 1.0, cond_max=1.2)
    q = kin.full_pose(np.array([0.0, 0.0, 0.5]), Params())
    # level pose of the paper's manipulator: the two angle columns of J_x/(r) equal, and
    # the Zc column is orthogonal to them: condition sqrt(2)
    assert jacobian_condition(q, Params()) == pytest.approx(math.sqrt(2.0), rel=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(amplitude=(-0.1, 0, 0)),
        dict(frequency=(0, 0, -1)),
        dict(mean=(0.0, 0.5)),
        dict(phase=(0, 0, float("nan"))),
    ],
)
def test_bad_reference_parameters(kwargs) -> None:
    with pytest.raises(ValueError):
        SinusoidalReference(**kwargs)


def test_bad_horizon() -> None:
    with pytest.raises(ValueError, match="duration"):
        check_feasible(REF, Params(), 0.0)
