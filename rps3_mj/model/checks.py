"""Judging states: the workspace, manifold, stroke and conditioning checks of the validated entry
points (``kinematics``, ``dynamics``), read from a filled :class:`rps3_mj.model.core.Data` so that
nothing is computed twice.

Each check raises the package's error with the offending quantity, its value and the batch
index of the first offender (``()`` for a single state); it returns None otherwise.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rps3_mj.errors import SingularityError, WorkspaceError
from rps3_mj.model import core

__all__ = ["COND_MAX", "at", "conditioning", "domain", "first", "manifold", "stroke"]

#: Default bound on the condition number of the (column-scaled) inverse Jacobian.
COND_MAX = 1e8


def first(mask: NDArray[np.bool_]) -> tuple[int, ...]:
    """Index (tuple of ints) of the first True entry."""
    return tuple(int(i) for i in np.argwhere(mask)[0])


def at(index: tuple[int, ...]) -> str:
    """`` at batch index [i, j]`` (empty for a single state)."""
    return f" at batch index {list(index)}" if index else ""


def domain(data: core.Data, x: NDArray[np.float64], name: str = "x") -> None:
    """``cos(phi) + cos(theta) > 0`` (loop closure solvable, eq. 10) and ``Zc > 0``.

    Args:
        data: filled data (DIAG).
        x: (..., 3) the independent coordinates of the states (for the message).
        name: what to call x in the message.
    """
    den = data.den
    if np.any(~(den > 0.0)):
        i = first(~(den > 0.0))
        raise WorkspaceError(
            f"cos(phi) + cos(theta) = {float(den[i]):.3g} <= 0{at(i)} ({name} = "
            f"{np.asarray(x[i]).tolist()}): the loop-closure constraints (eq. 10) have no "
            f"solution there",
            quantity="cos(phi)+cos(theta)",
            value=float(den[i]),
            index=i,
        )
    z = x[..., 2]
    if np.any(~(z > 0.0)):
        i = first(~(z > 0.0))
        raise WorkspaceError(
            f"Zc = {float(z[i]):.3g} m <= 0{at(i)}: the platform must be above the base",
            quantity="Zc",
            value=float(z[i]),
            index=i,
        )


def manifold(data: core.Data, manifold_tol: float) -> None:
    """Every ball joint within ``manifold_tol`` (m) of its leg plane ``u_i . B_i = 0``."""
    res = np.abs(data.res)
    bad = ~(res <= manifold_tol)
    if np.any(bad):
        i = first(bad)
        raise WorkspaceError(
            f"pose is off the constraint manifold: ball joint B{i[-1] + 1} is {res[i]:.3g} m "
            f"from its leg plane (> {manifold_tol:g} m){at(i[:-1])}; use full_pose(x) to "
            f"build a consistent pose",
            quantity=f"B{i[-1] + 1} plane distance",
            value=float(res[i]),
            index=i[:-1],
        )


def stroke(l: NDArray[np.float64], m: core.Model) -> None:
    """Leg lengths ``l`` (..., 3) within ``l_min``/``l_max`` of the parameter set(s), if set."""
    params = (m.params,) if m.shape == () else m.params
    for name in ("l_min", "l_max"):
        vals = [getattr(p, name) for p in params]
        if all(v is None for v in vals):
            continue
        lim = np.array([np.nan if v is None else v for v in vals]).reshape(m.shape)[..., None]
        bad = l < lim if name == "l_min" else l > lim
        if np.any(bad):
            i = first(bad)
            li = float(np.broadcast_to(lim, bad.shape)[i])
            raise WorkspaceError(
                f"leg {i[-1] + 1} length {float(l[i]):.4g} m violates {name} = {li:g} m"
                f"{at(i[:-1])}",
                quantity=f"leg{i[-1] + 1} length",
                value=float(l[i]),
                index=i[:-1],
            )


def conditioning(
    data: core.Data,
    q: NDArray[np.float64],
    cond_max: float,
    what: str = "inverse Jacobian J^-1 (eq. 15)",
) -> None:
    """The paper's J^-1 (columns scaled to a common length unit, angles times r) must have a
    2-norm condition number <= ``cond_max``.

    Fast: ``data.cond_bound`` (COND group, a Frobenius bound >= the 2-norm condition number)
    passes almost every state; only states whose bound exceeds ``cond_max`` get the exact SVD,
    so the decision is exactly that of ``np.linalg.cond``.

    Args:
        data: filled data with the COND group.
        q: (..., 6) the poses (to rebuild J^-1 of the doubtful states).
    """
    cb = data.cond_bound
    doubt = ~(cb <= cond_max)
    if not np.any(doubt):
        return
    idx = np.argwhere(doubt)
    qb = np.broadcast_to(q, data.shape + (6,))[doubt]
    width = data.model.par.shape[-1]
    par = np.broadcast_to(
        data.model.par.reshape(data.model.shape + (width,)), data.shape + (width,)
    )[doubt]
    sub = core.Model(params=None, shape=(len(qb),), par=par)
    Jinv = core.fill(sub, qb, what=core.ALL).Jinv
    scale = np.ones((len(qb), 6))
    scale[:, 3:] = par[:, 1:2]
    with np.errstate(all="ignore"):
        c = np.linalg.cond(Jinv / scale[:, None, :])
    bad = ~(c <= cond_max)
    if np.any(bad):
        k = int(np.argmax(bad))
        i = tuple(int(v) for v in idx[k])
        raise SingularityError(
            f"{what} is singular or near singular{at(i)}: condition number {float(c[k]):.3g} > "
            f"{cond_max:.3g}",
            cond=float(c[k]),
            index=i,
        )
