"""forward_dynamics' one-pass screen (core.screened_forward): on batches that pass every check it
returns the validated path's numbers bit for bit; a batch with any state that fails a check goes
to the validated path, which raises exactly the error it raised before the screen existed.

The reference is the same call with the screen switched off (``screened_forward`` patched to
decline), i.e. the validated path alone: inputs.batch, the kernel, checks.domain / manifold /
stroke / conditioning.
"""

from __future__ import annotations

import numpy as np
import pytest

from rps3_mj import LegParams, Params, SingularityError, WorkspaceError
from rps3_mj.model import core
from rps3_mj.model import dynamics as D
from rps3_mj.model import kinematics as K

pytestmark = pytest.mark.skipif(
    core.default_backend() != "numba", reason="the screen is the compiled path"
)

ASYM = Params(Ixx=4.0, Iyy=6.0, Izz=9.0)


def _batch(p: Params, n: int, seed: int = 3):
    rng = np.random.default_rng(seed)
    x = np.column_stack(
        [rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n), rng.uniform(0.4, 0.7, n)]
    )
    xd = rng.normal(0.0, [0.5, 0.5, 0.1], (n, 3))
    d = core.fill(core.model(p), x, xd, task=True, what=core.POSE)
    return np.array(d.q), np.array(d.S), rng.uniform(0.0, 400.0, (n, 3))


def _validated(monkeypatch, *args, **kwargs):
    with monkeypatch.context() as mp:
        mp.setattr(core, "screened_forward", lambda *a, **k: None)
        return D.forward_dynamics(*args, **kwargs)


@pytest.mark.parametrize(
    "p", [Params(), ASYM, Params(legs=LegParams())], ids=["nominal", "asym", "legs"]
)
@pytest.mark.parametrize("parallel", [False, True])
def test_screened_batch_is_bit_identical_to_the_validated_path(monkeypatch, p, parallel):
    q, S, F = _batch(p, 200)
    if parallel:  # chunks on the thread pool
        monkeypatch.setattr(core, "PARALLEL_MIN", 16)
    assert core.screened_forward(p, q, S, F, manifold_tol=1e-6, cond_max=1e8) is not None
    fast = D.forward_dynamics(q, S, F, p)
    ref = _validated(monkeypatch, q, S, F, p)
    assert fast.shape == ref.shape == (200, 3)
    np.testing.assert_array_equal(fast, ref)
    # batch shapes are kept
    np.testing.assert_array_equal(
        D.forward_dynamics(q.reshape(10, 20, 6), S.reshape(10, 20, 3), F.reshape(10, 20, 3), p),
        ref.reshape(10, 20, 3),
    )


def _bad_cases(p: Params):
    """(name, q, S, F) batches with one offending state at index 137."""
    q, S, F = _batch(p, 200)
    k = 137
    cases = []
    qq = q.copy()
    qq[k, 1] += 0.02
    cases.append(("manifold", qq, S, F))
    qq = q.copy()
    qq[k, 2] *= -1.0
    cases.append(("Zc", qq, S, F))
    xs = np.array([np.pi / 2 - 1e-9, np.pi / 2 - 1e-9, 0.5])
    qq = q.copy()
    qq[k] = K.full_pose(xs, p)
    cases.append(("singular", qq, S, F))
    FF = F.copy()
    FF[k, 1] = np.nan
    cases.append(("F nan", q, S, FF))
    SS = S.copy()
    SS[k, 0] = np.inf
    cases.append(("S inf", q, SS, F))
    qq = q.copy()
    qq[k, 4] = np.nan
    cases.append(("q nan", qq, S, F))
    return cases


@pytest.mark.parametrize("case", range(6))
def test_a_bad_state_raises_what_the_validated_path_raises(monkeypatch, case):
    p = Params()
    name, q, S, F = _bad_cases(p)[case]
    assert core.screened_forward(p, q, S, F, manifold_tol=1e-6, cond_max=1e8) is None, name
    with pytest.raises((ValueError, WorkspaceError, SingularityError)) as ref:
        _validated(monkeypatch, q, S, F, p)
    with pytest.raises(type(ref.value)) as got:
        D.forward_dynamics(q, S, F, p)
    assert str(got.value) == str(ref.value)
    assert "137" in str(got.value) or "F[137" in str(got.value) or "[137" in str(got.value)


def test_stroke_limits_are_screened():
    """A leg past l_max (the only failing check) sends the batch to the validated path."""
    q, S, F = _batch(Params(), 200)
    l = K.leg_lengths(q, Params())
    p = Params(l_min=float(l.min()) - 1e-3, l_max=float(np.sort(l.ravel())[-2]))  # one too long
    assert core.screened_forward(p, q, S, F, manifold_tol=1e-6, cond_max=1e8) is None
    with pytest.raises(WorkspaceError, match="violates l_max"):
        D.forward_dynamics(q, S, F, p)
    p_ok = Params(l_min=float(l.min()) - 1e-3, l_max=float(l.max()) + 1e-3)
    assert core.screened_forward(p_ok, q, S, F, manifold_tol=1e-6, cond_max=1e8) is not None


def test_manifold_tolerance_is_the_callers():
    p = Params()
    q, S, F = _batch(p, 50)
    q[7, 1] += 1e-5  # 1e-5 m off the leg plane: outside 1e-6 m, inside 1e-4 m
    with pytest.raises(WorkspaceError, match="off the constraint manifold"):
        D.forward_dynamics(q, S, F, p)
    assert D.forward_dynamics(q, S, F, p, manifold_tol=1e-4).shape == (50, 3)
