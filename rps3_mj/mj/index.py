"""Named addresses of the rps3 elements (joints, bodies, sites, actuators) in one compiled model."""

from __future__ import annotations

from typing import Any

import mujoco


__all__ = ['ModelIndex']

# ----------------------------------------------------------------------------------------------
# addressing

class ModelIndex:
    """qpos/qvel addresses and ids of the named rps3 elements in one model."""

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
        self.platform = obj(mujoco.mjtObj.mjOBJ_BODY, "platform")
        self.rod1 = obj(mujoco.mjtObj.mjOBJ_BODY, "leg1_rod")
        self.actuators = [obj(mujoco.mjtObj.mjOBJ_ACTUATOR, f"leg{k}") for k in (1, 2, 3)]
        self.tip_sites = [obj(mujoco.mjtObj.mjOBJ_SITE, f"leg{k}_tip") for k in (1, 2, 3)]
        self.ball_sites = [obj(mujoco.mjtObj.mjOBJ_SITE, f"platform_b{k}") for k in (1, 2, 3)]
        self.base_sites = [obj(mujoco.mjtObj.mjOBJ_SITE, f"base_p{k}") for k in (1, 2, 3)]
