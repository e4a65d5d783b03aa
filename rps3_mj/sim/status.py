"""How a closed-loop run ends: one table of outcomes, one message template each, and the one
state check every plant and loop applies.

:class:`Status` enumerates the outcomes (as MuJoCo's ``minimize.py`` does with ``Status`` and
``_STATUS_MESSAGE``); :data:`MESSAGE` gives each its message template, filled by
:func:`message` from the values a loop kept at the failure (:class:`Failure`). The compiled
loops return the integer code, the Python loop the same members.

:func:`state_status` is the physical check of a state after each control period, written
once (a numba jitable, plain Python on the numpy path) and called by the analytic and the
MuJoCo plant, compiled or not, in this order:

1. finite state (x, x' (rad, rad, m and rates));
2. the workspace: ``Zc > 0`` and ``cos(phi) + cos(theta) > 0`` (loop closure solvable, eq. 10);
3. the stroke ``l_min <= l_i <= l_max`` of the plant's :class:`~rps3_mj.model.params.Params`
   (where set);
4. a physical bound on the legs, ``l_i < LEG_BOUND (R + r)`` (:func:`limits`): a state no
   real 3-RPS reaches (a run pushed to legs of tens of metres is reported, never "ok");
5. no singularity crossed: det J_x (J_x = dl/dx at the state) keeps the sign it had at x0;
6. the loop-closure gap (the largest distance between a leg tip and its ball joint; 0 on
   the analytic plant, whose loops are closed by construction) below ``GAP_MAX``.

Importing this module imports neither numba nor MuJoCo.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rps3_mj.model.params import Params

__all__ = [
    "GAP_MAX",
    "LEG_BOUND",
    "LIMITS",
    "MESSAGE",
    "Failure",
    "Status",
    "limits",
    "message",
    "state_status",
    "state_statuses",
    "task_status",
]


class Status(enum.IntEnum):
    """The outcome of a run (or of a block of control periods of a compiled loop)."""

    RUNNING = 0  #: the block ran to its end; the run goes on
    DONE = 1  #: the run reached its last sample
    FORCE_NONFINITE = 2
    CONTROLLER_FAILED = 3
    ESTIMATOR_FAILED = 4
    STATE_NONFINITE = 5
    WORKSPACE = 6
    STROKE_LOW = 7
    STROKE_HIGH = 8
    LEG_BOUND = 9
    SINGULARITY = 10
    LOOP_GAP = 11
    MODEL_FAILED = 12
    MUJOCO_WARNING = 13
    MUJOCO_RESET = 14
    SLIDE_RANGE = 15


# the codes as plain ints for compiled code (numba freezes module globals)
_STATE_NONFINITE = int(Status.STATE_NONFINITE)
_WORKSPACE = int(Status.WORKSPACE)
_STROKE_LOW = int(Status.STROKE_LOW)
_STROKE_HIGH = int(Status.STROKE_HIGH)
_LEG_BOUND = int(Status.LEG_BOUND)
_SINGULARITY = int(Status.SINGULARITY)
_LOOP_GAP = int(Status.LOOP_GAP)

#: The message of each failed outcome (``str.format`` fields: ``x``, ``xd``, ``l``, ``F``
#: lists; ``l_min``, ``l_max``, ``l_bound``, ``gap``, ``gap_max`` floats (m); ``error``,
#: ``names`` strings).
MESSAGE: dict[Status, str] = {
    Status.FORCE_NONFINITE: "controller returned non-finite forces {F}",
    Status.CONTROLLER_FAILED: "controller failed: {error}",
    Status.ESTIMATOR_FAILED: "{error}",
    Status.STATE_NONFINITE: "non-finite state x = {x}, x_dot = {xd}",
    Status.WORKSPACE: "platform left the workspace: x = {x}",
    Status.STROKE_LOW: "leg below its stroke: l = {l} < l_min = {l_min} m",
    Status.STROKE_HIGH: "leg beyond its stroke: l = {l} > l_max = {l_max} m",
    Status.LEG_BOUND: (
        "legs beyond any real 3-RPS of this geometry: l = {l} > {l_bound:.3g} m (LEG_BOUND (R + r))"
    ),
    Status.SINGULARITY: "crossed a singularity (det J_x changed sign) at x = {x}",
    Status.LOOP_GAP: "loop closure opened: gap {gap:.3g} m > {gap_max:.3g} m",
    Status.MODEL_FAILED: "analytic model failed: Singular matrix",
    Status.MUJOCO_WARNING: "MuJoCo warning: {names}",
    Status.MUJOCO_RESET: "MuJoCo reset the simulation (bad qacc/qpos/qvel)",
    Status.SLIDE_RANGE: "leg reached its slide range: l = {l}",
}

#: Largest leg length (per unit R + r) of a state a real 3-RPS can be in: 10 (R + r) is 7 m
#: for the paper's manipulator, about 14x its home leg length (0.51 m at Zc = 0.5 m); no
#: simulated run of the project comes near it (legs stay within 0.4-0.7 m).
LEG_BOUND = 10.0
#: Largest loop-closure gap (m) of a live MuJoCo run: 1 mm, ~1e6 x the gap the shipped model
#: holds in closed loop (~1e-9 m, docs/model_vs_mujoco/report.md section 4): beyond it the
#: soft loop constraints have let go and the run is no 3-RPS any more.
GAP_MAX = 1e-3

#: Per-run limits of :func:`state_status` (m): stroke, physical leg bound, loop gap.
LIMITS = np.dtype([("l_min", "f8"), ("l_max", "f8"), ("l_bound", "f8"), ("gap_max", "f8")])


def limits(params: Sequence[Params]) -> NDArray[np.void]:
    """(B,) :data:`LIMITS` records of the plants' parameter sets (unset stroke: +-inf)."""
    out = np.zeros(len(params), dtype=LIMITS)
    out["l_min"] = [-math.inf if p.l_min is None else p.l_min for p in params]
    out["l_max"] = [math.inf if p.l_max is None else p.l_max for p in params]
    out["l_bound"] = [LEG_BOUND * (p.R + p.r) for p in params]
    out["gap_max"] = GAP_MAX
    return out


