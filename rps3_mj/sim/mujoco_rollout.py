"""The compiled closed loop on the MuJoCo plant: one nogil kernel per run steps MuJoCo itself.

:func:`rps3_mj.sim.batch.simulate_batch` hands a :class:`~rps3_mj.sim.lockstep.LoopSpec` here
(:func:`run`) instead of to its general loop when :func:`supports` says so: numba is the
active backend of the physics core, the plant is MuJoCo, the sensor the platform pose, every
controller exactly a :class:`~rps3_mj.control.controllers.FeedbackLinearization` or
:class:`~rps3_mj.control.controllers.SlidingModeController` of one parameter set and one gain
set, and every disturbance a :class:`~rps3_mj.sim.scenario.Disturbance`.

Design (as ``mujoco.rollout``, which steps open loop in C++ with the GIL released, but with a
feedback controller inside): the runs are set up as by the general loop (one ``MjData`` per
run, :class:`~rps3_mj.sim.plants.MujocoBatch`), then ONE compiled function (numba,
``nogil``) advances one run over a block of control periods without returning to Python. Per
control period it does what the general loop does for that run, in the same order and with the
same arithmetic:

1. the platform state from MuJoCo's frames: x = (phi, theta, Zc) (rad, rad, m) and x' from
   ``xmat`` / ``xpos`` of the platform body and its ``mj_objectVelocity`` (world frame) by
   :func:`rps3_mj.mj.state.task_state_terms`, the formula of
   :func:`~rps3_mj.mj.state.task_state_from_frames` (one source, compiled here); the leg
   lengths from ``qpos``; the loop-closure gap from ``site_xpos``;
2. the sensor noise added, the control law :func:`rps3_mj.control.controllers.law_forces`
   (the same jitable the controllers' numba path runs), the force limit (saturated samples
   counted), the disturbance row (N) of the step;
3. the sample recorded into the output rows;
4. ``ctrl`` and ``qfrc_applied`` (slide dofs) written, ``n_sub`` calls of MuJoCo's C
   ``mj_step`` with the warning counters (a live view of ``data.warning.number``) compared
   after EVERY step, then ``mj_kinematics``, ``mj_comPos``, ``mj_comVel`` and
   ``mj_objectVelocity`` (the state read), and the state checks of every plant
   (non-finite ``qpos`` / ``qvel``, then :func:`rps3_mj.sim.status.state_status` with det J_x
   of the plant's parameters at the state read and the loop gap, then the slide range).

The kernel's arguments are a few named records (``MjRun``, ``Indices``,
``Law``, ``Check``, ``Inputs``, ``Block``: NamedTuples numba reads by
field). MuJoCo's functions are called from the compiled code through
:mod:`rps3_mj.mj.native` (the one module that touches MuJoCo's C ABI: libmujoco's symbols,
the model / data addresses, the enum values, the version check), so a control
period costs no Python at all and threads scale: each of ``threads`` threads runs a
contiguous chunk of runs to the end (runs never interact), taking the GIL only between blocks
of ~1 % of the horizon (where the main thread reports ``progress``).

What differs from the general loop: ``arctan2`` is libm's here and numpy's (SIMD) there; they
differ by one unit in the last place for a few percent of the arguments, so the samples agree
to rounding (``tests/test_mujoco_rollout.py`` compares them to 1e-12), not bit for bit. The
clock check after each period of the general loop (a reset by MuJoCo) is done per block here;
a reset always raises a warning counter first (MuJoCo's ``mj_check*``), which is caught per
step by both loops.

The failures are the :class:`~rps3_mj.sim.status.Status` codes and messages of
:class:`~rps3_mj.sim.plants.MujocoBatch`. Importing this
module imports neither numba nor MuJoCo.
"""

from __future__ import annotations

import functools
import math
import os
import sys
import threading
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from rps3_mj.control import controllers
from rps3_mj.control.controllers import FeedbackLinearization, SlidingModeController
from rps3_mj.mj import native
from rps3_mj.model import core
from rps3_mj.sim import status
from rps3_mj.sim.lockstep import RECORDED, LoopOutput, LoopSpec
from rps3_mj.sim.plants import MujocoBatch, Plant, Sensor
from rps3_mj.sim.scenario import Disturbance, disturbance_values
from rps3_mj.sim.status import Failure, Status

