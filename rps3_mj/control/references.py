"""Reference trajectories for x = (phi, theta, Zc) and their feasibility over a horizon.

A reference gives x_r(t) (rad, rad, m) and its first and second time derivatives in closed
form; the dependent pose coordinates (Xc, Yc, psi) follow from the loop-closure constraints
through :func:`rps3_mj.model.kinematics.full_pose_accelerations`. :func:`check_feasible` samples the
whole horizon before any simulation starts and raises if a leg leaves its stroke or the pose
comes close to a singularity; :func:`feasibility_errors` gives its verdicts for many
(reference, parameters, extra states) cases at once (one batched core evaluation).
"""

from __future__ import annotations

import functools
import math
import os
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.errors import SingularityError, WorkspaceError
from rps3_mj.inputs import per_axis
from rps3_mj.model import checks, core
from rps3_mj.model import kinematics as kin
from rps3_mj.model.params import Params

__all__ = [
    "Feasibility",
    "ReferenceSample",
    "SinusoidalReference",
    "check_feasible",
    "feasibility_errors",
    "jacobian_condition",
]


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at some time(s).

    Attributes:
        x: (..., 3) [phi_r, theta_r (rad), Zc_r (m)]; xd: (..., 3) rates; xdd: (..., 3)
            accelerations.
    """

    x: NDArray[np.float64]
    xd: NDArray[np.float64]
    xdd: NDArray[np.float64]


def _vec3(value: ArrayLike, name: str) -> tuple[float, float, float]:
    return per_axis(value, name)


@dataclass(frozen=True)
class SinusoidalReference:
    """``x_r,k(t) = mean_k + amplitude_k sin(2 pi frequency_k t + phase_k)``, k = phi, theta, Zc.

    Attributes:
        mean: (3,) offsets (rad, rad, m).
        amplitude: (3,) amplitudes (rad, rad, m), >= 0.
        frequency: (3,) frequencies (Hz), >= 0.
        phase: (3,) phases (rad).
    """

    mean: tuple[float, float, float] = (0.0, 0.0, 0.5)
    amplitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frequency: tuple[float, float, float] = (0.0, 0.0, 0.0)
    phase: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("mean", "amplitude", "frequency", "phase"):
            object.__setattr__(
                self, name, _vec3(getattr(self, name), f"SinusoidalReference.{name}")
            )
        if min(self.amplitude) < 0.0 or min(self.frequency) < 0.0:
            raise ValueError(
                "SinusoidalReference: amplitude and frequency must be >= 0, got "
                f"{self.amplitude}, {self.frequency}"
            )

    def __call__(self, t: ArrayLike) -> ReferenceSample:
        """Reference at time(s) t (s), scalar or (...,): arrays (..., 3)."""
        ta = np.asarray(t, dtype=float)[..., None]
        w = 2.0 * math.pi * np.asarray(self.frequency)
        a = np.asarray(self.amplitude)
        arg = w * ta + np.asarray(self.phase)
        sn, cs = np.sin(arg), np.cos(arg)
        return ReferenceSample(x=np.asarray(self.mean) + a * sn, xd=a * w * cs, xdd=-a * w**2 * sn)

    def pose(
        self, t: ArrayLike, params: Params
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Full reference pose, rates and accelerations (..., 6) at time(s) t (s)."""
        r = self(t)
        return kin.full_pose_accelerations(r.x, r.xd, r.xdd, params)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {
            "type": "sinusoidal",
            "mean": list(self.mean),
            "amplitude": list(self.amplitude),
            "frequency_hz": list(self.frequency),
            "phase": list(self.phase),
        }


@dataclass(frozen=True)
class Feasibility:
    """Summary of a successful feasibility check.

    Attributes:
        t: (N,) sample times checked (s).
        l_min, l_max: shortest and longest leg length over the samples (m).
        cond_max: largest condition number of the scaled task Jacobian (see
            :func:`jacobian_condition`).
    """

    t: NDArray[np.float64]
    l_min: float
    l_max: float
    cond_max: float


