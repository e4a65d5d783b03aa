"""The analytic plant behind the one control period, and its driver.

:func:`rps3_mj.sim.batch.simulate_batch` hands its :class:`~rps3_mj.sim.lockstep.LoopSpec` here
instead of to the general loop when :func:`supports` (the numba backend, the analytic plant,
the pose sensor, every controller a compiled law: :func:`rps3_mj.sim.period.compiled_law`,
every disturbance a :class:`~rps3_mj.sim.scenario.Disturbance`).

The control period itself is :mod:`rps3_mj.sim.period` (written once for both plants); this
module gives it the analytic plant: the runs' :data:`rps3_mj.sim.rk4.STATE` records and the
four plant functions, whose ``advance`` is :func:`rps3_mj.sim.rk4.period` (``n_sub`` RK4 steps
and the state check of every plant; the function :class:`rps3_mj.sim.plants.AnalyticPlant` of
the general loop calls too).

Runs are independent: they are split over the cores in contiguous blocks, one thread per
core running the kernel (compiled ``nogil``: the threads run in parallel, from any thread),
in ~100 slices of the time grid so that ``spec.progress`` is called as by the general loop.
The runs are grouped by law function, one kernel each (the built-in controllers share one).

Importing this module does not import numba (compiled on first use, cached on disk by
:func:`rps3_mj.model.jit.compile_cached`).
"""

from __future__ import annotations

import math
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from rps3_mj.model import core
from rps3_mj.sim import period, rk4, status
from rps3_mj.sim.lockstep import LoopOutput, LoopSpec
from rps3_mj.sim.plants import Plant, Sensor
from rps3_mj.sim.scenario import Disturbance
from rps3_mj.sim.status import Failure, Status

__all__ = ["SLICES", "AnalyticRuns", "plant", "run", "supports"]

#: Time slices per run of the loop (progress reports between them).
SLICES = 100

_DONE = int(Status.DONE)
_RUNNING = int(Status.RUNNING)


class AnalyticRuns(NamedTuple):
    """The analytic plant of the live runs, as the period's kernel sees it: core parameter
    rows (n_p, P) (``Model.kpar``), each run's row ``pof`` (L,), the core flags, the runs'
    :data:`rps3_mj.sim.rk4.STATE` records (L,), their :data:`rps3_mj.sim.status.LIMITS`
    (L,), the plant step (s) and one thread's scratch (:func:`rps3_mj.sim.rk4.scratch`)."""

    par: Any
    pof: Any
    flags: int
    state: Any
    limits: Any
    dt: float
    work: tuple


# --------------------------------------------------------------------------------------------
# the plant's four functions (numba jitables; see rps3_mj.sim.period)
# --------------------------------------------------------------------------------------------
def _read(plant, j, k, true):
    """x, x', l, S of run j (its STATE record); at k = 0 the terms of x0 and det J_x(x0)."""
    rs = plant.state[j]
    if k == 0:
        rs["det0"] = rk4.terms(plant.par, plant.pof[j], plant.flags, rs, plant.work)
    sx, sv, sl, sS = rs["x"], rs["xd"], rs["l"], rs["S"]
    for c in range(3):
        true[0, c] = sx[c]
        true[1, c] = sv[c]
        true[2, c] = sl[c]
        true[3, c] = sS[c]


def _start(plant, j, F):
    """The actuators' forces start at the first command (used with a lag only)."""
    sa = plant.state[j]["act"]
    for c in range(3):
        sa[c] = F[c]


def _advance(plant, j, U, D, values):
    """The plant's control period (:func:`rps3_mj.sim.rk4.period`, AnalyticPlant's own)."""
    rs = plant.state[j]
    code = rk4.period(
        (plant.par, plant.pof[j], plant.flags), rs, U, D, plant.dt, plant.limits[j], plant.work
    )
    if code != _RUNNING:
        sx, sv, sl = rs["x"], rs["xd"], rs["l"]
        for c in range(3):
            values[c] = sx[c]
            values[3 + c] = sv[c]
            values[6 + c] = sl[c]
    return code


def _finish(plant, j):
    return _DONE


def _gap(plant, j):
    """The loops are closed by construction: no gap to measure (NaN, as recorded)."""
    return math.nan


_JITABLE: list[Any] = [_read, _start, _advance, _finish, _gap]


def plant() -> period.Plant:
    """The analytic plant's functions for :func:`rps3_mj.sim.period.kernel` (registers them
    with numba)."""
    from rps3_mj.model import jit

    rk4.register_jitables()
    jit.register(_JITABLE, llvm_inline=True)
    return _PLANT


_PLANT = period.Plant(_read, _start, _advance, _finish, _gap, (rk4, sys.modules[__name__]))


