"""The reduced 3-RPS dynamics in the independent coordinates x = (phi, theta, Zc): a thin adapter
over the physics core (:mod:`rps3_mj.model.core`), kept for its public names.

:class:`TaskModel` evaluates, for one state or a batch, the task-space terms the controllers and
plants use (``ModelTerms``: q, q', l, S, J_x, J_x' x', Mx, bx); there is no second copy of the
equations here. No input validation (hot loop): call it only on feasible states (controllers
and plants check the workspace themselves).

Units and frames as in the package README ("Conventions"). Nothing here imports MuJoCo.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.model import core
from rps3_mj.model.params import Params

__all__ = ["ModelTerms", "TaskModel"]


class ModelTerms(NamedTuple):
    """Model quantities at state(s) (x, x_dot); see :meth:`TaskModel.terms`. Batch dims lead.

    Attributes:
        q: (..., 6) pose [Xc, Yc, Zc, phi, theta, psi]; qd: (..., 6) its rates (Euler-angle
            rates).
        l: (..., 3) leg lengths (m); S: (..., 3) leg rates (m/s).
        J: (..., 3, 3) task Jacobian J_x = dl/dx; Jd_xd: (..., 3) ``J_x_dot x_dot`` (m/s^2), the
            leg accelerations at zero task acceleration.
        Mx: (..., 3, 3) task-space mass matrix ``Q^T M Q`` (Q = dq/dx); bx: (..., 3) task-space
            bias (velocity and gravity) forces: ``Mx x_ddot + bx = J_x^T F``.
    """

    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    l: NDArray[np.float64]
    S: NDArray[np.float64]
    J: NDArray[np.float64]
    Jd_xd: NDArray[np.float64]
    Mx: NDArray[np.float64]
    bx: NDArray[np.float64]


class TaskModel:
    """The reduced dynamics in the independent coordinates x = (phi, theta, Zc).

    Equivalent to eq. (36) (``M~ S' + V~ = F``) written in task space,
    ``Mx(x) x'' + bx(x, x') = J_x^T F``, with ``M~ = J_x^-T Mx J_x^-1`` and
    ``V~ = J_x^-T bx - M~ J_x_dot x'``. No input validation (hot loop).

    Args:
        params: model parameters (the plant's for a plant, the controller's for a controller),
            one ``Params`` or a batch of them (see :meth:`rps3_mj.model.core.Model.stack`).
    """

    def __init__(self, params: Params | Sequence[Params]) -> None:
        self.params = params
        self.model = core.model(params) if isinstance(params, Params) else core.Model.stack(params)

    def terms(self, x: ArrayLike, xd: ArrayLike) -> ModelTerms:
        """All model quantities at (x, x_dot); x (..., 3) [rad, rad, m], xd (..., 3)."""
        d = core.fill(self.model, x, xd, task=True, what=core.POSE | core.TASK)
        return ModelTerms(d.q, d.qd, d.l, d.S, d.Jx, d.Jd_xd, d.Mx, d.bx)

    def forward(self, x: ArrayLike, xd: ArrayLike, F: ArrayLike) -> NDArray[np.float64]:
        """Task acceleration x'' (..., 3) (rad/s^2, m/s^2) under leg forces F (..., 3) (N)."""
        return core.fill(self.model, x, xd, task=True, forces=F, what=0).xdd

    @staticmethod
    def reduced(m: ModelTerms) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(M~ (..., 3, 3) kg, V~ (..., 3) N)`` of eq. (36) from :meth:`terms`."""
        return core.reduced_from_task(m.Mx, m.bx, np.linalg.inv(m.J), m.Jd_xd)
