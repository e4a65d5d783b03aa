"""The analytic closed loop compiled with numba: each run's whole time loop in compiled code.

:func:`rps3_mj.sim.batch.simulate_batch` hands its :class:`~rps3_mj.sim.lockstep.LoopSpec` here
instead of to the general numpy loop when :func:`supports` (the numba backend, the analytic
plant, the pose sensor, every controller exactly a
:class:`~rps3_mj.control.controllers.FeedbackLinearization` or
:class:`~rps3_mj.control.controllers.SlidingModeController` with one parameter set, every
disturbance a :class:`~rps3_mj.sim.scenario.Disturbance`). Per run and control period, as the
general loop does it, in the same order of events:

1. the pose sensor reads the true x, x' (rad, rad, m; rates), plus the run's additive
   ``spec.noise`` row if given; the reference row of the run's table;
2. the control law (:func:`rps3_mj.control.controllers.law_forces`, the run's gains and
   controller-model row), the force limit (N) and the saturation count;
3. the disturbance (N) at each integration instant ``t_k + i dt`` (``spec.dist_tab``, or
   :func:`rps3_mj.sim.scenario.disturbance_values`, the one formula, evaluated per time
   slice for every run when there are too many distinct disturbances for a table), the
   recorded fields written into the run's row of ``out.rec``;
4. the plant's control period :func:`rps3_mj.sim.rk4.period` (``n_sub`` RK4 steps and the
   state check of every plant; the same function :class:`rps3_mj.sim.plants.AnalyticPlant`
   calls), the run's failure recorded as a :class:`~rps3_mj.sim.status.Status` code plus the
   values its message needs (:func:`rps3_mj.sim.status.message`).

Runs are independent: they are split over the cores in contiguous blocks, one thread per
core running the serial kernel (compiled ``nogil``: the threads run in parallel; measured as
fast as numba's ``prange``, which is kept as an option, and usable from any thread, where
numba's default threading layer must not be launched from several threads), in ~100 slices
of the time grid so that ``spec.progress`` is called as by the general loop.

The plant, the disturbance and the state check are the general loop's own code; what differs
is the control law: compiled per run (:func:`rps3_mj.control.controllers.law_forces`) here,
one batched numpy evaluation per controller group there (round-off only;
``tests/test_analytic_rollout.py`` compares the two loops).

Importing this module does not import numba (compiled on first use, cached on disk by
:func:`rps3_mj.model.jit.compile_cached`).
"""

from __future__ import annotations

import functools
import os
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from rps3_mj.control import controllers as ctl
from rps3_mj.control.controllers import FeedbackLinearization, SlidingModeController
from rps3_mj.model import core
from rps3_mj.sim import rk4, status
from rps3_mj.sim.lockstep import RECORDED, LoopOutput, LoopSpec
from rps3_mj.sim.plants import Plant, Sensor
from rps3_mj.sim.scenario import Disturbance, disturbance_values
from rps3_mj.sim.status import Failure, Status

__all__ = ["SLICES", "run", "supports"]

#: Time slices per run of the loop (progress reports between them).
SLICES = 100

# ST: the runs' rps3_mj.sim.rk4.STATE records
# columns of the per-run integers RI
(_KIND, _SW, _CFL, _POF, _REF, _DOF, _KOFF, _ACT, _CODE, _FK, _NS, _SAT, _NRI) = range(13)
# columns of the per-run floats RP: the force limit (N)
_FLIM, _NRP = 0, 1
# RI[:, _CODE]: the run's rps3_mj.sim.status.Status code; FV holds x, x', l (or F) of it


class Options(NamedTuple):
    """The loop's switches: periods, steps per period, step (s), force limited, disturbance
    mode, sensor noise."""

    n_ctrl: int
    n_sub: int
    dt: float
    limited: bool
    dist_mode: int
    has_noise: bool


class PlantArgs(NamedTuple):
    """The plant: core parameter rows (Model.kpar), flags, the runs' rk4.STATE records and
    rps3_mj.sim.status.LIMITS."""

    par: Any
    flags: int
    state: Any
    limits: Any


class LawArgs(NamedTuple):
    """The runs' control laws: controller-model rows and gains (L, 5, 3)."""

    par: Any
    gains: Any


class Tables(NamedTuple):
    """Per-run integers RI, floats RP and failure values FV (columns above)."""

    ints: Any
    floats: Any
    values: Any


class Inputs(NamedTuple):
    """Sensor noise (L, N, 2, 3), reference tables (n_ref, N, 3) x3, disturbance rows."""

    noise: Any
    rx: Any
    rxd: Any
    rxdd: Any
    dist: Any


