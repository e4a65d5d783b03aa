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
3. the disturbance (N) at each integration instant ``t_k + i dt`` (``spec.dist_tab``, or the
   formula of :func:`rps3_mj.sim.scenario.disturbance_values` from per-run arrays), the
   recorded fields written into the run's row of ``out.rec``;
4. ``n_sub`` RK4 steps exactly as :class:`rps3_mj.sim.plants.AnalyticPlant` takes them (first
   stage from the terms of the period's start state, the others through the physics core's
   forward dynamics :func:`rps3_mj.model.core.fill_kernel` with the plant's own parameter row),
   then the state check of every plant (:func:`rps3_mj.sim.status.state_status`; its first
   two conditions, finite and inside the workspace, also after every RK4 step: the forward
   model's domain), the run's failure recorded as a :class:`~rps3_mj.sim.status.Status`
   code plus the values its message needs (:func:`rps3_mj.sim.status.message`).

Runs are independent: they are split over the cores in contiguous blocks, one thread per
core running the serial kernel (compiled ``nogil``: the threads run in parallel; measured as
fast as numba's ``prange``, which is kept as an option, and usable from any thread, where
numba's default threading layer must not be launched from several threads), in ~100 slices
of the time grid so that ``spec.progress`` is called as by the general loop.

Differences from the general loop are round-off only: the first RK4 stage solves
``Mx x'' = J_x^T u - bx`` by a 3x3 elimination with partial pivoting instead of LAPACK's (whose
FMA kernels round differently), and the disturbance formula uses the compiled ``sin`` (when
``spec.dist_tab`` is None); ``tests/test_analytic_rollout.py`` compares the two loops. A
singular task-space mass matrix (an exact zero pivot) fails its own run only ("analytic model
failed: Singular matrix"), where the batched LAPACK call of the general loop fails every run.

Importing this module does not import numba (compiled on first use, cached on disk by
:func:`rps3_mj.model.jit.compile_cached`).
"""

from __future__ import annotations

import functools
import math
import os
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rps3_mj.control import controllers as ctl
from rps3_mj.control.controllers import FeedbackLinearization, SlidingModeController
from rps3_mj.model import core
from rps3_mj.sim import status
from rps3_mj.sim.lockstep import LoopOutput, LoopSpec
from rps3_mj.sim.plants import Plant, Sensor
from rps3_mj.sim.scenario import Disturbance
from rps3_mj.sim.status import Failure, Status

__all__ = ["RECORDED", "SLICES", "run", "supports"]

#: The fields the compiled loop writes, in the order of its record tuple (``loop_violation``
#: is NaN for the analytic plant: the rows are left as allocated).
RECORDED = (
    "x",
    "xd",
    "x_ref",
    "xd_ref",
    "e",
    "e_dot",
    "F",
    "disturbance",
    "s",
    "xdd_star",
    "S_dot_star",
    "l",
)
#: Time slices per run of the loop (progress reports between them).
SLICES = 100

# columns of the per-run state ST: x, x', l, S, J_x (row-major), Mx, bx
_X, _XD, _LL, _SS, _JJ, _MM, _BB, _NST = 0, 3, 6, 9, 12, 21, 30, 33
# columns of the per-run integers RI
(_KIND, _SW, _CFL, _POF, _REF, _DOF, _DKIND, _ACT, _CODE, _FK, _NS, _SAT, _NRI) = range(13)
# columns of the per-run floats RP: force limit, disturbance, det J_x at x0
_FLIM, _DAMP, _DFRQ, _DON, _DCH, _DET0, _NRP = 0, 1, 2, 3, 4, 7, 8
# RI[:, _CODE]: the run's rps3_mj.sim.status.Status code; FV holds x, x', l (or F) of it
_DIST_ZERO, _DIST_TABLE, _DIST_FORMULA = 0, 1, 2
_KINDS = {"none": 0, "step": 1, "sine": 2}


# --------------------------------------------------------------------------------------------
# compiled helpers (numba jitables; plain Python functions otherwise, never called as such)
# --------------------------------------------------------------------------------------------
def _solve3(M, b):
    """x = M^-1 b for a 3x3 M (tuple rows) by Gaussian elimination with partial pivoting
    (LAPACK's getrf/getrs order: first largest pivot, multipliers by the reciprocal pivot).
    Returns (x, ok); ok is False for an exact zero pivot."""
    r0 = (M[0][0], M[0][1], M[0][2], b[0])
    r1 = (M[1][0], M[1][1], M[1][2], b[1])
    r2 = (M[2][0], M[2][1], M[2][2], b[2])
    if abs(r1[0]) > abs(r0[0]) and abs(r1[0]) >= abs(r2[0]):
        r0, r1 = r1, r0
    elif abs(r2[0]) > abs(r0[0]) and abs(r2[0]) > abs(r1[0]):
        r0, r2 = r2, r0
    ok = r0[0] != 0.0
    rp = 1.0 / r0[0]
    f = r1[0] * rp
    r1 = (0.0, r1[1] - f * r0[1], r1[2] - f * r0[2], r1[3] - f * r0[3])
    f = r2[0] * rp
    r2 = (0.0, r2[1] - f * r0[1], r2[2] - f * r0[2], r2[3] - f * r0[3])
    if abs(r2[1]) > abs(r1[1]):
        r1, r2 = r2, r1
    ok = ok and r1[1] != 0.0
    f = r2[1] * (1.0 / r1[1])
    r2 = (0.0, 0.0, r2[2] - f * r1[2], r2[3] - f * r1[3])
    ok = ok and r2[2] != 0.0
    x2 = r2[3] / r2[2]
    x1 = (r1[3] - r1[2] * x2) / r1[1]
    x0 = (r0[3] - r0[1] * x1 - r0[2] * x2) / r0[0]
    return (x0, x1, x2), ok


def _clip(f, lim):
    """(min(max(f, -lim), lim), changed) as np.minimum/np.maximum do it (NaN stays NaN and
    counts as changed, as ``Fc != F`` does)."""
    if f != f:
        return f, True
    fc = min(max(f, -lim), lim)
    return fc, fc != f


def _forward(ppar, pi, pflags, x, v, u, pos, vel, frc, buf):
    """x'' (tuple) of the plant at (x, x') under leg forces u (N): the core's forward
    dynamics, as AnalyticPlant's TaskModel.forward."""
    for c in range(3):
        pos[0, c] = x[c]
        vel[0, c] = v[c]
        frc[0, c] = u[c]
    core.fill_kernel(ppar, pi, pos, vel, frc, 0, core.MODE_TASK, pflags | core.FORWARD, buf, 0)
    return (buf[core.O_XDD, 0], buf[core.O_XDD + 1, 0], buf[core.O_XDD + 2, 0])


def _terms(ppar, pi, pflags, ST, j, pos, vel, frc, buf):
    """The plant's terms (l, S, J_x, Mx, bx) at the state in ST[j] written into ST[j]."""
    for c in range(3):
        pos[0, c] = ST[j, _X + c]
        vel[0, c] = ST[j, _XD + c]
    core.fill_kernel(
        ppar, pi, pos, vel, frc, 0, core.MODE_TASK, pflags | core.POSE | core.TASK, buf, 0
    )
    for c in range(3):
        ST[j, _LL + c] = buf[core.O_L + c, 0]
        ST[j, _SS + c] = buf[core.O_S + c, 0]
        ST[j, _BB + c] = buf[core.O_BX + c, 0]
    for c in range(9):
        ST[j, _JJ + c] = buf[core.O_JX + c, 0]
        ST[j, _MM + c] = buf[core.O_MX + c, 0]


def _fail(RI, FV, j, k, code, a, b, c3):
    RI[j, _ACT] = 0
    RI[j, _CODE] = code
    RI[j, _FK] = k
    for c in range(3):
        FV[j, c] = a[c]
        FV[j, 3 + c] = b[c]
        FV[j, 6 + c] = c3[c]


def _run_slice(
    j,
    k0,
    k1,
    n_ctrl,
    n_sub,
    dt,
    control_dt,
    limited,
    pflags,
    dist_mode,
    has_noise,
    ppar,
    cpar,
    G,
    RI,
    RP,
    ST,
    FV,
    lims,
    noise,
    RX,
    RXD,
    RXDD,
    dtab,
    recs,
    want,
    rows,
):
    """Samples k0..k1-1 of live run j (see the module docstring); state in ST/RI/RP/FV."""
    if RI[j, _ACT] == 0:
        return
    buf = np.empty((core.ROWS, 1))
    pos = np.zeros((1, 3))
    vel = np.zeros((1, 3))
    frc = np.zeros((1, 3))
    st = np.empty((3, 3))
    cout = np.empty((6, 1, 3))
    Xm = np.empty((1, 3))
    XDm = np.empty((1, 3))
    Rr = np.empty((1, 3))
    RDr = np.empty((1, 3))
    RDDr = np.empty((1, 3))
    D = np.zeros((n_sub, 3))
    pi = RI[j, _POF]
    if k0 == 0:
        _terms(ppar, pi, pflags, ST, j, pos, vel, frc, buf)
        RP[j, _DET0] = buf[core.O_DET, 0]
    det0 = RP[j, _DET0]
    lim = RP[j, _FLIM]
    ref = RI[j, _REF]
    row = rows[j]
    kind = RI[j, _KIND]
    sw = RI[j, _SW]
    cflags = RI[j, _CFL]
    w_amp = RP[j, _DAMP]
    w_frq = 2.0 * math.pi * RP[j, _DFRQ]
    w_on = RP[j, _DON]
    dkind = RI[j, _DKIND]
    h = 0.5 * dt
    h6 = dt / 6.0
    for k in range(k0, k1):
        t = k * control_dt
        for c in range(3):
            Rr[0, c] = RX[ref, k, c]
            RDr[0, c] = RXD[ref, k, c]
            RDDr[0, c] = RXDD[ref, k, c]
            if has_noise:
                Xm[0, c] = ST[j, _X + c] + noise[j, k, 0, c]
                XDm[0, c] = ST[j, _XD + c] + noise[j, k, 1, c]
            else:
                Xm[0, c] = ST[j, _X + c]
                XDm[0, c] = ST[j, _XD + c]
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
            di = RI[j, _DOF]
            for i in range(n_sub):
                for c in range(3):
                    D[i, c] = dtab[di, k, i, c]
        elif dist_mode == _DIST_FORMULA:
            for i in range(n_sub):
                ti = t + i * dt
                if dkind == 0 or ti < w_on:
                    wv = 0.0
                elif dkind == 2:
                    wv = np.sin(w_frq * (ti - w_on))
                else:
                    wv = 1.0
                for c in range(3):
                    D[i, c] = w_amp * wv * RP[j, _DCH + c]
        # record sample k
        for c in range(3):
            x_c = ST[j, _X + c]
            xd_c = ST[j, _XD + c]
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
                recs[11][row, k, c] = ST[j, _LL + c]
        RI[j, _NS] = k + 1
        if not (np.isfinite(F0) and np.isfinite(F1) and np.isfinite(F2)):
            _fail(RI, FV, j, k, 2, Fc, Fc, Fc)  # Status.FORCE_NONFINITE
            return
        if k == n_ctrl:
            return
        # one control period: n_sub RK4 steps of AnalyticPlant._rk4
        x = (ST[j, _X], ST[j, _X + 1], ST[j, _X + 2])
        v = (ST[j, _XD], ST[j, _XD + 1], ST[j, _XD + 2])
        for i in range(n_sub):
            if dist_mode == _DIST_ZERO:
                u = Fc
            else:
                u = (F0 + D[i, 0], F1 + D[i, 1], F2 + D[i, 2])
            if i == 0:
                J = (
                    (ST[j, _JJ], ST[j, _JJ + 1], ST[j, _JJ + 2]),
                    (ST[j, _JJ + 3], ST[j, _JJ + 4], ST[j, _JJ + 5]),
                    (ST[j, _JJ + 6], ST[j, _JJ + 7], ST[j, _JJ + 8]),
                )
                Mx = (
                    (ST[j, _MM], ST[j, _MM + 1], ST[j, _MM + 2]),
                    (ST[j, _MM + 3], ST[j, _MM + 4], ST[j, _MM + 5]),
                    (ST[j, _MM + 6], ST[j, _MM + 7], ST[j, _MM + 8]),
                )
                rhs = (
                    J[0][0] * u[0] + J[1][0] * u[1] + J[2][0] * u[2] - ST[j, _BB],
                    J[0][1] * u[0] + J[1][1] * u[1] + J[2][1] * u[2] - ST[j, _BB + 1],
                    J[0][2] * u[0] + J[1][2] * u[1] + J[2][2] * u[2] - ST[j, _BB + 2],
                )
                a1, ok = _solve3(Mx, rhs)
                if not ok:
                    _fail(RI, FV, j, k, 12, x, v, x)  # Status.MODEL_FAILED
                    return
            else:
                a1 = _forward(ppar, pi, pflags, x, v, u, pos, vel, frc, buf)
            x2 = (x[0] + h * v[0], x[1] + h * v[1], x[2] + h * v[2])
            v2 = (v[0] + h * a1[0], v[1] + h * a1[1], v[2] + h * a1[2])
            a2 = _forward(ppar, pi, pflags, x2, v2, u, pos, vel, frc, buf)
            x3 = (x[0] + h * v2[0], x[1] + h * v2[1], x[2] + h * v2[2])
            v3 = (v[0] + h * a2[0], v[1] + h * a2[1], v[2] + h * a2[2])
            a3 = _forward(ppar, pi, pflags, x3, v3, u, pos, vel, frc, buf)
            x4 = (x[0] + dt * v3[0], x[1] + dt * v3[1], x[2] + dt * v3[2])
            v4 = (v[0] + dt * a3[0], v[1] + dt * a3[1], v[2] + dt * a3[2])
            a4 = _forward(ppar, pi, pflags, x4, v4, u, pos, vel, frc, buf)
            x = (
                x[0] + h6 * (v[0] + 2.0 * v2[0] + 2.0 * v3[0] + v4[0]),
                x[1] + h6 * (v[1] + 2.0 * v2[1] + 2.0 * v3[1] + v4[1]),
                x[2] + h6 * (v[2] + 2.0 * v2[2] + 2.0 * v3[2] + v4[2]),
            )
            v = (
                v[0] + h6 * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0]),
                v[1] + h6 * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1]),
                v[2] + h6 * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2]),
            )
            code = status.task_status(x, v)  # after every RK4 step (the forward model's domain)
            if code != 0:
                _fail(RI, FV, j, k, code, x, v, x)
                return
        for c in range(3):
            ST[j, _X + c] = x[c]
            ST[j, _XD + c] = v[c]
        _terms(ppar, pi, pflags, ST, j, pos, vel, frc, buf)
        l = (ST[j, _LL], ST[j, _LL + 1], ST[j, _LL + 2])
        code = status.state_status(x, v, l, buf[core.O_DET, 0], det0, 0.0, lims[j])
        if code != 0:
            _fail(RI, FV, j, k, code, x, v, l)
            return


