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
   ``mj_objectVelocity`` (the state read), and the state checks (finite, slide range,
   workspace, leg stroke).

MuJoCo's functions are called from the compiled code through the symbols of MuJoCo's own
shared library (the ``libmujoco`` the ``mujoco`` package ships and has loaded; the model and
data are passed as the addresses of the bindings' ``mjModel`` / ``mjData``), so a control
period costs no Python at all and threads scale: each of ``threads`` threads runs a
contiguous chunk of runs to the end (runs never interact), taking the GIL only between blocks
of ~1 % of the horizon (where the main thread reports ``progress``).

What differs from the general loop: ``arctan2`` is libm's here and numpy's (SIMD) there; they
differ by one unit in the last place for a few percent of the arguments, so the samples agree
to rounding (``tests/test_mujoco_rollout.py`` compares them to 1e-12), not bit for bit. The
clock check after each period of the general loop (a reset by MuJoCo) is done per block here;
a reset always raises a warning counter first (MuJoCo's ``mj_check*``), which is caught per
step by both loops.

The failure messages are those of :class:`~rps3_mj.sim.plants.MujocoBatch`. Importing this
module imports neither numba nor MuJoCo.
"""

from __future__ import annotations

import functools
import glob
import math
import os
import sys
import threading
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from rps3_mj.control import controllers
from rps3_mj.control.controllers import FeedbackLinearization, SlidingModeController
from rps3_mj.model import core
from rps3_mj.sim.lockstep import LoopOutput, LoopSpec
from rps3_mj.sim.plants import MujocoBatch, Plant, Sensor, stroke_message, task_state_message
from rps3_mj.sim.scenario import Disturbance, disturbance_values

__all__ = ["RECORDED", "available", "kernel", "run", "supports"]

#: The 3-wide recorded fields, in the order of the kernel's record tuple; ``loop_violation``
#: (1 wide) is passed apart.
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

# kernel status codes (the kernel's return value); OK: the block ran to its end
_OK, _DONE, _FORCE, _FINISH, _WARN, _NONFINITE, _RANGE, _TASK, _STROKE = range(9)
# layout of the per-run int64 index array
_I_PLATFORM, _I_SQPOS, _I_SDOF, _I_ACT, _I_TIP, _I_BALL, _I_LIMITED = 0, 1, 4, 7, 10, 13, 16
_NIDX = 19
# per-run options (int64): block, horizon and switches
_O_K0, _O_K1, _O_NCTRL, _O_NSUB, _O_NOISE, _O_DZERO, _O_LIMITED, _O_DOFF, _O_ROW = range(9)
_NOPT = 9
# per-run float parameters
_F_RANGE, _F_FLIM, _F_LMIN, _F_LMAX = 0, 6, 7, 8
_NFPAR = 9


# --------------------------------------------------------------------------------------------
# MuJoCo's shared library
# --------------------------------------------------------------------------------------------
_PATTERNS = ("libmujoco.so*", "libmujoco*.dylib", "mujoco*.dll")
_SYMBOLS = ("mj_step", "mj_kinematics", "mj_comPos", "mj_comVel", "mj_objectVelocity")


@functools.cache
def _library() -> str | None:
    """Path of the MuJoCo shared library the ``mujoco`` package uses, made visible to numba's
    linker (``llvmlite.binding.load_library_permanently``); None if it cannot be found or
    lacks a symbol the kernel calls."""
    import ctypes

    import mujoco

    folder = os.path.dirname(mujoco.__file__)
    paths = sorted(p for pat in _PATTERNS for p in glob.glob(os.path.join(folder, pat)))
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
            if not all(hasattr(lib, s) for s in _SYMBOLS):
                continue
            import llvmlite.binding as ll

            ll.load_library_permanently(path)
        except OSError:
            continue
        return path
    return None


def available() -> bool:
    """True when the compiled loop can run here: numba is the core's active backend and
    MuJoCo's shared library exposes the functions the kernel calls."""
    return core.active_backend() == "numba" and _library() is not None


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
def _task_state(xmat, xpos, vel, p, x, xd):
    """x, x' (1, 3) of body p from its frame and world velocity, one run (compiled):
    :func:`rps3_mj.mj.state.task_state_terms`, the formula of ``task_state_from_frames``."""
    f, t, z, fd, td, zd = _state_terms(
        xmat[p, 2], xmat[p, 5], xmat[p, 8], xpos[p, 2], vel[0], vel[1], vel[2], vel[5]
    )
    x[0, 0], x[0, 1], x[0, 2] = f, t, z
    xd[0, 0], xd[0, 1], xd[0, 2] = fd, td, zd


# MuJoCo's C functions as numba externals (declared by _declare_mujoco on first use; module
# globals, not closure values: numba keys its cache on the pickled closure, and numba types
# pickle with a per-process type code, which would make every process a cache miss)
_mj_step = _mj_kinematics = _mj_com_pos = _mj_com_vel = _mj_object_velocity = cast(Any, None)
_state_terms = cast(
    Any, None
)  # rps3_mj.mj.state.task_state_terms (imports MuJoCo: bound on first use)


def _declare_mujoco() -> None:
    from numba.core import types

    from rps3_mj.mj import state

    g = globals()
    g["_state_terms"] = state.task_state_terms
    vp = types.intp  # mjModel*, mjData*, mjtNum* as addresses (the same ABI as a pointer)
    for name, symbol in (
        ("_mj_step", "mj_step"),
        ("_mj_kinematics", "mj_kinematics"),
        ("_mj_com_pos", "mj_comPos"),
        ("_mj_com_vel", "mj_comVel"),
    ):
        g[name] = types.ExternalFunction(symbol, types.void(vp, vp))
    g["_mj_object_velocity"] = types.ExternalFunction(
        "mj_objectVelocity", types.void(vp, vp, types.int32, types.int32, vp, types.int32)
    )


def _kernel_factory(digest):
    def block(
        mp,
        dp,
        qpos,
        qvel,
        xmat,
        xpos,
        site,
        ctrl,
        qfrc,
        warn,
        vel,
        before,
        ix,
        fp,
        kind,
        sw,
        G,
        par,
        flags,
        rx,
        rxd,
        rxdd,
        noise,
        dist,
        rec,
        lv,
        want,
        opt,
        samples,
        saturated,
        info,
    ):
        """Advance one run over control periods ``opt[K0] .. opt[K1] - 1``; returns a
        status code (see the module's ``_OK`` ...) and writes the failure's values into
        ``info``."""
        if digest == 0:
            return -1
        k0, k1, n_ctrl, n_sub = opt[0], opt[1], opt[2], opt[3]
        has_noise, dist_zero, limited, doff, row = (
            opt[4] != 0,
            opt[5] != 0,
            opt[6] != 0,
            opt[7],
            opt[8],
        )
        p = ix[_I_PLATFORM]
        lo, hi = -fp[_F_FLIM], fp[_F_FLIM]
        lmin, lmax = fp[_F_LMIN], fp[_F_LMAX]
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
            _task_state(xmat, xpos, vel, p, X, XD)
            x0, x1, x2 = X[0, 0], X[0, 1], X[0, 2]
            v0, v1, v2 = XD[0, 0], XD[0, 1], XD[0, 2]
            if has_noise:
                for c in range(3):
                    X[0, c] += noise[k, 0, c]
                    XD[0, c] += noise[k, 1, c]
            for c in range(3):
                R[0, c], RD[0, c], RDD[0, c] = rx[k, c], rxd[k, c], rxdd[k, c]
            controllers.law_forces(
                kind, sw, G, 0, par, 0, flags, X, XD, R, RD, RDD, 0, st, buf, out, 0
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
                saturated[row] += 1
            # the sample (rows of this run's recorded fields)
            for c in range(3):
                d0 = 0.0 if dist_zero else dist[k - doff, 0, c]
                lc = qpos[ix[_I_SQPOS + c]]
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
                g2 = 0.0
                for leg in range(3):
                    a = ix[_I_TIP + leg]
                    b = ix[_I_BALL + leg]
                    gx = site[a, 0] - site[b, 0]
                    gy = site[a, 1] - site[b, 1]
                    gz = site[a, 2] - site[b, 2]
                    s2 = gx * gx + gy * gy + gz * gz
                    if leg == 0 or s2 > g2 or s2 != s2:
                        g2 = s2
                lv[k] = math.sqrt(g2)
            samples[row] = k + 1
            if not (math.isfinite(Fc[0]) and math.isfinite(Fc[1]) and math.isfinite(Fc[2])):
                for c in range(3):
                    info[c] = Fc[c]
                return _FORCE
            if k == n_ctrl:
                for w in range(warn.shape[0]):
                    if warn[w] > 0:
                        return _FINISH
                return _DONE
            # one control period of MuJoCo
            for c in range(3):
                ctrl[ix[_I_ACT + c]] = Fc[c]
            for w in range(warn.shape[0]):
                before[w] = warn[w]
            grew = False
            for i in range(n_sub):
                if not dist_zero:
                    for c in range(3):
                        qfrc[ix[_I_SDOF + c]] = dist[k - doff, i, c]
                _mj_step(mp, dp)
                for w in range(warn.shape[0]):
                    if warn[w] > before[w]:
                        grew = True
                if grew:
                    return _WARN
            _mj_kinematics(mp, dp)
            _mj_com_pos(mp, dp)
            _mj_com_vel(mp, dp)
            _mj_object_velocity(
                mp, dp, np.int32(1), np.int32(p), vel.ctypes.data, np.int32(0)
            )  # 1 = mjOBJ_BODY, world frame
            # the state checks of MujocoBatch.step_batch, in its order
            for q in range(qpos.shape[0]):
                if not math.isfinite(qpos[q]):
                    return _NONFINITE
            for q in range(qvel.shape[0]):
                if not math.isfinite(qvel[q]):
                    return _NONFINITE
            at_range = False
            for c in range(3):
                lc = qpos[ix[_I_SQPOS + c]]
                info[c] = lc
                if ix[_I_LIMITED + c] != 0 and (
                    lc < fp[_F_RANGE + 2 * c] or lc > fp[_F_RANGE + 2 * c + 1]
                ):
                    at_range = True
            if at_range:
                return _RANGE
            _task_state(xmat, xpos, vel, p, X, XD)
            finite = True
            for c in range(3):
                info[3 + c] = X[0, c]
                info[6 + c] = XD[0, c]
                if not (math.isfinite(X[0, c]) and math.isfinite(XD[0, c])):
                    finite = False
            if not (finite and X[0, 2] > 0.0 and math.cos(X[0, 0]) + math.cos(X[0, 1]) > 0.0):
                return _TASK
            for c in range(3):
                lc = info[c]
                if not (lc >= lmin and lc <= lmax):
                    return _STROKE
        return _OK

    return block


@functools.cache
def kernel() -> Any:
    """The compiled block kernel (numba; compiled, or loaded from numba's cache keyed on the
    sources of this module, the controllers, the core and :mod:`rps3_mj.mj.state`, on first
    use)."""
    from rps3_mj.mj import state
    from rps3_mj.model import jit

    if _library() is None:
        raise RuntimeError(
            "MuJoCo's shared library was not found: the compiled MuJoCo loop "
            "is unavailable (use the general loop)"
        )
    controllers.register_jitables()
    jit.register([state.task_state_terms, _task_state])
    _declare_mujoco()
    return jit.compile_cached(_kernel_factory, (core, controllers, state, sys.modules[__name__]))


# --------------------------------------------------------------------------------------------
# the loop over runs and threads
# --------------------------------------------------------------------------------------------
def _index_row(ix: Any) -> NDArray[np.int64]:
    row = np.zeros(_NIDX, dtype=np.int64)
    row[_I_PLATFORM] = ix.platform
    row[_I_SQPOS : _I_SQPOS + 3] = ix.slide_qpos
    row[_I_SDOF : _I_SDOF + 3] = ix.slide_dof
    row[_I_ACT : _I_ACT + 3] = ix.actuators
    row[_I_TIP : _I_TIP + 3] = ix.tip_sites
    row[_I_BALL : _I_BALL + 3] = ix.ball_sites
    row[_I_LIMITED : _I_LIMITED + 3] = ix.slide_limited
    return row


def _law_flags(ctrls: list[Any]) -> list[int]:
    """Per run, the core flags the general loop's fused controller of its kind uses (LEGS if
    any controller of the same kind and switching function has legs with mass)."""

    def key(c: Any) -> Any:
        return ("fl",) if type(c) is FeedbackLinearization else ("smc", c.gains.switching)

    legs: dict[Any, bool] = {}
    for c in ctrls:
        legs[key(c)] = legs.get(key(c), False) or c.kernel_args()[3].has_legs
    return [core.LEGS if legs[key(c)] else 0 for c in ctrls]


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
    dummy3 = np.zeros((1, 3))
    dummy1 = np.zeros(1)
    want = np.array(
        [name in out.rec for name in RECORDED] + ["loop_violation" in out.rec], dtype=np.bool_
    )
    limited = bool(np.isfinite(spec.force_limit).any())
    flags = _law_flags(list(spec.controllers))
    args: list[list[Any]] = []
    dist_own: dict[int, tuple[Disturbance, NDArray[np.float64]]] = {}
    for j in range(L):
        plant = sim.plants[j]
        m, d, ix = plant.model, plant.data, plant.index
        b = int(spec.run[j])
        kind, sw, G, cm = spec.controllers[j].kernel_args()
        ref = spec.ref_tab[int(spec.ref_of[j])]
        rx, rxd, rxdd = (
            np.ascontiguousarray(getattr(ref, a), dtype=float) for a in ("x", "xd", "xdd")
        )
        fp = np.zeros(_NFPAR)
        fp[_F_RANGE : _F_RANGE + 6] = ix.slide_range.reshape(-1)
        fp[_F_FLIM] = spec.force_limit[j]
        p = spec.params[j]
        fp[_F_LMIN] = -math.inf if p.l_min is None else p.l_min
        fp[_F_LMAX] = math.inf if p.l_max is None else p.l_max
        if spec.dist_zero:
            dist = np.zeros((1, n_sub, 3))
        elif spec.dist_tab is not None:
            dist = np.ascontiguousarray(spec.dist_tab[int(spec.dist_of[j])])
        else:  # many distinct disturbances: this run's rows per block
            dist = np.zeros((report_every, n_sub, 3))
            dist_own[j] = (spec.disturbances[j], dist)
        noise = np.zeros((1, 2, 3)) if spec.noise is None else np.ascontiguousarray(spec.noise[j])
        rec = tuple(out.rec[name][b] if name in out.rec else dummy3 for name in RECORDED)
        lv = out.rec["loop_violation"][b] if "loop_violation" in out.rec else dummy1
        opt = np.array(
            [0, 0, n_ctrl, n_sub, spec.noise is not None, spec.dist_zero, limited, 0, b],
            dtype=np.int64,
        )
        vel = np.array(sim.frames.vel[j], dtype=float)
        before = np.zeros(d.warning.number.shape[0], dtype=d.warning.number.dtype)
        info = np.zeros(9)
        args.append(
            [
                m._address,
                d._address,
                d.qpos,
                d.qvel,
                d.xmat,
                d.xpos,
                d.site_xpos,
                d.ctrl,
                d.qfrc_applied,
                d.warning.number,
                vel,
                before,
                _index_row(ix),
                fp,
                kind,
                sw,
                G,
                cm.kpar,
                flags[j],
                rx,
                rxd,
                rxdd,
                noise,
                dist,
                rec,
                lv,
                want,
                opt,
                out.samples,
                out.saturated,
                info,
            ]
        )
    last_k = np.full(L, n_ctrl, dtype=np.int64)  # last control period each run started

    def fail(j: int, k: int, msg: str) -> None:
        last_k[j] = k
        out.fail(spec, j, k * cdt, msg)

    def advance(j: int, k0: int, k1: int) -> None:
        a = args[j]
        opt = a[27]
        opt[_O_K0], opt[_O_K1] = k0, k1
        if j in dist_own:
            dst, tab = dist_own[j]
            opt[_O_DOFF] = k0
            tab[: k1 - k0] = disturbance_values((dst,), t_grid[k0:k1, None] + sub_t)[0]
        d = sim.plants[j].data
        t_start = d.time
        code = fn(*a)
        if code in (_OK, _DONE):
            steps = (min(k1, n_ctrl) - k0) * n_sub
            if abs(d.time - (t_start + steps * spec.dt)) > 1e-9 * max(1.0, steps):
                fail(j, min(k1, n_ctrl + 1) - 1, "MuJoCo reset the simulation (bad qacc/qpos/qvel)")
            return
        k = int(out.samples[int(spec.run[j])]) - 1
        info = a[30]
        ix = sim.plants[j].index
        if code == _FORCE:
            msg = f"controller returned non-finite forces {info[:3].tolist()}"
        elif code == _FINISH:
            names = ix.new_warnings(np.zeros(len(d.warning.number), int), d)
            msg = f"MuJoCo warning: {', '.join(names)}"
        elif code == _WARN:
            msg = f"MuJoCo warning: {', '.join(ix.new_warnings(a[11], d))}"
        elif code == _NONFINITE:
            msg = "MuJoCo state became non-finite"
        elif code == _RANGE:
            msg = f"leg reached its slide range: l = {info[:3].tolist()}"
        elif code == _TASK:
            msg = task_state_message(info[3:6].copy(), info[6:9].copy())
        elif code == _STROKE:
            msg = stroke_message(info[:3].copy(), spec.params[j]) or "leg out of stroke"
        else:  # pragma: no cover - the kernel returns the codes above only
            raise RuntimeError(f"compiled MuJoCo loop returned status {code}")
        fail(j, k, msg)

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