class Outputs(NamedTuple):
    """The recorded fields (RECORDED order), which are wanted, each run's batch row."""

    rec: tuple
    want: Any
    rows: Any


# disturbance: none, or the rows dtab[RI[j, _DOF], k - RI[j, _KOFF]] (N) at t_k + i dt
_DIST_ZERO, _DIST_TABLE = 0, 1


# --------------------------------------------------------------------------------------------
# compiled helpers (numba jitables; plain Python functions otherwise, never called as such)
# --------------------------------------------------------------------------------------------
def _clip(f, lim):
    """(min(max(f, -lim), lim), changed) as np.minimum/np.maximum do it (NaN stays NaN and
    counts as changed, as ``Fc != F`` does)."""
    if f != f:
        return f, True
    fc = min(max(f, -lim), lim)
    return fc, fc != f


def _fail(RI, FV, j, k, code, a, b, c3):
    RI[j, _ACT] = 0
    RI[j, _CODE] = code
    RI[j, _FK] = k
    for c in range(3):
        FV[j, c] = a[c]
        FV[j, 3 + c] = b[c]
        FV[j, 6 + c] = c3[c]


def _run_slice(j, k0, k1, opts, plant, law, tables, inputs, outputs):
    """Samples k0..k1-1 of live run j (see the module docstring); state in ST/RI/RP/FV."""
    n_ctrl, n_sub, dt, limited, dist_mode, has_noise = opts
    ppar, pflags, ST, lims = plant
    cpar, G = law
    RI, RP, FV = tables
    noise, RX, RXD, RXDD, dtab = inputs
    recs, want, rows = outputs
    if RI[j, _ACT] == 0:
        return
    work = rk4.scratch()
    buf = work[0]
    st = np.empty((3, 3))
    cout = np.empty((6, 1, 3))
    Xm = np.empty((1, 3))
    XDm = np.empty((1, 3))
    Rr = np.empty((1, 3))
    RDr = np.empty((1, 3))
    RDDr = np.empty((1, 3))
    D = np.zeros((n_sub, 3))
    pi = RI[j, _POF]
    rs = ST[j]
    sx, sv, sl = rs["x"], rs["xd"], rs["l"]
    if k0 == 0:
        rs["det0"] = rk4.terms(ppar, pi, pflags, rs, work)
    lim = RP[j, _FLIM]
    ref = RI[j, _REF]
    row = rows[j]
    kind = RI[j, _KIND]
    sw = RI[j, _SW]
    cflags = RI[j, _CFL]
    for k in range(k0, k1):
        for c in range(3):
            Rr[0, c] = RX[ref, k, c]
            RDr[0, c] = RXD[ref, k, c]
            RDDr[0, c] = RXDD[ref, k, c]
            if has_noise:
                Xm[0, c] = sx[c] + noise[j, k, 0, c]
                XDm[0, c] = sv[c] + noise[j, k, 1, c]
            else:
                Xm[0, c] = sx[c]
                XDm[0, c] = sv[c]
        ctl.law_forces(kind, sw, G, j, cpar, j, cflags, Xm, XDm, Rr, RDr, RDDr, 0, st, buf, cout, 0)
        F0, F1, F2 = cout[5, 0, 0], cout[5, 0, 1], cout[5, 0, 2]
        if limited:
            F0, s0 = _clip(F0, lim)
            F1, s1 = _clip(F1, lim)
            F2, s2 = _clip(F2, lim)
            if s0 or s1 or s2:
                RI[j, _SAT] += 1
        Fc = (F0, F1, F2)
        if dist_mode == _DIST_TABLE:
            di, kk = RI[j, _DOF], k - RI[j, _KOFF]
            for i in range(n_sub):
                for c in range(3):
                    D[i, c] = dtab[di, kk, i, c]
        # record sample k
        for c in range(3):
            x_c = sx[c]
            xd_c = sv[c]
            if want[0]:
                recs[0][row, k, c] = x_c
            if want[1]:
                recs[1][row, k, c] = xd_c
            if want[2]:
                recs[2][row, k, c] = Rr[0, c]
            if want[3]:
                recs[3][row, k, c] = RDr[0, c]
            if want[4]:
                recs[4][row, k, c] = x_c - Rr[0, c]
            if want[5]:
                recs[5][row, k, c] = xd_c - RDr[0, c]
            if want[6]:
                recs[6][row, k, c] = Fc[c]
            if want[7]:
                recs[7][row, k, c] = D[0, c]
            if want[8]:
                recs[8][row, k, c] = cout[2, 0, c]
            if want[9]:
                recs[9][row, k, c] = cout[3, 0, c]
            if want[10]:
                recs[10][row, k, c] = cout[4, 0, c]
            if want[11]:
                recs[11][row, k, c] = sl[c]
        RI[j, _NS] = k + 1
        if not (np.isfinite(F0) and np.isfinite(F1) and np.isfinite(F2)):
            _fail(RI, FV, j, k, 2, Fc, Fc, Fc)  # Status.FORCE_NONFINITE
            return
        if k == n_ctrl:
            return
        # one control period of the plant: rps3_mj.sim.rk4.period (AnalyticPlant's own)
        code = rk4.period((ppar, pi, pflags), rs, Fc, D, dt, lims[j], work)
        if code != 0:
            _fail(RI, FV, j, k, code, sx, sv, sl)
            return


