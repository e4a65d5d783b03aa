"""How runs end (rps3_mj.sim.status) and the MuJoCo version gate (rps3_mj.mj.native).

* The status table: every failed outcome has a message template, and the templates take the
  values the loops keep.
* Issue 17, "the two plants do not fail the same way": under a 100 kN step (scenario ``step``,
  FL) both plants, in the compiled and in the general loop, end with the same status, the
  same reason and the same divergence time to the step. Before, the analytic plant stopped at
  2.263 s ("crossed a singularity"), MuJoCo at 2.265 s ("left the workspace", Zc = 206 m):
  both had let the platform fly to legs of ~200 m. Now the physical leg bound
  (``status.LEG_BOUND (R + r)``, 7 m here) stops both at the same sample, with legs of 7.1 m.
* A running mujoco that is not a validated version: one warning, then the general loop
  (the same numbers as ``loop="general"``), never a crash.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from rps3_mj.mj import native
from rps3_mj.sim import mujoco_rollout, status
from rps3_mj.sim.batch import simulate_batch
from rps3_mj.sim.status import MESSAGE, Failure, Status
from rps3_mj.studies import scenarios

STEP = scenarios.get("step")


def test_every_failed_status_has_a_message_that_formats() -> None:
    failed = [s for s in Status if s not in (Status.RUNNING, Status.DONE)]
    assert set(MESSAGE) == set(failed)
    v = np.array([1.0, 2.0, 3.0])
    for s in failed:
        msg = status.message(
            Failure(s, x=v, xd=v, l=v, F=v, gap=0.5, error="boom", names="mjWARN_BADQACC"),
            STEP.plant_params,
        )
        assert msg and "{" not in msg


def test_state_check_order_and_conditions() -> None:
    """state_status decides the first failed condition, in the documented order."""
    lim = status.limits([STEP.plant_params.replace(l_min=0.3, l_max=0.8)])[0]
    x, xd, l = (0.0, 0.0, 0.5), (0.0, 0.0, 0.0), (0.5, 0.5, 0.5)

    def code(**kw):
        a = dict(x=x, xd=xd, l=l, det=1.0, det0=2.0, gap=0.0, lim=lim)
        a.update(kw)
        return status.state_status(**a)

    assert code() == 0
    assert code(x=(np.nan, 0.0, 0.5), l=(np.nan,) * 3) == Status.STATE_NONFINITE
    assert code(x=(0.0, 0.0, -0.1), l=(0.2,) * 3) == Status.WORKSPACE
    assert code(x=(1.6, 1.6, 0.5)) == Status.WORKSPACE  # cos + cos < 0
    assert code(l=(0.2, 0.5, 0.5), det=-1.0) == Status.STROKE_LOW  # stroke before singularity
    assert code(l=(0.5, 0.9, 0.5)) == Status.STROKE_HIGH
    free = status.limits([STEP.plant_params])[0]  # no stroke: the physical bound 7 m
    assert code(l=(0.5, 7.5, 0.5), lim=free) == Status.LEG_BOUND
    assert code(det=-1.0) == Status.SINGULARITY
    assert code(det=np.nan) == Status.SINGULARITY
    assert code(gap=2e-3) == Status.LOOP_GAP
    # the batched form (compiled on the numba backend) gives the same codes
    X = np.array([x, (0.0, 0.0, -0.1), x, x])
    L = np.array([l, l, (0.5, 7.5, 0.5), l])
    codes = status.state_statuses(
        X,
        np.zeros((4, 3)),
        L,
        np.array([1.0, 1, 1, -1]),
        np.ones(4),
        np.zeros(4),
        np.repeat(free, 4),
    )
    assert codes.tolist() == [0, Status.WORKSPACE, Status.LEG_BOUND, Status.SINGULARITY]


def test_both_plants_fail_the_same_way_under_a_100_kN_step() -> None:
    big = dataclasses.replace(STEP.disturbance, amplitude=1e5)
    kw = dict(
        reference=STEP.reference,
        x0=STEP.x0,
        duration=2.5,
        plant_params=STEP.plant_params,
        disturbance=big,
        force_limit=STEP.force_limit,
        record=["x", "l"],
    )
    ends = {}
    for plant in ("analytic", "mujoco"):
        for loop in ("auto", "general"):
            b = simulate_batch(STEP.controller("fl"), plant=plant, loop=loop, **kw)
            assert b.status[0] == "diverged", (plant, loop, b.errors[0])
            reason = b.errors[0].split(": ", 1)[1].split(": l = ")[0]
            ends[plant, loop] = (reason, float(b.divergence_time[0]))
            # the reported legs are beyond the bound, the last sample is a real 3-RPS state
            n = int(b.samples[0])
            assert np.all(b.arrays["l"][0, n - 1] < status.LEG_BOUND * 0.7)
    assert len(set(ends.values())) == 1, ends
    reason, t = ends["analytic", "auto"]
    assert reason == "legs beyond any real 3-RPS of this geometry"
    assert 2.0 < t < 2.1  # 1 ms steps: the same sample on all four


@pytest.mark.skipif(not mujoco_rollout.available(), reason="compiled MuJoCo loop unavailable")
def test_an_unvalidated_mujoco_version_warns_once_and_runs_the_general_loop(monkeypatch) -> None:
    import mujoco

    kw = dict(reference=STEP.reference, x0=STEP.x0, duration=0.05, plant_params=STEP.plant_params)
    ref = simulate_batch(STEP.controller("smc"), plant="mujoco", loop="general", **kw)
    used: list[int] = []
    monkeypatch.setattr(mujoco_rollout, "run", lambda spec, out: used.append(1))
    monkeypatch.setattr(mujoco, "__version__", "4.1.0")
    native.validated.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="validated on mujoco 4.0.x, not 4.1.0") as rec:
            r = simulate_batch(STEP.controller("smc"), plant="mujoco", **kw)
            simulate_batch(STEP.controller("smc"), plant="mujoco", **kw)
        assert len([w for w in rec if "validated" in str(w.message)]) == 1  # once
        assert not mujoco_rollout.available() and used == []
        np.testing.assert_array_equal(r.arrays["x"], ref.arrays["x"])
    finally:
        native.validated.cache_clear()
    monkeypatch.undo()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert mujoco_rollout.available()
