"""One spelling per concept, the old spellings still working (issue 10), and the shared input
checks of rps3_mj.inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rps3_mj import inputs, mjmodel, scenarios
from rps3_mj.mj import analysis
from rps3_mj.model.kinematics import X_INDEX, X_NAMES
from rps3_mj.sim.scenario import Disturbance, DisturbanceKind
from rps3_mj.studies import paper


def test_axis_names() -> None:
    assert X_NAMES == ("phi", "theta", "Zc") and len(X_NAMES) == len(X_INDEX)
    assert paper.AXES is X_NAMES


def test_disturbance_kind_is_an_enum_and_strings_still_work() -> None:
    d = Disturbance("step", amplitude=100.0, onset=2.0)
    assert d.kind is DisturbanceKind.STEP and d.kind == "step"
    assert d == Disturbance(DisturbanceKind.STEP, amplitude=100.0, onset=2.0)
    assert Disturbance().kind is DisturbanceKind.NONE
    np.testing.assert_array_equal(d(2.5), [100.0, 100.0, 100.0])
    assert json.loads(json.dumps(d.to_dict()))["kind"] == "step"
    with pytest.raises(ValueError, match=r"Disturbance\.kind must be 'none', 'step' or 'sine'"):
        Disturbance("ramp")


def test_to_dict_and_describe_are_one_method() -> None:
    sc = scenarios.get("step")
    assert sc.to_dict() == sc.describe()
    assert sc.disturbance.to_dict() == sc.disturbance.describe()
    assert sc.to_dict()["disturbance"] == {
        "kind": "step",
        "amplitude_N": 100.0,
        "frequency_hz": 0.0,
        "onset_s": 2.0,
        "channel": [1.0, 1.0, 1.0],
    }


def test_mujoco_natural_complement_name() -> None:
    assert mjmodel.mj_natural_complement is analysis.natural_complement


@pytest.mark.parametrize(
    "value, n, match",
    [
        (np.zeros((2, 4)), 3, r"trailing dimension of x must be 3, got shape \(2, 4\)"),
        (3.0, 3, "trailing dimension of x must be 3"),
        # plain words, no numpy reprs (issue 9)
        ([[0.0, np.nan, 0.0]], 3, r"x must be finite; x\[0, 1\] is nan$"),
    ],
)
def test_batch_rejects(value, n: int, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        inputs.batch(value, n, "x")


def test_batch_and_same_batch_accept_broadcasting() -> None:
    a = inputs.batch(np.zeros((4, 1, 6)), 6, "q")
    b = inputs.batch(np.zeros((5, 3)), 3, "S")
    inputs.same_batch(a, b, "q", "S")  # (4, 1) and (5,) broadcast
    with pytest.raises(ValueError, match=r"batch shapes of q \(4, 2\) and S \(3,\)"):
        inputs.same_batch(np.zeros((4, 2, 6)), np.zeros((3, 3)), "q", "S")


def test_per_axis() -> None:
    assert inputs.per_axis(2, "kp") == (2.0, 2.0, 2.0)
    assert inputs.per_axis([1, 2, 3], "kp", positive=True) == (1.0, 2.0, 3.0)
    with pytest.raises(ValueError, match=r"kp must be a scalar or 3 values .* shape \(2,\)"):
        inputs.per_axis([1, 2], "kp")
    with pytest.raises(ValueError, match=r"kp must be finite and > 0 per axis, got \[1.0, 0.0"):
        inputs.per_axis([1, 0, 3], "kp", positive=True)
    assert inputs.per_axis([1, 0, -3], "offset") == (1.0, 0.0, -3.0)


def test_shaped() -> None:
    assert inputs.shaped(np.zeros((7, 3)), (None, 3), "F").shape == (7, 3)
    with pytest.raises(ValueError, match=r"F must have shape \(n, 3\), got \(7, 2\)"):
        inputs.shaped(np.zeros((7, 2)), (None, 3), "F")
    with pytest.raises(ValueError, match="F must be finite"):
        inputs.shaped([[np.inf, 0, 0]], (None, 3), "F", finite=True)


def test_controllers_and_references_have_to_dict() -> None:
    sc = scenarios.get("nominal")
    for obj in (sc.controller("smc"), sc.controller("fl"), sc.reference):
        assert obj.to_dict() == obj.describe()
    assert sc.controller("fl").to_dict()["controller"] == "fl"


def test_home_pose_once() -> None:
    from rps3_mj.mj import builder
    from rps3_mj.model import kinematics as kin

    np.testing.assert_array_equal(builder.home_pose(height=0.45), kin.home_pose(None, 0.45))
    np.testing.assert_array_equal(mjmodel.home_pose(), [0.0, 0.0, builder.HOME_HEIGHT, 0, 0, 0])