__all__ = ["available", "kernel", "run", "supports"]


# --------------------------------------------------------------------------------------------
# the kernel's named records (numba reads NamedTuple fields by name)
# --------------------------------------------------------------------------------------------
class MjRun(NamedTuple):
    """One run's MuJoCo model and data: C addresses and live views of the data's arrays."""

    model: int
    data: int
    qpos: NDArray
    qvel: NDArray
    xmat: NDArray
    xpos: NDArray
    site: NDArray
    ctrl: NDArray
    qfrc: NDArray
    warn: NDArray  #: ``data.warning.number`` (a live view)
    vel: NDArray  #: (6,) the platform's world velocity (mj_objectVelocity)
    before: NDArray  #: warning counters at the start of the period


class Indices(NamedTuple):
    """Model indices (int64 arrays of 3 but ``platform``) and slide limits of one run."""

    platform: int
    slide_qpos: NDArray
    slide_dof: NDArray
    actuators: NDArray
    tip: NDArray
    ball: NDArray
    limited: NDArray
    slide_range: NDArray  #: (3, 2) (m)


class Law(NamedTuple):
    """The control law of one run (:func:`rps3_mj.control.controllers.law_forces`)."""

    kind: int
    switching: int
    gains: NDArray
    par: NDArray
    flags: int
    force_limit: float  #: inf: none


class Check(NamedTuple):
    """What the state check of one run needs: the plant's core parameters and flags, det J_x
    at x0 and the run's :data:`rps3_mj.sim.status.LIMITS` record (array of one)."""

    par: NDArray
    flags: int
    det0: float
    limits: NDArray


class Inputs(NamedTuple):
    """Reference (N, 3) x3, sensor noise (N, 2, 3) or (1, 2, 3), disturbance rows."""

    rx: NDArray
    rxd: NDArray
    rxdd: NDArray
    noise: NDArray
    dist: NDArray


class Block(NamedTuple):
    """Block bounds and switches (set per call) and the outputs of one run."""

    opt: NDArray  #: int64: k0, k1, n_ctrl, n_sub, has noise, no disturbance, limited, dist row offset, batch row
    rec: tuple
    lv: NDArray
    want: NDArray
    samples: NDArray
    saturated: NDArray
    info: NDArray  #: (13,) x, x', l, F, gap of a failure


_K0, _K1, _NCTRL, _NSUB, _NOISE, _DZERO, _LIMITED, _DOFF, _ROW = range(9)
_NOPT = 9


# --------------------------------------------------------------------------------------------
# MuJoCo's shared library: rps3_mj.mj.native
# --------------------------------------------------------------------------------------------
def available() -> bool:
    """True when the compiled loop can run here: numba is the core's active backend and
    :func:`rps3_mj.mj.native.available` (a validated mujoco exposing the functions the kernel
    calls)."""
    return core.active_backend() == "numba" and native.available()


def supports(spec: LoopSpec) -> bool:
    """True if :func:`run` implements ``spec`` (see the module docstring); else use the
    general loop."""
    if spec.plant is not Plant.MUJOCO or spec.sensor is not Sensor.POSE:
        return False
    for c in spec.controllers:
        if type(c) not in (FeedbackLinearization, SlidingModeController):
            return False
        _, _, G, m = c.kernel_args()
        if G.shape[0] != 1 or m.kpar.shape[0] != 1:
            return False
    if not all(isinstance(d, Disturbance) for d in spec.disturbances):
        return False
    return available()


# --------------------------------------------------------------------------------------------
# the kernel
# --------------------------------------------------------------------------------------------
_state_terms: Any = None  # rps3_mj.mj.state.task_state_terms (imports MuJoCo: bound on first use)


def _task_state(mj, p, x, xd):
    """x, x' (1, 3) of body p from its frame and world velocity, one run (compiled):
    :func:`rps3_mj.mj.state.task_state_terms`, the formula of ``task_state_from_frames``."""
    xmat, xpos, vel = mj.xmat, mj.xpos, mj.vel
    f, t, z, fd, td, zd = _state_terms(
        xmat[p, 2], xmat[p, 5], xmat[p, 8], xpos[p, 2], vel[0], vel[1], vel[2], vel[5]
    )
    x[0, 0], x[0, 1], x[0, 2] = f, t, z
    xd[0, 0], xd[0, 1], xd[0, 2] = fd, td, zd