# --------------------------------------------------------------------------------------------
# the check (numba jitables; plain Python on the numpy path)
# --------------------------------------------------------------------------------------------
def _sign(v):
    """np.sign of a float (NaN for NaN)."""
    if v > 0.0:
        return 1.0
    if v < 0.0:
        return -1.0
    if v == 0.0:
        return 0.0
    return np.nan


def task_status(x, xd):
    """Steps 1-2 of the check for x, x' (3 values each): a :class:`Status` code."""
    for c in range(3):
        if not (math.isfinite(x[c]) and math.isfinite(xd[c])):
            return _STATE_NONFINITE
    if not (x[2] > 0.0 and math.cos(x[0]) + math.cos(x[1]) > 0.0):
        return _WORKSPACE
    return 0


def state_status(x, xd, l, det, det0, gap, lim):
    """The state check (module docstring) of one run: x, x', l (3 values each: rad, rad, m,
    rates; leg lengths m), det J_x now and at x0, the loop gap (m) and the run's
    :data:`LIMITS` record. Returns 0 (RUNNING) or the :class:`Status` code of the first
    failed condition."""
    code = task_status(x, xd)
    if code != 0:
        return code
    for c in range(3):
        if not (l[c] >= lim["l_min"]):
            return _STROKE_LOW  # NaN fails here
    for c in range(3):
        if not (l[c] <= lim["l_max"]):
            return _STROKE_HIGH
    for c in range(3):
        if not (l[c] < lim["l_bound"]):
            return _LEG_BOUND
    if _sign(det) != _sign(det0):  # NaN != anything: fails
        return _SINGULARITY
    if not (gap <= lim["gap_max"]):
        return _LOOP_GAP
    return 0


def _statuses_loop(x, xd, l, det, det0, gap, lim, full, out):
    for j in range(x.shape[0]):
        if full:
            out[j] = state_status(x[j], xd[j], l[j], det[j], det0[j], gap[j], lim[j])
        else:
            out[j] = task_status(x[j], xd[j])


def _statuses_factory(digest):
    def statuses(x, xd, l, det, det0, gap, lim, full, out):
        if digest == 0:
            return
        _statuses_loop(x, xd, l, det, det0, gap, lim, full, out)

    return statuses


_JITABLE: list[Callable[..., Any]] = [_sign, task_status, state_status, _statuses_loop]


def register_jitables() -> None:
    """Make the check callable from compiled kernels (numba ``register_jitable``)."""
    from rps3_mj.model import jit

    jit.register(_JITABLE, llvm_inline=True)


_compiled: list[Any] = []


def _kernel() -> Any:
    if not _compiled:
        import sys

        from rps3_mj.model import jit

        register_jitables()
        _compiled.append(jit.compile_cached(_statuses_factory, (sys.modules[__name__],)))
    return _compiled[0]


def state_statuses(
    x: NDArray,
    xd: NDArray,
    l: NDArray | None = None,
    det: NDArray | None = None,
    det0: NDArray | None = None,
    gap: NDArray | None = None,
    lim: NDArray[np.void] | None = None,
) -> NDArray[np.int64]:
    """:func:`state_status` of n runs at once ((n, 3) x, x', l; (n,) det, det0, gap; (n,)
    :data:`LIMITS`): (n,) codes; with x, x' alone, :func:`task_status` (steps 1-2). Compiled
    on the numba backend, the same function in plain Python otherwise."""
    from rps3_mj.model import core

    n = x.shape[0]
    full = l is not None
    if not full:
        l, det, det0, gap, lim = np.zeros((n, 3)), *np.zeros((3, n)), np.zeros(n, dtype=LIMITS)
    out = np.zeros(n, dtype=np.int64)
    args = tuple(np.ascontiguousarray(a, dtype=float) for a in (x, xd, l, det, det0, gap))
    if core.active_backend() == "numba":
        _kernel()(*args, np.ascontiguousarray(lim), full, out)
    else:
        _statuses_loop(*args, lim, full, out)  # type: ignore[call-arg]
    return out


# --------------------------------------------------------------------------------------------
# the message
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Failure:
    """What a loop keeps of a failed run to write its message.

    Attributes:
        status: the :class:`Status`.
        x, xd: (3,) the state the check saw (rad, rad, m; rates), or None.
        l: (3,) leg lengths (m) or None; F: (3,) forces (N) or None.
        gap: loop-closure gap (m); error, names: the exception text / MuJoCo warning names.
    """

    status: Status
    x: Any = None
    xd: Any = None
    l: Any = None
    F: Any = None
    gap: float = math.nan
    error: str = ""
    names: str = ""


def _as_list(v: Any) -> Any:
    return None if v is None else np.asarray(v, dtype=float).tolist()


def message(failure: Failure, params: Params) -> str:
    """The message of ``failure`` of a run of the plant ``params`` (:data:`MESSAGE`)."""
    p = params
    return MESSAGE[Status(failure.status)].format(
        x=_as_list(failure.x),
        xd=_as_list(failure.xd),
        l=_as_list(failure.l),
        F=_as_list(failure.F),
        l_min=p.l_min,
        l_max=p.l_max,
        l_bound=LEG_BOUND * (p.R + p.r),
        gap=failure.gap,
        gap_max=GAP_MAX,
        error=failure.error,
        names=failure.names,
    )
