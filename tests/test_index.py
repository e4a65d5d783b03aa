"""The named state index: one per model, its addresses against MuJoCo's own name lookup, and
the warning-counter comparison the plants run after every step."""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from rps3_mj import Params
from rps3_mj.mj import builder, state
from rps3_mj.mj.index import WARNING_NAMES, ModelIndex


def test_index_is_built_once_per_model_and_matches_mujoco_names() -> None:
    m = builder.build(Params(), visual=False)
    ix = ModelIndex.of(m)
    assert ModelIndex.of(m) is ix
    assert ModelIndex.of(copy.copy(m)) is not ix  # a copy is another model
    for j in range(m.njnt):
        name = m.joint(j).name
        adr, dof = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        width = {mujoco.mjtJoint.mjJNT_BALL: (4, 3), mujoco.mjtJoint.mjJNT_FREE: (7, 6)}.get(
            mujoco.mjtJoint(m.jnt_type[j]), (1, 1)
        )
        assert ix.qpos[name] == slice(adr, adr + width[0])
        assert ix.dof[name] == slice(dof, dof + width[1])
    for k in (1, 2, 3):
        assert ix.slide_qpos[k - 1] == m.joint(f"leg{k}_slide").qposadr[0]
        assert ix.tip_sites[k - 1] == m.site(f"leg{k}_tip").id
    assert ix.platform == m.body("platform").id


def test_new_warnings_names_only_grown_counters() -> None:
    m = builder.build(Params(), visual=False)
    d = mujoco.MjData(m)
    d.warning[mujoco.mjtWarning.mjWARN_BADQPOS].number = 2  # already there before
    before = state.warning_counts(d)
    assert state.new_warnings(before, d) == []
    d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number += 1
    assert state.new_warnings(before, d) == ["mjWARN_BADQACC"]
    assert len(WARNING_NAMES) == len(d.warning.number)
    np.testing.assert_array_equal(
        before,
        state.warning_counts(d) - np.eye(len(before), dtype=int)[mujoco.mjtWarning.mjWARN_BADQACC],
    )