def _dist2(site, a, b):
    """Squared distance (m^2) of sites a and b."""
    gx = site[a, 0] - site[b, 0]
    gy = site[a, 1] - site[b, 1]
    gz = site[a, 2] - site[b, 2]
    return gx * gx + gy * gy + gz * gz


def _loop_gap(mj, ix):
    """The largest leg-tip to ball-joint distance (m) (NaN if any is NaN)."""
    site, tip, ball = mj.site, ix.tip, ix.ball
    d0 = _dist2(site, tip[0], ball[0])
    d1 = _dist2(site, tip[1], ball[1])
    d2 = _dist2(site, tip[2], ball[2])
    if d0 != d0 or d1 != d1 or d2 != d2:
        return math.nan
    return math.sqrt(max(d0, max(d1, d2)))


def _check(mj, ix, chk, X, XD, buf, info):
    """The state check after a period (rps3_mj.sim.status.state_status; non-finite qpos /
    qvel first, the slide range last, as MujocoBatch's); the values into ``info``."""
    gap = _loop_gap(mj, ix)
    info[12] = gap
    for c in range(3):
        info[c] = X[0, c]
        info[3 + c] = XD[0, c]
        info[6 + c] = mj.qpos[ix.slide_qpos[c]]
    for q in range(mj.qpos.shape[0]):
        if not math.isfinite(mj.qpos[q]):
            return 5  # Status.STATE_NONFINITE
    for q in range(mj.qvel.shape[0]):
        if not math.isfinite(mj.qvel[q]):
            return 5
    code = status.task_status(X[0], XD[0])
    if code != 0:
        return code
    core.fill_kernel(chk.par, 0, X, XD, XD, 0, core.MODE_TASK, chk.flags, buf, 0)
    l = (info[6], info[7], info[8])
    code = status.state_status(X[0], XD[0], l, buf[core.O_DET, 0], chk.det0, gap, chk.limits[0])
    if code != 0:
        return code
    for c in range(3):
        lc = l[c]
        if ix.limited[c] != 0 and (lc < ix.slide_range[c, 0] or lc > ix.slide_range[c, 1]):
            return 15  # Status.SLIDE_RANGE
    return 0


def _advance(mj, ix, blk, k, Fc, inp):
    """One control period of MuJoCo: ctrl and the disturbance written, ``n_sub`` mj_step
    (warning counters compared after every step), the state read. 13 (MUJOCO_WARNING) or 0."""
    opt = blk.opt
    dist_zero, doff, n_sub = opt[_DZERO] != 0, opt[_DOFF], opt[_NSUB]
    for c in range(3):
        mj.ctrl[ix.actuators[c]] = Fc[c]
    for w in range(mj.warn.shape[0]):
        mj.before[w] = mj.warn[w]
    for i in range(n_sub):
        if not dist_zero:
            for c in range(3):
                mj.qfrc[ix.slide_dof[c]] = inp.dist[k - doff, i, c]
        native.mj_step(mj.model, mj.data)
        for w in range(mj.warn.shape[0]):
            if mj.warn[w] > mj.before[w]:
                return 13
    native.mj_kinematics(mj.model, mj.data)
    native.mj_com_pos(mj.model, mj.data)
    native.mj_com_vel(mj.model, mj.data)
    native.mj_object_velocity(
        mj.model,
        mj.data,
        np.int32(native.OBJ_BODY),
        np.int32(ix.platform),
        mj.vel.ctypes.data,
        np.int32(0),  # world frame
    )
    return 0


