"""The batched feasibility screen (``references.feasibility_errors``) gives exactly the verdicts
and messages of ``check_feasible`` (the oracle, run case by case), on both core backends: at
the stroke limit to 1e-13 m on either side, in the band where the scaled-Jacobian Frobenius
bound is above cond_max but the 2-norm condition number is not, for every kind of
infeasibility, and over random geometries and references (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rps3_mj import Params, SingularityError, WorkspaceError
from rps3_mj.control import references
from rps3_mj.control.references import (
    SinusoidalReference,
    check_feasible,
    feasibility_errors,
    jacobian_condition,
)
from rps3_mj.model import core
from rps3_mj.model import kinematics as kin

REF = SinusoidalReference(
    mean=(0.0, 0.0, 0.5),
    amplitude=(0.1, 0.1, 0.05),
    frequency=(0.5, 0.5, 0.5),
    phase=(0.0, 1.5707963267948966, 0.0),
)
LOW = SinusoidalReference(
    mean=(0.0, 0.0, 0.3), amplitude=(0.0, 0.0, 0.4), frequency=(0.0, 0.0, 0.5)
)
LEVEL = SinusoidalReference(mean=(0.0, 0.0, 0.5))


def _oracle(case, duration, **kw):
    ref, p, extra = case
    try:
        check_feasible(ref, p, duration, extra_states=extra, **kw)
    except (WorkspaceError, SingularityError) as exc:
        return exc
    return None


def _same(got, want) -> None:
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        assert type(g) is type(w)
        if w is not None:
            assert str(g) == str(w)
            assert getattr(g, "index", None) == getattr(w, "index", None)


def _max_leg(ref, p, duration) -> float:
    return check_feasible(ref, p, duration).l_max


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_verdicts_and_messages_equal_check_feasible(backend: str) -> None:
    p = Params()
    top = _max_leg(REF, p, 2.0)
    cases = [
        (REF, p, None),  # feasible
        (REF, Params(R=0.42, r=0.28), [[0.02, -0.01, 0.48]]),  # feasible, other geometry
        (REF, Params(l_min=0.3, l_max=0.5), None),  # stroke
        (REF, p, [[0.0, 0.0, -0.1]]),  # below the base
        (REF, p, [[1.6, 1.6, 0.5]]),  # no loop closure
        (LOW, p, None),  # Zc < 0 at t = 1.27 s
        (REF, p.replace(l_max=top - 1e-13), None),  # 1e-13 m beyond: infeasible
        (REF, p.replace(l_max=top + 1e-13), None),  # 1e-13 m inside: feasible
        (REF, p, [[0.05, 0.0, 0.5], [0.0, -0.05, 0.45]]),  # two extra states
    ]
    with core.backend(backend):
        got = feasibility_errors(cases, 2.0)
    want = [_oracle(c, 2.0) for c in cases]
    _same(got, want)
    assert [w is None for w in want] == [True, True, False, False, False, False, False, True, True]


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_condition_band_uses_the_exact_condition_number(backend: str) -> None:
    # at the level pose the scaled J_x has 2-norm condition sqrt(2) = 1.414 but a larger
    # Frobenius bound: cond_max between the two must pass (exact value), below must fail
    p = Params()
    q = kin.full_pose(np.array([0.0, 0.0, 0.5]), p)
    c2 = float(jacobian_condition(q, p))
    cases = [(LEVEL, p, None)]
    for cond_max, feasible in ((c2 * 1.01, True), (c2 * 0.99, False)):
        with core.backend(backend):
            got = feasibility_errors(cases, 1.0, cond_max=cond_max)
        want = [_oracle(c, 1.0, cond_max=cond_max) for c in cases]
        _same(got, want)
        assert (want[0] is None) is feasible


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_a_screen_without_its_margin_is_caught(backend: str, monkeypatch) -> None:
    # the comparison detects a wrong screen: with the certain-pass margin turned into a
    # 1 mm tolerance the case 1e-13 m beyond l_max passes without the exact check
    p = Params()
    case = (REF, p.replace(l_max=_max_leg(REF, p, 2.0) - 1e-13), None)
    monkeypatch.setattr(references, "_MARGIN", -1e-3)
    with core.backend(backend):
        got = feasibility_errors([case], 2.0)
    with pytest.raises(AssertionError):
        _same(got, [_oracle(case, 2.0)])


def test_bad_horizon_and_empty() -> None:
    with pytest.raises(ValueError, match="duration"):
        feasibility_errors([(REF, Params(), None)], 0.0)
    assert feasibility_errors([], 1.0) == []


@settings(max_examples=25, deadline=None)
@given(
    R=st.floats(0.3, 0.5),
    r=st.floats(0.2, 0.35),
    mean_z=st.floats(0.1, 0.8),
    amp=st.floats(0.0, 0.6),
    amp_z=st.floats(0.0, 0.3),
    l_max=st.floats(0.45, 0.9),
    extra=st.lists(st.floats(-0.8, 0.8), min_size=3, max_size=3),
)
def test_random_cases_agree_with_check_feasible(R, r, mean_z, amp, amp_z, l_max, extra) -> None:
    ref = SinusoidalReference(
        mean=(0.0, 0.0, mean_z), amplitude=(amp, amp / 2, amp_z), frequency=(0.5, 0.7, 0.5)
    )
    p = Params(R=R, r=r, l_max=l_max)
    ex = [[extra[0], extra[1], mean_z + extra[2] / 4]]
    cases = [(ref, p, ex), (ref, Params(R=R, r=r), None)]
    _same(feasibility_errors(cases, 1.0), [_oracle(c, 1.0) for c in cases])