def _factory(digest):
    import numba

    prange = numba.prange

    def rollout(j0, j1, k0, k1, opts, plant, law, tables, inputs, outputs):
        """Samples k0..k1-1 of the live runs j0..j1-1 (prange when compiled parallel)."""
        if digest == 0:
            return
        for jj in prange(j1 - j0):
            j = j0 + np.int64(jj)
            _run_slice(j, k0, k1, opts, plant, law, tables, inputs, outputs)

    return rollout


_JITABLE = [_clip, _fail, _run_slice]


@functools.cache
def _kernel(parallel: bool) -> Any:
    """The compiled loop (numba, cached on disk; prange over runs when ``parallel``)."""
    from numba.extending import register_jitable

    from rps3_mj.model import jit

    ctl.register_jitables()
    rk4.register_jitables()
    for fn in _JITABLE:
        # small helpers inlined into the loop (numba IR): no call and array refcounting
        register_jitable(inline="always")(fn) if fn is not _run_slice else register_jitable(fn)
    return jit.compile_cached(
        _factory, (core, ctl, status, rk4, sys.modules[__name__]), parallel=parallel
    )


# --------------------------------------------------------------------------------------------
# Python side
# --------------------------------------------------------------------------------------------
def supports(spec: LoopSpec) -> bool:
    """True when the compiled loop can run ``spec`` (numba backend, analytic plant, pose
    sensor, every controller exactly FL or SMC with one parameter set and one gain row, every
    disturbance a :class:`~rps3_mj.sim.scenario.Disturbance`)."""
    if (
        core.active_backend() != "numba"
        or spec.plant is not Plant.ANALYTIC
        or spec.sensor is not Sensor.POSE
    ):
        return False
    for c in spec.controllers:
        if type(c) not in (FeedbackLinearization, SlidingModeController):
            return False
        if c.kernel_args()[2].shape[0] != 1 or c.kernel_args()[3].shape != ():
            return False
    return all(isinstance(d, Disturbance) for d in spec.disturbances)