def _kernel_factory(digest):
    def block(mj, ix, law, chk, inp, blk):
        """Advance one run over control periods ``opt[K0] .. opt[K1] - 1``; returns a
        :class:`rps3_mj.sim.status.Status` code (RUNNING: the block ran to its end) and
        writes the failure's values into ``blk.info``."""
        if digest == 0:
            return -1
        opt = blk.opt
        k0, k1, n_ctrl = opt[_K0], opt[_K1], opt[_NCTRL]
        has_noise, dist_zero, limited, doff = (
            opt[_NOISE] != 0,
            opt[_DZERO] != 0,
            opt[_LIMITED] != 0,
            opt[_DOFF],
        )
        row = opt[_ROW]
        p = ix.platform
        lo, hi = -law.force_limit, law.force_limit
        rx, rxd, rxdd, rec, want, info = inp.rx, inp.rxd, inp.rxdd, blk.rec, blk.want, blk.info
        X = np.empty((1, 3))
        XD = np.empty((1, 3))
        R = np.empty((1, 3))
        RD = np.empty((1, 3))
        RDD = np.empty((1, 3))
        st = np.empty((3, 3))
        buf = np.empty((core.ROWS, 1))
        out = np.empty((6, 1, 3))
        Fc = np.empty(3)
        for k in range(k0, k1):
            _task_state(mj, p, X, XD)
            x0, x1, x2 = X[0, 0], X[0, 1], X[0, 2]
            v0, v1, v2 = XD[0, 0], XD[0, 1], XD[0, 2]
            if has_noise:
                for c in range(3):
                    X[0, c] += inp.noise[k, 0, c]
                    XD[0, c] += inp.noise[k, 1, c]
            for c in range(3):
                R[0, c], RD[0, c], RDD[0, c] = rx[k, c], rxd[k, c], rxdd[k, c]
            controllers.law_forces(
                law.kind,
                law.switching,
                law.gains,
                0,
                law.par,
                0,
                law.flags,
                X,
                XD,
                R,
                RD,
                RDD,
                0,
                st,
                buf,
                out,
                0,
            )
            sat = False
            for c in range(3):
                f = out[5, 0, c]
                v = f
                if limited:
                    if v < lo:
                        v = lo
                    if v > hi:
                        v = hi
                    if v != f:  # NaN counts, as numpy's Fc != F
                        sat = True
                Fc[c] = v
            if sat:
                blk.saturated[row] += 1
            # the sample (rows of this run's recorded fields)
            for c in range(3):
                d0 = 0.0 if dist_zero else inp.dist[k - doff, 0, c]
                lc = mj.qpos[ix.slide_qpos[c]]
                xc = (x0, x1, x2)[c]
                vc = (v0, v1, v2)[c]
                vals = (
                    xc,
                    vc,
                    rx[k, c],
                    rxd[k, c],
                    xc - rx[k, c],
                    vc - rxd[k, c],
                    Fc[c],
                    d0,
                    out[2, 0, c],
                    out[3, 0, c],
                    out[4, 0, c],
                    lc,
                )
                for r in range(12):
                    if want[r]:
                        rec[r][k, c] = vals[r]
            if want[12]:
                blk.lv[k] = _loop_gap(mj, ix)
            blk.samples[row] = k + 1
            if not (math.isfinite(Fc[0]) and math.isfinite(Fc[1]) and math.isfinite(Fc[2])):
                for c in range(3):
                    info[9 + c] = Fc[c]
                return 2  # Status.FORCE_NONFINITE
            if k == n_ctrl:
                for w in range(mj.warn.shape[0]):
                    mj.before[w] = 0
                for w in range(mj.warn.shape[0]):
                    if mj.warn[w] > 0:
                        return 13  # Status.MUJOCO_WARNING (any counter at the end)
                return 1  # Status.DONE
            code = _advance(mj, ix, blk, k, Fc, inp)
            if code != 0:
                return code
            _task_state(mj, p, X, XD)
            code = _check(mj, ix, chk, X, XD, buf, info)
            if code != 0:
                return code
        return 0

    return block


@functools.cache
def kernel() -> Any:
    """The compiled block kernel (numba; compiled, or loaded from numba's cache keyed on the
    sources of this module, the controllers, the core, the status check,
    :mod:`rps3_mj.mj.state` and :mod:`rps3_mj.mj.native`, on first use)."""
    from rps3_mj.mj import state
    from rps3_mj.model import jit

    if native.library() is None:
        raise RuntimeError(
            "MuJoCo's shared library was not found: the compiled MuJoCo loop "
            "is unavailable (use the general loop)"
        )
    controllers.register_jitables()
    status.register_jitables()
    globals()["_state_terms"] = state.task_state_terms
    from numba.extending import register_jitable

    jit.register([state.task_state_terms])
    for fn in (_task_state, _dist2, _loop_gap, _check, _advance):
        # inlined into the kernel (numba IR): no call passing the records (and their
        # arrays' reference counts) per control period; measured 4-12 % of a period without
        register_jitable(inline="always")(fn)
    native.declare()
    deps = (core, controllers, status, state, native, sys.modules[__name__])
    return jit.compile_cached(_kernel_factory, deps)


