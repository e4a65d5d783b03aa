"""The compiled closed loop on the MuJoCo plant: one nogil kernel per run steps MuJoCo itself.

:func:`rps3_mj.sim.batch.simulate_batch` hands a :class:`~rps3_mj.sim.lockstep.LoopSpec` here
(:func:`run`) instead of to its general loop when :func:`supports` says so: numba is the
active backend of the physics core, the plant is MuJoCo, the sensor the platform pose, every
controller a compiled law (:func:`rps3_mj.sim.period.compiled_law`), and every disturbance a
:class:`~rps3_mj.sim.scenario.Disturbance`.

Design (as ``mujoco.rollout``, which steps open loop in C++ with the GIL released, but with a
feedback controller inside): the runs are set up as by the general loop (one ``MjData`` per
run, :class:`~rps3_mj.sim.plants.MujocoBatch`), then the kernel of the one control period
(:mod:`rps3_mj.sim.period`, written once for both plants; numba, ``nogil``) advances one run
over a block of control periods without returning to Python. This module gives that period
the MuJoCo plant, four functions over a per-run record (``MjPlant``):

1. ``read``: the platform state from MuJoCo's frames: x = (phi, theta, Zc) (rad, rad, m) and x' from
   ``xmat`` / ``xpos`` of the platform body and its ``mj_objectVelocity`` (world frame) by
   :func:`rps3_mj.mj.state.task_state_terms`, the formula of
   :func:`~rps3_mj.mj.state.task_state_from_frames` (one source, compiled here); the leg
   lengths and rates from ``qpos`` / ``qvel``; the loop-closure gap from ``site_xpos``;
2. ``start``: a leg actuator with MuJoCo's first-order dynamics (``dyntype="filter"``) gets
   the first command as its activation;
3. ``advance``: per plant step the applied forces into ``ctrl`` and the disturbance into
   ``qfrc_applied`` (slide dofs), MuJoCo's C ``mj_step`` with the warning counters (a live
   view of ``data.warning.number``) compared after EVERY step, then ``mj_kinematics``, ``mj_comPos``, ``mj_comVel`` and
   ``mj_objectVelocity`` (the state read), and the state checks of every plant
   (non-finite ``qpos`` / ``qvel``, then :func:`rps3_mj.sim.status.state_status` with det J_x
   of the plant's parameters at the state read and the loop gap, then the slide range);
4. ``finish`` (a warning counter set at the end fails the run) and ``gap``.

The plant's record is a few named records (``MjRun``, ``Indices``, ``Check``: NamedTuples
numba reads by field). MuJoCo's functions are called from the compiled code through
:mod:`rps3_mj.mj.native` (the one module that touches MuJoCo's C ABI: libmujoco's symbols,
the model / data addresses, the enum values, the version check), so a control
period costs no Python at all and threads scale: each of ``threads`` threads runs a
contiguous chunk of runs to the end (runs never interact), taking the GIL only between blocks
of ~1 % of the horizon (where the main thread reports ``progress``).

What differs from the general loop: ``arctan2`` is libm's here and numpy's (SIMD) there; they
may differ by one unit in the last place, so the samples agree to rounding
(``tests/test_mujoco_rollout.py`` compares them to 1e-12; measured equal on the nominal
runs). The clock check after each period of the general loop (a reset by MuJoCo) is done per block here;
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

from rps3_mj.mj import native
from rps3_mj.model import core
from rps3_mj.sim import period, status
from rps3_mj.sim.lockstep import LoopOutput, LoopSpec
from rps3_mj.sim.plants import MujocoBatch, Plant, Sensor
from rps3_mj.sim.scenario import Disturbance
from rps3_mj.sim.status import Failure, Status

__all__ = ["Check", "Indices", "MjPlant", "MjRun", "available", "plant", "run", "supports"]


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
    act: NDArray  #: ``data.act`` (actuator activations; empty without actuator dynamics)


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
    act_adr: NDArray  #: (3,) each leg actuator's activation address (-1: none)


class Check(NamedTuple):
    """What the state check of one run needs: the plant's core parameters and flags, det J_x
    at x0 and the run's :data:`rps3_mj.sim.status.LIMITS` record (array of one)."""

    par: NDArray
    flags: int
    det0: float
    limits: NDArray
    buf: NDArray  #: (core.ROWS, 1) scratch of the core