# --------------------------------------------------------------------------------------------
# Python side
# --------------------------------------------------------------------------------------------
def supports(spec: LoopSpec) -> bool:
    """True when the compiled loop can run ``spec`` (numba backend, analytic plant, pose
    sensor, every controller a compiled law (:func:`rps3_mj.sim.period.compiled_law`), every disturbance a
    :class:`~rps3_mj.sim.scenario.Disturbance`)."""
    if (
        core.active_backend() != "numba"
        or spec.plant is not Plant.ANALYTIC
        or spec.sensor is not Sensor.POSE
    ):
        return False
    if not all(period.compiled_law(c) for c in spec.controllers):
        return False
    return all(isinstance(d, Disturbance) for d in spec.disturbances)


def _groups(spec: LoopSpec) -> list[tuple[Any, NDArray[np.int64]]]:
    """The live runs grouped by law function: ``[(function, runs)]`` (one kernel each)."""
    groups: dict[Any, list[int]] = {}
    for j, c in enumerate(spec.controllers):
        groups.setdefault(c.law_spec().function, []).append(j)
    return [(fn, np.array(js, dtype=np.int64)) for fn, js in groups.items()]


def run(spec: LoopSpec, out: LoopOutput, *, mode: str | None = None) -> None:
    """Run ``spec`` (``supports(spec)`` must hold) and write ``out`` as the general loop does.

    Args:
        spec, out: as for :func:`rps3_mj.sim.batch.simulate_batch`'s loops.
        mode: ``"threads"`` (the default for more than one run: the kernel on one thread per
            core over contiguous blocks of runs; it releases the GIL) or ``"serial"``.
    """
    L, n_ctrl = spec.size, spec.n_ctrl
    n = n_ctrl + 1
    plist = list(spec.params)
    pmodel = core.model(plist[0]) if all(p == plist[0] for p in plist) else core.Model.stack(plist)
    ppar = np.array(pmodel.kpar, order="C")
    pof = np.zeros(L, dtype=np.int64) if ppar.shape[0] == 1 else np.arange(L, dtype=np.int64)
    ST = np.zeros(L, dtype=rk4.STATE)
    ST["x"] = spec.x0
    ST["xd"] = spec.xd0
    ST["tau"] = 0.0 if spec.actuator_tau is None else spec.actuator_tau
    lims = status.limits(plist)
    report_every = max(1, n_ctrl // SLICES)
    grid, laws, act, inp, outs, per_slice = period.setup(spec, out, report_every)
    the_plant = plant()
    kernels = [(period.kernel(fn, the_plant), js) for fn, js in _groups(spec)]
    if mode is None:
        mode = "threads" if L > 1 and (os.cpu_count() or 1) > 1 else "serial"
    nthreads = min(L, os.cpu_count() or 1) if mode == "threads" else 1

    def plant_of() -> AnalyticRuns:
        return AnalyticRuns(
            ppar, pof, core.LEGS if pmodel.has_legs else 0, ST, lims, float(spec.dt), rk4.scratch()
        )

    plants = [plant_of() for _ in range(nthreads)]
    # thread i runs a contiguous chunk of each group's runs, with its own plant scratch
    work: list[list[tuple[Any, NDArray[np.int64]]]] = [[] for _ in range(nthreads)]
    for kern, js in kernels:
        for i, chunk in enumerate(np.array_split(js, nthreads)):
            if chunk.size:
                work[i].append((kern, chunk))

    def go(i: int, k0: int, k1: int) -> None:
        for kern, chunk in work[i]:
            # runs of a chunk are contiguous within their group, not in the batch: one call
            # per contiguous stretch
            starts = np.flatnonzero(np.diff(chunk, prepend=chunk[0] - 2) != 1)
            ends = np.append(starts[1:], chunk.size)
            for a, b in zip(starts, ends, strict=True):
                j0, j1 = int(chunk[a]), int(chunk[b - 1]) + 1
                kern(j0, j1, k0, k1, grid, plants[i], laws, act, inp, outs)

    progress = spec.progress
    pool = ThreadPoolExecutor(nthreads) if nthreads > 1 else None
    try:
        k0 = 0
        while k0 < n:
            k1 = min(n, k0 + report_every)
            if per_slice:
                period.fill_disturbance(spec, inp, np.arange(L), k0, k1)
            if pool is None:
                go(0, k0, k1)
            else:
                list(pool.map(lambda i, k0=k0, k1=k1: go(i, k0, k1), range(nthreads)))
            if progress is not None and k1 - 1 < n_ctrl and k1 % report_every == 0:
                progress(k1 * spec.control_dt, float(spec.duration))
            k0 = k1
            if not outs.ints[:, 0].any():
                break
    finally:
        if pool is not None:
            pool.shutdown()
    _write(spec, out, outs)


def _write(spec: LoopSpec, out: LoopOutput, outs: period.Recording) -> None:
    """Samples, saturation counts and the failures (messages as the general loop's)."""
    rows = spec.run
    out.samples[rows] = outs.ints[:, period.INTS.index("samples")]
    out.saturated[rows] += outs.ints[:, period.INTS.index("saturated")]
    for j, code, k, v in period.failures(outs):
        failure = Failure(code, x=v[:3], xd=v[3:6], l=v[6:9], F=v[9:12])
        out.fail(spec, j, k * spec.control_dt, status.message(failure, spec.params[j]))