# --------------------------------------------------------------------------------------------
# the loop over runs and threads
# --------------------------------------------------------------------------------------------
def _records(
    spec: LoopSpec,
    out: LoopOutput,
    sim: MujocoBatch,
    dist_own: dict[int, tuple[Disturbance, NDArray[np.float64]]],
    block: int,
) -> list[tuple[Any, ...]]:
    """The kernel's records of every live run (``dist_own`` gets the runs whose disturbance
    rows are evaluated per block of ``block`` periods)."""
    n_ctrl, n_sub = spec.n_ctrl, spec.n_sub
    dummy3, dummy1 = np.zeros((1, 3)), np.zeros(1)
    want = np.array(
        [name in out.rec for name in RECORDED] + ["loop_violation" in out.rec], dtype=np.bool_
    )
    limited = bool(np.isfinite(spec.force_limit).any())
    flags = controllers.law_flags(list(spec.controllers))
    lims = status.limits(list(spec.params))
    runs = []
    for j in range(spec.size):
        plant = sim.plants[j]
        m, d, ix = plant.model, plant.data, plant.index
        b = int(spec.run[j])
        kind, sw, G, cm = spec.controllers[j].kernel_args()
        ref = spec.ref_tab[int(spec.ref_of[j])]
        if spec.dist_zero:
            dist = np.zeros((1, n_sub, 3))
        elif spec.dist_tab is not None:
            dist = np.ascontiguousarray(spec.dist_tab[int(spec.dist_of[j])])
        else:  # many distinct disturbances: this run's rows per block
            dist = np.zeros((block, n_sub, 3))
            dist_own[j] = (spec.disturbances[j], dist)
        pm = core.model(spec.params[j])
        ints = (ix.slide_qpos, ix.slide_dof, ix.actuators, ix.tip_sites, ix.ball_sites)
        mj = MjRun(
            native.address(m),
            native.address(d),
            d.qpos,
            d.qvel,
            d.xmat,
            d.xpos,
            d.site_xpos,
            d.ctrl,
            d.qfrc_applied,
            d.warning.number,
            np.array(sim.frames.vel[j], dtype=float),
            np.zeros(d.warning.number.shape[0], dtype=d.warning.number.dtype),
        )
        indices = Indices(  # type: ignore[call-arg]  # mypy cannot count the unpacked six
            int(ix.platform),
            *(np.ascontiguousarray(a, dtype=np.int64) for a in (*ints, ix.slide_limited)),
            np.ascontiguousarray(ix.slide_range, dtype=float),
        )
        law = Law(int(kind), int(sw), G, cm.kpar, int(flags[j]), float(spec.force_limit[j]))
        has_legs = core.LEGS if pm.has_legs else 0
        check = Check(
            np.array(pm.kpar, order="C"), has_legs, float(sim.initial_det[j]), lims[j : j + 1]
        )
        noise = np.zeros((1, 2, 3)) if spec.noise is None else np.ascontiguousarray(spec.noise[j])
        rx, rxd, rxdd = (
            np.ascontiguousarray(getattr(ref, a), dtype=float) for a in ("x", "xd", "xdd")
        )
        opt = [0, 0, n_ctrl, n_sub, spec.noise is not None, spec.dist_zero, limited, 0, b]
        blk = Block(
            np.array(opt, dtype=np.int64),
            tuple(out.rec[name][b] if name in out.rec else dummy3 for name in RECORDED),
            out.rec["loop_violation"][b] if "loop_violation" in out.rec else dummy1,
            want,
            out.samples,
            out.saturated,
            np.full(13, np.nan),
        )
        runs.append((mj, indices, law, check, Inputs(rx, rxd, rxdd, noise, dist), blk))
    return runs