def _factory(digest):
    import numba

    prange = numba.prange

    def rollout(
        j0,
        j1,
        k0,
        k1,
        n_ctrl,
        n_sub,
        dt,
        control_dt,
        limited,
        pflags,
        dist_mode,
        has_noise,
        ppar,
        cpar,
        G,
        RI,
        RP,
        ST,
        FV,
        lims,
        noise,
        RX,
        RXD,
        RXDD,
        dtab,
        recs,
        want,
        rows,
    ):
        """Samples k0..k1-1 of the live runs j0..j1-1 (prange when compiled parallel)."""
        if digest == 0:
            return
        for jj in prange(j1 - j0):
            j = j0 + np.int64(jj)
            _run_slice(
                j,
                k0,
                k1,
                n_ctrl,
                n_sub,
                dt,
                control_dt,
                limited,
                pflags,
                dist_mode,
                has_noise,
                ppar,
                cpar,
                G,
                RI,
                RP,
                ST,
                FV,
                lims,
                noise,
                RX,
                RXD,
                RXDD,
                dtab,
                recs,
                want,
                rows,
            )

    return rollout


_JITABLE = [_solve3, _clip, _forward, _terms, _fail, _run_slice]


@functools.cache
def _kernel(parallel: bool) -> Any:
    """The compiled loop (numba, cached on disk; prange over runs when ``parallel``)."""
    from numba.extending import register_jitable

    from rps3_mj.model import jit

    ctl.register_jitables()
    status.register_jitables()
    for fn in _JITABLE:
        # small helpers inlined into the loop (numba IR): no call and array refcounting
        register_jitable(inline="always")(fn) if fn is not _run_slice else register_jitable(fn)
    return jit.compile_cached(
        _factory, (core, ctl, status, sys.modules[__name__]), parallel=parallel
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


def _group_legs(controllers) -> list[bool]:
    """Per run: does the fused controller group of the general loop (FL; SMC per switching
    function) have legs with mass (its core flags then add the legs' terms, zeros for the
    massless members)."""
    keys = [
        ("fl",) if type(c) is FeedbackLinearization else ("smc", c.gains.switching)
        for c in controllers
    ]
    legs: dict[Any, bool] = {}
    for key, c in zip(keys, controllers):
        legs[key] = legs.get(key, False) or c.params.legs is not None
    return [legs[k] for k in keys]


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
    ST = np.zeros((L, _NST))
    FV = np.full((L, 9), np.nan)
    lims = status.limits(plist)
    cpar = np.empty((L, ppar.shape[1]))
    G = np.empty((L, 5, 3))
    legs = _group_legs(spec.controllers)
    for j, c in enumerate(spec.controllers):
        kind, sw, g, m = c.kernel_args()
        RI[j, _KIND], RI[j, _SW] = kind, sw
        RI[j, _CFL] = core.LEGS if legs[j] else 0
        G[j] = g[0]
        cpar[j] = m.kpar[0]
    RI[:, _POF] = 0 if ppar.shape[0] == 1 else np.arange(L)
    RI[:, _REF] = spec.ref_of
    RI[:, _ACT] = 1
    RP[:, _FLIM] = spec.force_limit
    ST[:, _X : _X + 3] = spec.x0
    ST[:, _XD : _XD + 3] = spec.xd0
    limited = bool(np.isfinite(spec.force_limit).any())
    if spec.dist_zero:
        dist_mode, dtab = _DIST_ZERO, np.zeros((1, 1, 1, 3))
    elif spec.dist_tab is not None:
        dist_mode, dtab = _DIST_TABLE, np.ascontiguousarray(spec.dist_tab, dtype=float)
        RI[:, _DOF] = spec.dist_of
    else:
        dist_mode, dtab = _DIST_FORMULA, np.zeros((1, 1, 1, 3))
        for j, d in enumerate(spec.disturbances):
            RI[j, _DKIND] = _KINDS[d.kind]
            RP[j, _DAMP], RP[j, _DFRQ], RP[j, _DON] = d.amplitude, d.frequency, d.onset
            RP[j, _DCH : _DCH + 3] = d.channel
    has_noise = spec.noise is not None
    noise = np.ascontiguousarray(spec.noise, dtype=float) if has_noise else np.zeros((1, 1, 2, 3))
    RX, RXD, RXDD = (
        np.ascontiguousarray(np.stack([getattr(r, a) for r in spec.ref_tab]), dtype=float)
        for a in ("x", "xd", "xdd")
    )
    dummy = np.zeros((1, 1, 3))
    recs = tuple(out.rec[name] if name in out.rec else dummy for name in RECORDED)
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
        n_ctrl,
        n_sub,
        float(spec.dt),
        float(spec.control_dt),
        limited,
        pflags,
        dist_mode,
        has_noise,
        ppar,
        cpar,
        G,
        RI,
        RP,
        ST,
        FV,
        lims,
        noise,
        RX,
        RXD,
        RXDD,
        dtab,
        recs,
        want,
        rows,
    )
    pool = ThreadPoolExecutor(nthreads) if nthreads > 1 else None
    try:
        k0 = 0
        while k0 < n:
            k1 = min(n, k0 + report_every)
            if pool is None:
                kernel(0, L, k0, k1, *args)
            else:
                list(pool.map(lambda b: kernel(b[0], b[1], k0, k1, *args), bounds))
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
        failure = Failure(Status(int(RI[j, _CODE])), x=x, xd=xd, l=l, F=x, error="Singular matrix")
        out.fail(
            spec, int(j), int(RI[j, _FK]) * spec.control_dt, status.message(failure, spec.params[j])
        )