def run(spec: LoopSpec, out: LoopOutput, *, mode: str | None = None) -> None:
    """Run ``spec`` (``supports(spec)`` must hold) and write ``out`` as the general loop does.

    Args:
        spec, out: as for :func:`rps3_mj.sim.batch.simulate_batch`'s loops.
        mode: ``"threads"`` (the default for more than one run: the serial kernel on one
            thread per core, over contiguous blocks of runs; it releases the GIL, works from
            any thread and needs one compiled kernel only), ``"prange"`` (numba's prange, a
            second compiled kernel; from the main thread only, else serial) or
            ``"serial"``.
    """
    L, n_ctrl, n_sub = spec.size, spec.n_ctrl, spec.n_sub
    n = n_ctrl + 1
    plist = list(spec.params)
    pmodel = core.model(plist[0]) if all(p == plist[0] for p in plist) else core.Model.stack(plist)
    ppar = np.array(pmodel.kpar, order="C")
    pflags = core.LEGS if pmodel.has_legs else 0
    RI = np.zeros((L, _NRI), dtype=np.int64)
    RP = np.zeros((L, _NRP))
    ST = np.zeros(L, dtype=rk4.STATE)
    FV = np.full((L, 9), np.nan)
    lims = status.limits(plist)
    cpar = np.empty((L, ppar.shape[1]))
    G = np.empty((L, 5, 3))
    flags = ctl.law_flags(list(spec.controllers))
    for j, c in enumerate(spec.controllers):
        kind, sw, g, m = c.kernel_args()
        RI[j, _KIND], RI[j, _SW] = kind, sw
        RI[j, _CFL] = flags[j]
        G[j] = g[0]
        cpar[j] = m.kpar[0]
    RI[:, _POF] = 0 if ppar.shape[0] == 1 else np.arange(L)
    RI[:, _REF] = spec.ref_of
    RI[:, _ACT] = 1
    RP[:, _FLIM] = spec.force_limit
    ST["x"] = spec.x0
    ST["xd"] = spec.xd0
    limited = bool(np.isfinite(spec.force_limit).any())
    if spec.dist_zero:
        dist_mode, dtab = _DIST_ZERO, np.zeros((1, 1, 1, 3))
    elif spec.dist_tab is not None:
        dist_mode, dtab = _DIST_TABLE, np.ascontiguousarray(spec.dist_tab, dtype=float)
        RI[:, _DOF] = spec.dist_of
    else:  # many distinct disturbances: every run's rows, evaluated per slice
        dist_mode, dtab = _DIST_TABLE, np.zeros((L, max(1, n_ctrl // SLICES), spec.n_sub, 3))
        RI[:, _DOF] = np.arange(L)
    per_slice = dist_mode == _DIST_TABLE and spec.dist_tab is None
    sub_t = np.arange(spec.n_sub) * spec.dt
    has_noise = spec.noise is not None
    noise = np.ascontiguousarray(spec.noise, dtype=float) if has_noise else np.zeros((1, 1, 2, 3))
    RX, RXD, RXDD = (
        np.ascontiguousarray(np.stack([getattr(r, a) for r in spec.ref_tab]), dtype=float)
        for a in ("x", "xd", "xdd")
    )
    dummy = np.zeros((1, 1, 3))
    recs = tuple(out.rec.get(name, dummy) for name in RECORDED)
    for a in recs:
        if not (a.flags.c_contiguous and a.flags.writeable and a.dtype == np.float64):
            raise ValueError("LoopOutput.rec arrays must be writable C-contiguous float64")
    want = np.array([name in out.rec for name in RECORDED], dtype=np.int64)
    rows = np.ascontiguousarray(spec.run, dtype=np.int64)
    if mode is None:
        mode = "threads" if L > 1 and (os.cpu_count() or 1) > 1 else "serial"
    if mode == "prange" and threading.current_thread() is not threading.main_thread():
        mode = "serial"  # numba's default threading layer: never from several threads
    kernel = _kernel(mode == "prange")
    nthreads = min(L, os.cpu_count() or 1) if mode == "threads" else 1
    bounds = [(L * i // nthreads, L * (i + 1) // nthreads) for i in range(nthreads)]
    report_every = max(1, n_ctrl // SLICES)
    progress = spec.progress
    args = (
        Options(n_ctrl, n_sub, float(spec.dt), limited, dist_mode, has_noise),
        PlantArgs(ppar, pflags, ST, lims),
        LawArgs(cpar, G),
        Tables(RI, RP, FV),
        Inputs(noise, RX, RXD, RXDD, dtab),
        Outputs(recs, want, rows),
    )
    pool = ThreadPoolExecutor(nthreads) if nthreads > 1 else None
    try:
        k0 = 0
        while k0 < n:
            k1 = min(n, k0 + report_every)
            if per_slice:
                t = (np.arange(k0, k1) * spec.control_dt)[:, None] + sub_t
                dtab[:, : k1 - k0] = disturbance_values(spec.disturbances, t)
                RI[:, _KOFF] = k0
            if pool is None:
                kernel(0, L, k0, k1, *args)
            else:
                list(pool.map(lambda b, k0=k0, k1=k1: kernel(b[0], b[1], k0, k1, *args), bounds))
            if progress is not None and k1 - 1 < n_ctrl and k1 % report_every == 0:
                progress(k1 * spec.control_dt, float(spec.duration))
            k0 = k1
            if not RI[:, _ACT].any():
                break
    finally:
        if pool is not None:
            pool.shutdown()
    _write(spec, out, RI, FV)


def _write(spec: LoopSpec, out: LoopOutput, RI: NDArray[np.int64], FV: NDArray) -> None:
    """Samples, saturation counts and the failures (messages as the general loop's)."""
    rows = spec.run
    out.samples[rows] = RI[:, _NS]
    out.saturated[rows] += RI[:, _SAT]
    for j in np.flatnonzero(RI[:, _ACT] == 0):
        x, xd, l = FV[j, :3], FV[j, 3:6], FV[j, 6:]
        failure = Failure(Status(int(RI[j, _CODE])), x=x, xd=xd, l=l, F=x)
        out.fail(
            spec,
            int(j),
            int(RI[j, _FK]) * spec.control_dt,
            status.message(failure, spec.params[int(j)]),
        )