def run(spec: LoopSpec, out: LoopOutput) -> None:
    """Run the live runs of ``spec`` to the end (or their divergence) and write ``out``, as
    the general loop does (same samples to rounding, statuses, messages, divergence times,
    saturated counts, progress calls)."""
    fn = kernel()
    L, n_ctrl, n_sub, cdt = spec.size, spec.n_ctrl, spec.n_sub, spec.control_dt
    n = n_ctrl + 1
    sim = MujocoBatch(
        list(spec.params), spec.x0, spec.xd0, dt=spec.dt, models=list(spec.models), threads=1
    )
    out.integrator = "mujoco:" + str(int(sim.model.opt.integrator))
    report_every = max(1, n_ctrl // 100)
    blocks = [(k0, min(n, k0 + report_every)) for k0 in range(0, n, report_every)]
    sub_t = np.arange(n_sub) * spec.dt
    t_grid = np.arange(n) * cdt
    dist_own: dict[int, tuple[Disturbance, NDArray[np.float64]]] = {}
    runs = _records(spec, out, sim, dist_own, report_every)
    last_k = np.full(L, n_ctrl, dtype=np.int64)  # last control period each run started

    def fail(j: int, k: int, msg: str) -> None:
        last_k[j] = k
        out.fail(spec, j, k * cdt, msg)

    def advance(j: int, k0: int, k1: int) -> None:
        mj, _, _, _, _, blk = runs[j]
        opt = blk.opt
        opt[_K0], opt[_K1] = k0, k1
        if j in dist_own:
            dst, tab = dist_own[j]
            opt[_DOFF] = k0
            tab[: k1 - k0] = disturbance_values((dst,), t_grid[k0:k1, None] + sub_t)[0]
        d = sim.plants[j].data
        t_start = d.time
        code = Status(int(fn(*runs[j])))
        if code in (Status.RUNNING, Status.DONE):
            steps = (min(k1, n_ctrl) - k0) * n_sub
            if abs(d.time - (t_start + steps * spec.dt)) > 1e-9 * max(1.0, steps):
                msg = status.message(Failure(Status.MUJOCO_RESET), spec.params[j])
                fail(j, min(k1, n_ctrl + 1) - 1, msg)
            return
        k = int(out.samples[int(spec.run[j])]) - 1
        info = blk.info
        names = ", ".join(sim.plants[j].index.new_warnings(mj.before, d))
        failure = Failure(
            code, x=info[0:3], xd=info[3:6], l=info[6:9], F=info[9:12], gap=info[12], names=names
        )
        fail(j, k, status.message(failure, spec.params[j]))

    nthreads = min(L, os.cpu_count() or 1) if spec.threads is None else spec.threads
    nthreads = max(1, min(int(nthreads), L))
    chunks = [c for c in np.array_split(np.arange(L), nthreads) if c.size]
    progress = spec.progress
    done = [0] * len(chunks)
    stop = threading.Event()
    cond = threading.Condition()
    errors: list[BaseException] = []

    def work(w: int) -> None:
        try:
            for bi, (k0, k1) in enumerate(blocks):
                if stop.is_set():
                    return
                for j in chunks[w]:
                    if out.active[j]:
                        advance(int(j), k0, k1)
                with cond:
                    done[w] = bi + 1
                    cond.notify_all()
        except BaseException as exc:  # noqa: BLE001 - re-raised by the main thread
            errors.append(exc)
            stop.set()
            with cond:
                done[w] = len(blocks)
                cond.notify_all()

    def report(bi: int) -> None:
        k1 = blocks[bi][1]
        # the general loop reports after period k1 - 1 if a run was still active at its start
        if (
            progress is not None
            and k1 <= n_ctrl
            and (out.active.any() or int(last_k.max()) >= k1 - 1)
        ):
            progress(k1 * cdt, float(spec.duration))

    try:
        if len(chunks) == 1:
            for bi, (k0, k1) in enumerate(blocks):
                if not out.active.any():
                    break
                for j in chunks[0]:
                    if out.active[j]:
                        advance(int(j), k0, k1)
                report(bi)
            return
        threads = [
            threading.Thread(target=work, args=(w,), name=f"rps3-mj-{w}", daemon=True)
            for w in range(len(chunks))
        ]
        for th in threads:
            th.start()
        reported = 0
        try:
            while reported < len(blocks):
                with cond:
                    while min(done) <= reported and not errors:
                        cond.wait(0.5)
                    upto = min(done)
                if errors:
                    break
                while reported < upto:
                    report(reported)
                    reported += 1
        finally:
            stop.set()
            for th in threads:
                th.join()
        if errors:
            raise errors[0]
    finally:
        sim.close()