class MjPlant(NamedTuple):
    """One run of the MuJoCo plant as the period's kernel sees it."""

    mj: MjRun
    ix: Indices
    check: Check
    dt: float  #: the plant step (s)


_RUNNING = int(Status.RUNNING)
_DONE = int(Status.DONE)
_STATE_NONFINITE = int(Status.STATE_NONFINITE)
_MUJOCO_WARNING = int(Status.MUJOCO_WARNING)
_SLIDE_RANGE = int(Status.SLIDE_RANGE)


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
    if not all(period.compiled_law(c) for c in spec.controllers):
        return False
    if not all(isinstance(d, Disturbance) for d in spec.disturbances):
        return False
    return available()


# --------------------------------------------------------------------------------------------
# the kernel
# --------------------------------------------------------------------------------------------
_state_terms: Any = None  # rps3_mj.mj.state.task_state_terms (imports MuJoCo: bound on first use)


def _task_state(mj, p, true):
    """x, x' of body p into rows 0, 1 of ``true`` from its frame and world velocity, one run
    (compiled): :func:`rps3_mj.mj.state.task_state_terms`, the formula of
    ``task_state_from_frames``."""
    xmat, xpos, vel = mj.xmat, mj.xpos, mj.vel
    f, t, z, fd, td, zd = _state_terms(
        xmat[p, 2], xmat[p, 5], xmat[p, 8], xpos[p, 2], vel[0], vel[1], vel[2], vel[5]
    )
    true[0, 0], true[0, 1], true[0, 2] = f, t, z
    true[1, 0], true[1, 1], true[1, 2] = fd, td, zd


def _dist2(site, a, b):
    """Squared distance (m^2) of sites a and b."""
    gx = site[a, 0] - site[b, 0]
    gy = site[a, 1] - site[b, 1]
    gz = site[a, 2] - site[b, 2]
    return gx * gx + gy * gy + gz * gz


def _gap(plant, j):
    """The largest leg-tip to ball-joint distance (m) (NaN if any is NaN)."""
    site, tip, ball = plant.mj.site, plant.ix.tip, plant.ix.ball
    d0 = _dist2(site, tip[0], ball[0])
    d1 = _dist2(site, tip[1], ball[1])
    d2 = _dist2(site, tip[2], ball[2])
    if d0 != d0 or d1 != d1 or d2 != d2:
        return math.nan
    return math.sqrt(max(d0, max(d1, d2)))


def _read(plant, j, k, true):
    """x, x' from the platform's frame, l and S from the slide joints."""
    mj, ix = plant.mj, plant.ix
    _task_state(mj, ix.platform, true)
    for c in range(3):
        true[2, c] = mj.qpos[ix.slide_qpos[c]]
        true[3, c] = mj.qvel[ix.slide_dof[c]]


def _check(plant, true, info):
    """The state check after a period (rps3_mj.sim.status.state_status; non-finite qpos /
    qvel first, the slide range last, as MujocoBatch's); the values into ``info``."""
    mj, ix, chk = plant.mj, plant.ix, plant.check
    gap = _gap(plant, 0)
    info[12] = gap
    for c in range(3):
        info[c] = true[0, c]
        info[3 + c] = true[1, c]
        info[6 + c] = mj.qpos[ix.slide_qpos[c]]
    for q in range(mj.qpos.shape[0]):
        if not math.isfinite(mj.qpos[q]):
            return _STATE_NONFINITE
    for q in range(mj.qvel.shape[0]):
        if not math.isfinite(mj.qvel[q]):
            return _STATE_NONFINITE
    code = status.task_status(true[0], true[1])
    if code != _RUNNING:
        return code
    buf = chk.buf
    core.fill_kernel(
        chk.par, 0, true[0:1], true[1:2], true[1:2], 0, core.MODE_TASK, chk.flags, buf, 0
    )
    l = (info[6], info[7], info[8])
    code = status.state_status(
        true[0], true[1], l, buf[core.O_DET, 0], chk.det0, gap, chk.limits[0]
    )
    if code != _RUNNING:
        return code
    for c in range(3):
        lc = l[c]
        if ix.limited[c] != 0 and (lc < ix.slide_range[c, 0] or lc > ix.slide_range[c, 1]):
            return _SLIDE_RANGE
    return _RUNNING


