"""Named addresses of the rps3 elements (joints, bodies, sites, actuators) in one compiled model.

One :class:`ModelIndex` is built per model (:meth:`ModelIndex.of` caches it, like dm_control's
``physics.named`` indexers) and every reader of MuJoCo state goes through it: the plants of
:mod:`rps3_mj.sim.plants`, the functions of :mod:`rps3_mj.mj.state`, the renderer and the
validation scripts. Besides the rps3 names it maps EVERY named joint to its ``qpos`` / ``qvel``
slice (``index.qpos["leg1_slide"]``) and names MuJoCo's warnings, so that a state check can
compare warning counters before and after a step (dm_control's ``check_invalid_state``).
"""

from __future__ import annotations

import weakref
from typing import Any

import mujoco
import numpy as np

__all__ = ["WARNING_NAMES", "ModelIndex"]

#: MuJoCo's warning names, in the order of ``MjData.warning`` (``mjWARN_BADQACC``, ...).
WARNING_NAMES: tuple[str, ...] = tuple(
    mujoco.mjtWarning(i).name for i in range(int(mujoco.mjtWarning.mjNWARNING))
)

_CACHE: weakref.WeakKeyDictionary[Any, ModelIndex] = weakref.WeakKeyDictionary()

_QPOS_WIDTH = {int(mujoco.mjtJoint.mjJNT_FREE): 7, int(mujoco.mjtJoint.mjJNT_BALL): 4}
_DOF_WIDTH = {int(mujoco.mjtJoint.mjJNT_FREE): 6, int(mujoco.mjtJoint.mjJNT_BALL): 3}

# ----------------------------------------------------------------------------------------------
# addressing


class ModelIndex:
    """qpos/qvel addresses and ids of the named rps3 elements in one model.

    All ids and addresses are MuJoCo's; arrays are ``int`` index arrays in leg order 1, 2, 3.

    Attributes:
        hinge_jnt, slide_jnt: joint ids of ``leg<k>_hinge`` / ``leg<k>_slide``.
        hinge_qpos, hinge_dof, slide_qpos, slide_dof: their qpos / dof addresses.
        ball_qpos, ball_dof: first qpos (quaternion [w, x, y, z]) / dof address of
            ``platform_ball``.
        slide_limited: (3,) bool, ``slide_range``: (3, 2) slide limits (m) of limited slides.
        platform, rod1: body ids of ``platform`` and ``leg1_rod``.
        actuators: actuator ids of ``leg<k>``; ``actuators_are_ctrl``: True when they are
            0, 1, 2 (``data.ctrl[:] = F`` then sets them).
        tip_sites, ball_sites, base_sites: site ids of ``leg<k>_tip``, ``platform_b<k>``,
            ``base_p<k>``.
        qpos, dof: ``{joint name: slice}`` of every named joint into ``qpos`` / ``qvel``.
        nq, nv, nsite: sizes.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        def joint(name: str) -> Any:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise ValueError(f"model has no joint named {name!r}; is it an rps3 model?")
            return jid

        def obj(kind: Any, name: str) -> int:
            oid = mujoco.mj_name2id(model, kind, name)
            if oid < 0:
                raise ValueError(f"model has no {kind.name[6:].lower()} named {name!r}")
            return oid

        hinge = [joint(f"leg{k}_hinge") for k in (1, 2, 3)]
        slide = [joint(f"leg{k}_slide") for k in (1, 2, 3)]
        ball = joint("platform_ball")
        self.hinge_qpos = model.jnt_qposadr[hinge].copy()
        self.hinge_dof = model.jnt_dofadr[hinge].copy()
        self.slide_qpos = model.jnt_qposadr[slide].copy()
        self.slide_dof = model.jnt_dofadr[slide].copy()
        self.ball_qpos = int(model.jnt_qposadr[ball])
        self.ball_dof = int(model.jnt_dofadr[ball])
        self.hinge_jnt = hinge
        self.slide_jnt = np.array(slide)
        self.slide_limited = model.jnt_limited[slide].astype(bool)
        self.slide_range = model.jnt_range[slide].copy()
        self.platform = obj(mujoco.mjtObj.mjOBJ_BODY, "platform")
        self.rod1 = obj(mujoco.mjtObj.mjOBJ_BODY, "leg1_rod")
        self.actuators = [obj(mujoco.mjtObj.mjOBJ_ACTUATOR, f"leg{k}") for k in (1, 2, 3)]
        self.actuators_are_ctrl = self.actuators == [0, 1, 2] and model.nu == 3
        self.tip_sites = [obj(mujoco.mjtObj.mjOBJ_SITE, f"leg{k}_tip") for k in (1, 2, 3)]
        self.ball_sites = [obj(mujoco.mjtObj.mjOBJ_SITE, f"platform_b{k}") for k in (1, 2, 3)]
        self.base_sites = [obj(mujoco.mjtObj.mjOBJ_SITE, f"base_p{k}") for k in (1, 2, 3)]
        self.nq, self.nv, self.nsite = int(model.nq), int(model.nv), int(model.nsite)
        self.qpos: dict[str, slice] = {}
        self.dof: dict[str, slice] = {}
        for j in range(model.njnt):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            if not name:
                continue
            kind = int(model.jnt_type[j])
            a, b = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
            self.qpos[name] = slice(a, a + _QPOS_WIDTH.get(kind, 1))
            self.dof[name] = slice(b, b + _DOF_WIDTH.get(kind, 1))

    @classmethod
    def of(cls, model: mujoco.MjModel) -> ModelIndex:
        """The index of ``model``, built on first use and cached for the model's lifetime.

        The addresses depend only on the compiled structure, which an ``MjModel`` cannot
        change; editing ``jnt_range`` of a live model is not seen by a cached index.
        """
        ix = _CACHE.get(model)
        if ix is None:
            ix = cls(model)
            _CACHE[model] = ix
        return ix

    @staticmethod
    def warnings(data: mujoco.MjData) -> np.ndarray:
        """(mjNWARNING,) copy of the warning counters of ``data`` (compare before and after a
        step: :func:`new_warnings`)."""
        return data.warning.number.copy()

    @staticmethod
    def new_warnings(before: np.ndarray, data: mujoco.MjData) -> list[str]:
        """Names of the warnings whose counter grew since ``before`` (empty: none)."""
        now = data.warning.number
        return [WARNING_NAMES[i] for i in np.flatnonzero(now > before)]