def jacobian_condition(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """Condition number (...) of ``J_x diag(1/r, 1/r, 1)``: the task Jacobian with the angle
    columns per unit of ball-joint displacement ``r dphi`` (all columns in m/m; about 1.4 at
    the level home pose of the paper's manipulator)."""
    J = kin.task_jacobian(q, params)
    c: NDArray[np.float64] = np.linalg.cond(J / np.array([params.r, params.r, 1.0]))
    return c


def check_feasible(
    reference: SinusoidalReference,
    params: Params,
    duration: float,
    *,
    dt: float = 0.005,
    cond_max: float = 20.0,
    extra_states: ArrayLike | None = None,
) -> Feasibility:
    """Check the reference over [0, duration] before any simulation.

    Every sample must be inside the workspace (``kinematics.check_workspace``: above the
    base, loop closure solvable, legs within ``params.l_min``/``l_max`` if set) and the
    scaled task Jacobian must have condition number <= ``cond_max`` (away from
    singularities).

    Args:
        reference: the reference.
        params: the parameters of the manipulator that will track it.
        duration: horizon (s), > 0.
        dt: sampling step of the check (s).
        cond_max: largest accepted condition number.
        extra_states: (M, 3) further x to check (e.g. the initial state).

    Returns:
        A :class:`Feasibility` summary.

    Raises:
        ValueError: bad duration or dt.
        WorkspaceError: a sample is outside the workspace (message names the time).
        SingularityError: a sample is too close to a singularity.
    """
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration must be finite and > 0 s, got {duration!r}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and > 0 s, got {dt!r}")
    t = np.linspace(0.0, duration, int(math.ceil(duration / dt)) + 1)
    x = reference(t).x
    labels = [f"t = {ti:.3f} s" for ti in t]
    if extra_states is not None:
        ex = np.atleast_2d(np.asarray(extra_states, dtype=float))
        x = np.concatenate([x, ex], axis=0)
        labels += [f"extra state {k}" for k in range(len(ex))]
    try:
        q = kin.full_pose(x, params)
        kin.check_workspace(q, params)
    except WorkspaceError as exc:
        k = exc.index[0] if exc.index else 0
        # the index into the concatenated samples means nothing to the caller: the label does
        detail = str(exc).replace(checks.at(exc.index), "") if exc.index else str(exc)
        if k >= len(t):  # an extra state: the initial state of a simulation
            text = (
                f"the initial state x0 = {x[k].tolist()} (phi, theta in rad, Zc in m) is "
                f"outside the workspace: {detail}"
            )
        else:
            text = f"reference infeasible at {labels[k]} (x = {x[k].tolist()}): {detail}"
        raise WorkspaceError(
            text,
            quantity=exc.quantity,
            value=exc.value,
            index=exc.index,
        ) from exc
    except SingularityError as exc:
        k = exc.index[0] if exc.index else 0
        raise SingularityError(
            f"reference singular at {labels[k]}: {exc}", cond=exc.cond, index=exc.index
        ) from exc
    c = jacobian_condition(q, params)
    if np.any(~(c <= cond_max)):
        k = int(np.argmax(~(c <= cond_max)))
        raise SingularityError(
            f"reference too close to a singularity at {labels[k]} (x = {x[k].tolist()}): "
            f"condition number of the scaled task Jacobian {c[k]:.3g} > {cond_max:g}",
            cond=float(c[k]),
            index=(k,),
        )
    l = kin.leg_lengths(q, params)
    return Feasibility(t=t, l_min=float(l.min()), l_max=float(l.max()), cond_max=float(c.max()))


#: Relative margin of the batched screen's certain-pass tests (:func:`feasibility_errors`):
#: a state within this margin of a threshold is left to :func:`check_feasible` itself, so the
#: screen never passes a state the exact check would reject (round-off of the bounds is
#: ~1e-15 relative, far inside it).
_MARGIN = 1e-9


def feasibility_errors(
    cases: Sequence[tuple[SinusoidalReference, Params, ArrayLike | None]],
    duration: float,
    *,
    dt: float = 0.005,
    cond_max: float = 20.0,
    chunk: int = 16384,
) -> list[WorkspaceError | SingularityError | None]:
    """:func:`check_feasible` for many cases at once: the verdict of
    ``check_feasible(reference, params, duration, dt=dt, cond_max=cond_max,
    extra_states=extra)`` for each ``(reference, params, extra)`` of ``cases``: None where it
    passes, else the WorkspaceError / SingularityError it raises (the same exception: type,
    message and attributes).

    Every sample of every case (the reference over the horizon, then the extra states) is
    evaluated in one batched call of the physics core per ``chunk`` states, each with its
    case's parameters, and passes for certain when (with a relative margin of 1e-9 on every
    threshold) ``Zc > 0``, ``cos(phi) + cos(theta) > 0``, the ball joints on their leg planes
    (<= 1e-6 m), the legs inside their stroke, the Frobenius bounds of the condition numbers
    of J^-1 (eq. 15) and J_x below ``checks.COND_MAX`` and the Frobenius bound of the
    scaled task Jacobian ``J_x diag(1/r, 1/r, 1)`` (>= its 2-norm condition number, the one
    :func:`jacobian_condition` gives) below ``cond_max``; states whose bound is above
    ``cond_max`` get the exact 2-norm condition number. A case with a sample that does not
    pass for certain is decided by :func:`check_feasible` itself, so the verdicts and
    messages are exactly its own; the batch only makes the (usual) feasible cases cheap
    (about 0.5 us per sample instead of ~6 us).

    Args:
        cases: (reference, params, extra_states or None); extra_states (M, 3) x (rad, rad, m).
        duration: horizon (s), > 0; dt: sampling step (s); cond_max: as :func:`check_feasible`.
        chunk: states per core evaluation (memory: ~2.5 kB per state).

    Raises:
        ValueError: bad duration or dt, non-finite extra states (as :func:`check_feasible`).
    """
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration must be finite and > 0 s, got {duration!r}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and > 0 s, got {dt!r}")
    cases = list(cases)
    if not cases:
        return []
    t = np.linspace(0.0, duration, int(math.ceil(duration / dt)) + 1)
    pos, counts = _case_states(cases, t)
    case_of = np.repeat(np.arange(len(cases)), counts)
    par = np.array(core.Model.stack([p for _, p, _ in cases]).par, order="C")
    strokes = np.array(
        [
            (-math.inf if p.l_min is None else p.l_min, math.inf if p.l_max is None else p.l_max)
            for _, p, _ in cases
        ]
    )
    cmax = cond_max * (1.0 - _MARGIN)
    flag = _screen_states(pos, case_of, par, strokes, cmax, chunk)
    doubt = np.flatnonzero(flag == 2)
    if doubt.size:  # the scaled-Jacobian bound above cond_max: its exact 2-norm value
        flag[doubt] = np.where(_scaled_condition(pos[doubt], par[case_of[doubt]]) <= cmax, 1, 0)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    passed = np.logical_and.reduceat(flag == 1, starts)
    out: list[WorkspaceError | SingularityError | None] = []
    for (ref, p, extra), fine in zip(cases, passed, strict=True):
        if fine:
            out.append(None)
            continue
        try:
            check_feasible(ref, p, duration, dt=dt, cond_max=cond_max, extra_states=extra)
            out.append(None)
        except (WorkspaceError, SingularityError) as exc:
            out.append(exc)
    return out


def _case_states(
    cases: Sequence[tuple[SinusoidalReference, Params, ArrayLike | None]], t: NDArray[np.float64]
) -> tuple[NDArray[np.float64], list[int]]:
    """The (N, 3) states of every case one after the other (its reference at the times ``t``,
    evaluated once per distinct reference, then its extra states) and the count per case."""
    ref_x: dict[SinusoidalReference, NDArray[np.float64]] = {}
    blocks, counts = [], []
    for ref, _, extra in cases:
        x = ref_x.get(ref)
        if x is None:
            x = ref_x[ref] = np.asarray(ref(t).x, dtype=float)
        if extra is not None:
            x = np.concatenate([x, np.atleast_2d(np.asarray(extra, dtype=float))], axis=0)
        blocks.append(x)
        counts.append(len(x))
    return np.concatenate(blocks, axis=0), counts


def _screen_states(
    pos: NDArray[np.float64],
    case_of: NDArray[np.intp],
    par: NDArray[np.float64],
    strokes: NDArray[np.float64],
    cmax: float,
    chunk: int,
) -> NDArray[np.int8]:
    """Per state: 1 passes for certain, 2 passes but the scaled-Jacobian bound exceeds
    ``cmax``, 0 does not pass for certain; compiled (numba backend) or numpy per ``chunk``."""
    lim = checks.COND_MAX * (1.0 - _MARGIN)
    if core.active_backend() != "numba":
        return np.concatenate(
            [
                _screen_numpy(pos[s : s + chunk], case_of[s : s + chunk], par, strokes, lim, cmax)
                for s in range(0, len(pos), chunk)
            ]
        )
    flag = np.empty(len(pos), dtype=np.int8)
    # prange only where it pays: a small screen (one 10 s reference, 2,001 samples) takes
    # ~1 ms serially, while compiling the prange variant costs ~4 s of CPU on a first run
    parallel = (
        len(pos) >= core.PARALLEL_MIN
        and threading.current_thread() is threading.main_thread()
        and (os.cpu_count() or 1) > 1
    )
    _screen_kernel(parallel)(pos, case_of, par, strokes, lim, cmax, _MARGIN, flag)
    return flag


def _scaled_condition(pos: NDArray[np.float64], par: NDArray[np.float64]) -> NDArray[np.float64]:
    """The exact 2-norm condition number of ``J_x diag(1/r, 1/r, 1)`` at the states ``pos``
    (M, 3) with per-state model parameters ``par`` (M, P) (column 1 is r, m)."""
    d = core.fill(
        core.Model(params=None, shape=(len(pos),), par=par), pos, task=True, what=core.TASK
    )
    scale = np.stack([par[:, 1], par[:, 1], np.ones(len(pos))], axis=-1)
    with np.errstate(all="ignore"):
        return np.asarray(np.linalg.cond(d.Jx / scale[:, None, :]), dtype=float)


def _jx_bounds(buf: Any, j: Any, r: float) -> tuple[Any, Any]:
    """Frobenius bounds (>= the 2-norm condition numbers) of J_x and of the scaled
    ``J_x diag(1/r, 1/r, 1)`` (its inverse ``diag(r, r, 1) J_x^-1``) from column ``j`` of a
    filled (ROWS, n) buffer (an int in compiled code, ``slice(None)`` on the numpy path)."""
    nJ = nJi = nS = nSi = 0.0
    for a in range(3):
        for b in range(3):
            jv = buf[core.O_JX + 3 * a + b, j]
            ji = buf[core.O_JXI + 3 * a + b, j]
            nJ = nJ + jv * jv
            nJi = nJi + ji * ji
            js = jv / r if b < 2 else jv
            jsi = ji * r if a < 2 else ji
            nS = nS + js * js
            nSi = nSi + jsi * jsi
    return np.sqrt(nJ) * np.sqrt(nJi), np.sqrt(nS * nSi)


def _screen(
    buf: Any, j: Any, z: Any, r: float, stroke: Any, lim: float, margin: float
) -> tuple[Any, Any]:
    """(certain pass, scaled-Jacobian bound) of the states in column(s) ``j`` of ``buf``: the
    one predicate of :func:`feasibility_errors`, compiled or on the numpy path
    (:func:`rps3_mj.model.core.passes` with the 1e-6 m manifold tolerance and the J^-1 bound
    ``lim``, then the J_x bound)."""
    bound, scaled = _jx_bounds(buf, j, r)
    good = core.passes(buf, j, z, 1e-6, stroke, lim, margin) & (bound <= lim)
    return good, scaled


def _screen_numpy(
    pos: Any, case_of: Any, par: Any, strokes: Any, lim: Any, cmax: float
) -> NDArray[np.int64]:
    """The certain-pass flags of :func:`feasibility_errors` (1 pass, 0 not certain, 2 pass but
    the scaled-Jacobian bound is above cond_max) for a chunk of states, vectorized."""
    pc = par[case_of]
    d = core.fill(
        core.Model(params=None, shape=(len(pos),), par=pc),
        pos,
        task=True,
        what=core.COND | core.TASK,
    )
    st = strokes[case_of]
    with np.errstate(all="ignore"):
        good, cs = _screen(
            d.rows, slice(None), pos[:, 2], pc[:, 1], (st[:, 0], st[:, 1]), lim, _MARGIN
        )
    return np.where(good, np.where(cs <= cmax, 1, 2), 0).astype(np.int8)


def _screen_factory(digest: int) -> Callable[..., None]:
    import numba

    prange = numba.prange
    MODE_TASK, WHAT = core.MODE_TASK, core.COND | core.TASK

    def screen(  # numba-compiled: arrays typed by numba at the call
        pos: Any,
        case_of: Any,
        par: Any,
        strokes: Any,
        lim: Any,
        cmax: float,
        margin: float,
        flag: Any,
    ) -> None:
        """flag[i] for every state i, as ``_screen_numpy`` (one state at a time)."""
        if digest == 0:
            return
        n = pos.shape[0]
        nchunk = 64
        for c in prange(nchunk):
            buf = np.empty((core.ROWS, 1))
            vel = np.zeros((1, 3))
            x = np.empty((1, 3))
            lo = c * n // nchunk
            hi = (c + 1) * n // nchunk
            for i in range(lo, hi):
                ci = case_of[i]
                for k in range(3):
                    x[0, k] = pos[i, k]
                # through the module: a dispatcher as a closure value defeats numba's cache
                core.fill_kernel(par, ci, x, vel, vel, 0, MODE_TASK, WHAT, buf, 0)
                stroke = (strokes[ci, 0], strokes[ci, 1])
                good, cs = _screen(buf, 0, pos[i, 2], par[ci, 1], stroke, lim, margin)
                if not good:
                    flag[i] = 0
                elif cs <= cmax:
                    flag[i] = 1
                else:
                    flag[i] = 2

    return screen


@functools.cache
def _screen_kernel(parallel: bool) -> Callable[..., None]:
    """The compiled screen (numba; prange over the states when ``parallel``)."""
    import sys

    from rps3_mj.model import jit

    core.register_jitables()
    jit.register([_jx_bounds, _screen])
    kernel: Callable[..., None] = jit.compile_cached(
        _screen_factory, (core, sys.modules[__name__]), parallel=parallel
    )
    return kernel