def _start(plant, j, F):
    """A leg actuator with a first-order lag (``dyntype="filter"``) starts at the first
    command: its activation (N) set to F."""
    mj, ix = plant.mj, plant.ix
    for c in range(3):
        a = ix.act_adr[c]
        if a >= 0:
            mj.act[a] = F[c]


def _advance(plant, j, U, D, values):
    """One control period of MuJoCo: per step the applied forces into ``ctrl`` and the
    disturbance into ``qfrc_applied`` (slide dofs), ``mj_step`` and the warning counters
    compared; then the state read (mj_kinematics, mj_comPos, mj_comVel, mj_objectVelocity)
    and :func:`_check`."""
    mj, ix = plant.mj, plant.ix
    for w in range(mj.warn.shape[0]):
        mj.before[w] = mj.warn[w]
    for i in range(U.shape[0]):
        for c in range(3):
            mj.ctrl[ix.actuators[c]] = U[i, c]
            mj.qfrc[ix.slide_dof[c]] = D[i, c]
        native.mj_step(mj.model, mj.data)
        for w in range(mj.warn.shape[0]):
            if mj.warn[w] > mj.before[w]:
                return _MUJOCO_WARNING
    native.mj_kinematics(mj.model, mj.data)
    native.mj_com_pos(mj.model, mj.data)
    native.mj_com_vel(mj.model, mj.data)
    native.mj_object_velocity(
        mj.model,
        mj.data,
        np.int32(native.OBJ_BODY),
        np.int32(ix.platform),
        mj.vel.ctypes.data,
        np.int32(0),  # flg_local = 0: the world frame
    )
    true = np.empty((4, 3))
    _task_state(mj, ix.platform, true)
    return _check(plant, true, values)


def _finish(plant, j):
    """DONE, or MUJOCO_WARNING if any warning counter is set at the end (all named)."""
    mj = plant.mj
    for w in range(mj.warn.shape[0]):
        mj.before[w] = 0
    for w in range(mj.warn.shape[0]):
        if mj.warn[w] > 0:
            return _MUJOCO_WARNING
    return _DONE


_JITABLE: list[Any] = [_task_state, _dist2, _gap, _read, _start, _check, _advance, _finish]


@functools.cache
def plant() -> period.Plant:
    """The MuJoCo plant's functions for :func:`rps3_mj.sim.period.kernel` (registers them
    with numba; binds MuJoCo's C functions)."""
    from rps3_mj.mj import state
    from rps3_mj.model import jit

    if native.library() is None:
        raise RuntimeError(
            "MuJoCo's shared library was not found: the compiled MuJoCo loop "
            "is unavailable (use the general loop)"
        )
    status.register_jitables()
    globals()["_state_terms"] = state.task_state_terms
    jit.register([state.task_state_terms])
    jit.register(_JITABLE)
    native.declare()
    return period.Plant(
        _read,
        _start,
        _advance,
        _finish,
        _gap,
        (core, status, state, native, sys.modules[__name__]),
    )


# --------------------------------------------------------------------------------------------
# the loop over runs and threads
# --------------------------------------------------------------------------------------------
def _plants(spec: LoopSpec, sim: MujocoBatch) -> list[MjPlant]:
    """The kernel's plant record of every live run."""
    lims = status.limits(list(spec.params))
    runs = []
    for j in range(spec.size):
        plant_j = sim.plants[j]
        m, d, ix = plant_j.model, plant_j.data, plant_j.index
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
            d.act,
        )
        indices = Indices(  # type: ignore[call-arg]  # mypy cannot count the unpacked six
            int(ix.platform),
            *(np.ascontiguousarray(a, dtype=np.int64) for a in (*ints, ix.slide_limited)),
            np.ascontiguousarray(ix.slide_range, dtype=float),
            np.ascontiguousarray(m.actuator_actadr[ix.actuators], dtype=np.int64),
        )
        check = Check(
            np.array(pm.kpar, order="C"),
            core.LEGS if pm.has_legs else 0,
            float(sim.initial_det[j]),
            lims[j : j + 1],
            np.empty((core.ROWS, 1)),
        )
        runs.append(MjPlant(mj, indices, check, float(spec.dt)))
    return runs


def _drive(
    blocks: list[tuple[int, int]],
    chunks: list[NDArray[np.int64]],
    advance: Any,
    live: Any,
    report: Any,
) -> None:
    """Every block of control periods ``(k0, k1)`` for the live runs of each chunk, one thread
    per chunk (runs never interact; each thread takes the GIL only between blocks), with
    ``report(block)`` called by the calling thread, in block order, once every chunk has
    finished that block; an exception in a thread stops all and is raised here."""
    if len(chunks) == 1:
        for bi, (k0, k1) in enumerate(blocks):
            if not any(live(int(j)) for j in chunks[0]):
                break
            for j in chunks[0]:
                if live(int(j)):
                    advance(int(j), k0, k1)
            report(bi)
        return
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
                    if live(int(j)):
                        advance(int(j), k0, k1)
                with cond:
                    done[w] = bi + 1
                    cond.notify_all()
        except BaseException as exc:  # noqa: BLE001 - re-raised by the calling thread
            errors.append(exc)
            stop.set()
            with cond:
                done[w] = len(blocks)
                cond.notify_all()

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


def run(spec: LoopSpec, out: LoopOutput) -> None:
    """Run the live runs of ``spec`` to the end (or their divergence) and write ``out``, as
    the general loop does (same samples to rounding, statuses, messages, divergence times,
    saturated counts, progress calls)."""
    the_plant = plant()
    L, n_ctrl, n_sub, cdt = spec.size, spec.n_ctrl, spec.n_sub, spec.control_dt
    n = n_ctrl + 1
    sim = MujocoBatch(
        list(spec.params),
        spec.x0,
        spec.xd0,
        dt=spec.dt,
        models=list(spec.models),
        threads=1,
        actuator_tau=spec.actuator_tau,
    )
    out.integrator = "mujoco:" + str(int(sim.model.opt.integrator))
    report_every = max(1, n_ctrl // 100)
    blocks = [(k0, min(n, k0 + report_every)) for k0 in range(0, n, report_every)]
    grid, laws, act, inp, outs, per_slice = period.setup(spec, out, report_every)
    kernels = {}
    for c in spec.controllers:
        fn = c.law_spec().function
        if fn not in kernels:
            kernels[fn] = period.kernel(fn, the_plant)
    kern_of = [kernels[c.law_spec().function] for c in spec.controllers]
    plants = _plants(spec, sim)
    ints = outs.ints
    i_act, i_code, i_fk = (period.INTS.index(k) for k in ("active", "code", "fail_k"))
    last_k = np.full(L, n_ctrl, dtype=np.int64)  # last control period each run started

    def fail(j: int, k: int, msg: str) -> None:
        last_k[j] = k
        ints[j, i_act] = 0
        out.fail(spec, j, k * cdt, msg)

    def advance(j: int, k0: int, k1: int) -> None:
        if per_slice:
            period.fill_disturbance(spec, inp, j, k0, k1)
        d = sim.plants[j].data
        t_start = d.time
        kern_of[j](j, j + 1, k0, k1, grid, plants[j], laws, act, inp, outs)
        code = Status(int(ints[j, i_code]))
        if ints[j, i_act] == 1 or code is Status.DONE:
            steps = (min(k1, n_ctrl) - k0) * n_sub
            if abs(d.time - (t_start + steps * spec.dt)) > 1e-9 * max(1.0, steps):
                msg = status.message(Failure(Status.MUJOCO_RESET), spec.params[j])
                fail(j, min(k1, n_ctrl + 1) - 1, msg)
            return
        v = outs.values[j]
        names = ", ".join(sim.plants[j].index.new_warnings(plants[j].mj.before, d))
        failure = Failure(code, x=v[0:3], xd=v[3:6], l=v[6:9], F=v[9:12], gap=v[12], names=names)
        fail(j, int(ints[j, i_fk]), status.message(failure, spec.params[j]))

    def live(j: int) -> bool:
        return bool(out.active[j]) and bool(ints[j, i_act])

    nthreads = min(L, os.cpu_count() or 1) if spec.threads is None else spec.threads
    nthreads = max(1, min(int(nthreads), L))
    chunks = [c for c in np.array_split(np.arange(L), nthreads) if c.size]
    progress = spec.progress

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
        _drive(blocks, chunks, advance, live, report)
    finally:
        rows = spec.run
        out.samples[rows] = ints[:, period.INTS.index("samples")]
        out.saturated[rows] += ints[:, period.INTS.index("saturated")]
        sim.close()
