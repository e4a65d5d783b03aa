"""The closed loop's control period, written once: sensing, the law, the limits, the actuation,
the disturbance, the plant, the recording and the state checks.

Both compiled loops (:mod:`rps3_mj.sim.analytic_rollout` and :mod:`rps3_mj.sim.mujoco_rollout`)
run the kernel of this module; they differ only in the PLANT they pass, a record and four
functions (numba jitables) with the same signatures:

* ``read(plant, j, k, true)``: the true state of run j at sample k into ``true`` (4, 3):
  x (rad, rad, m), x' (rates), leg lengths l (m), leg rates S (m/s);
* ``advance(plant, j, U, D, values)``: ``n_sub`` plant steps of ``dt`` with the applied leg
  forces U (n_sub, 3) (N, per step) and the disturbance D (n_sub, 3) (N) added to them, then
  the state check of every plant (:func:`rps3_mj.sim.status.state_status`); returns a
  :class:`~rps3_mj.sim.status.Status` code and on a failure the values its message needs
  (x, x', l, F, gap: ``values`` (13,));
* ``start(plant, j, F)``: called once, with the first command F (3,) (N): the actuators'
  state (a first-order actuator lag starts at F: the platform was held at x0 by it);
* ``finish(plant, j)``: the status of a run that reached its last sample (DONE, or what the
  plant found wrong at the end);
* ``gap(plant, j)``: the loop-closure gap (m) now (NaN where the loops are closed by
  construction).

Per run and control period k (t_k = k control_dt), in this order:

1. **sensing**: ``meas`` = the true state, plus the run's additive noise row k on x and x'
   (``Inputs.noise``), the leg lengths quantised to the encoder resolution (``l_q = res
   round(l / res)``, the rate then the backward difference of ``l_q`` over the control
   period; the true rate at k = 0);
2. **the law**: ``law(meas, ref, gains, model, mem, out)`` (:mod:`rps3_mj.control.law`, the
   only door) with the run's gains row, its controller model and memory;
3. **the force limit** ``|F_i| <= force_limit`` (N) (the saturated samples are counted);
4. **recording** sample k (the fields of :data:`rps3_mj.sim.lockstep.RECORDED`, the loop gap);
   a non-finite force ends the run (``FORCE_NONFINITE``), the last sample ends it (``finish``);
5. **actuation**, per plant step s = k n_sub + i: the command of the control instant
   ``floor((s - n_delay) / n_sub)`` (zero-order hold and a delay of ``n_delay`` plant steps;
   before the first command has arrived the actuators hold the command of t = 0, as if the
   controller had held the platform at x0 before the run), then the force-rate limit
   ``|u_s - u_{s-1}| <= rate dt`` (N per step);
6. **the plant**: ``advance`` (with the disturbance rows of period k: the table of
   :func:`rps3_mj.sim.scenario.disturbance_values`, the one formula).

The kernel is compiled once per law function and plant (:func:`kernel`; a run compiles only
the laws it runs), cached on disk by
:func:`rps3_mj.model.jit.compile_cached`. Importing this module does not import numba.
"""

from __future__ import annotations

import functools
import inspect
import math
import sys
from collections.abc import Callable
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from rps3_mj.control import law as law_api
from rps3_mj.control.controllers import FeedbackLinearization, SlidingModeController
from rps3_mj.model import core
from rps3_mj.sim import status
from rps3_mj.sim.status import Status

__all__ = [
    "DIST_TABLE",
    "DIST_ZERO",
    "INTS",
    "Actuation",
    "Grid",
    "Inputs",
    "LawRows",
    "Plant",
    "Recording",
    "actuate",
    "actuation",
    "compiled_law",
    "failures",
    "fill_disturbance",
    "kernel",
    "law_rows",
    "recording",
    "setup",
]

#: Columns of ``Recording.ints`` (per live run): active, status code, sample of the failure,
#: samples written, saturated samples.
INTS = ("active", "code", "fail_k", "samples", "saturated")
_ACT, _CODE, _FK, _NS, _SAT = range(len(INTS))
#: Disturbance modes: none, or the rows ``dist[dist_of[j], k - koff]`` (N).
DIST_ZERO, DIST_TABLE = 0, 1

_RUNNING = int(Status.RUNNING)
_FORCE_NONFINITE = int(Status.FORCE_NONFINITE)


class Grid(NamedTuple):
    """The time grid and switches shared by the runs of one kernel call."""

    n_ctrl: int  #: control periods (N = n_ctrl + 1 samples)
    n_sub: int  #: plant steps per control period
    dt: float  #: plant step (s)
    control_dt: float  #: control period (s)
    n_delay: int  #: measurement-to-actuation delay (plant steps)
    limited: bool  #: some run has a force limit
    rate_limited: bool  #: some run has a force-rate limit
    quantised: bool  #: some run has an encoder resolution
    has_noise: bool  #: ``Inputs.noise`` is given
    dist_mode: int  #: :data:`DIST_ZERO` or :data:`DIST_TABLE`


class LawRows(NamedTuple):
    """The runs' laws (row j: live run j): gains rows (L, n_g) padded, memory (L, n_m), the
    controller models' core rows (L, P) and flags (L,), the force limits (L,) (N, inf: none)."""

    gains: NDArray[np.float64]
    mem: NDArray[np.float64]
    par: NDArray[np.float64]
    flags: NDArray[np.int64]
    force_limit: NDArray[np.float64]


class Actuation(NamedTuple):
    """The actuation and sensing effects per run: force-rate limit (L,) (N/s, inf: none),
    encoder resolution (L,) (m, 0: none), the commands of the last control instants
    (L, n_hist, 3) (N), the last applied forces (L, 3) (N), the last quantised leg lengths
    (L, 3) (m)."""

    rate: NDArray[np.float64]
    resolution: NDArray[np.float64]
    history: NDArray[np.float64]
    applied: NDArray[np.float64]
    lq: NDArray[np.float64]


class Inputs(NamedTuple):
    """Reference tables (n_ref, N, 3) x3 and each run's table ``ref_of`` (L,); additive
    sensor noise (L or 1, N, 2, 3); disturbance rows (n_d, K, n_sub, 3), each run's row
    ``dist_of`` (L,) and the first period of each run's rows ``koff`` (L,)."""

    rx: NDArray[np.float64]
    rxd: NDArray[np.float64]
    rxdd: NDArray[np.float64]
    ref_of: NDArray[np.int64]
    noise: NDArray[np.float64]
    dist: NDArray[np.float64]
    dist_of: NDArray[np.int64]
    koff: NDArray[np.int64]


class Recording(NamedTuple):
    """The recorded fields (:data:`rps3_mj.sim.lockstep.RECORDED` order, (B, N, 3) each), the
    loop gap (B, N), which of the 13 are wanted, each live run's batch row (L,), the per-run
    integers (L, len(INTS)) and the failure values (L, 13): x, x', l, F, gap."""

    rec: tuple
    lv: NDArray[np.float64]
    want: NDArray[np.bool_]
    rows: NDArray[np.int64]
    ints: NDArray[np.int64]
    values: NDArray[np.float64]


class Plant(NamedTuple):
    """A plant as the kernel sees it: its four jitables (module docstring) and the modules
    whose sources they depend on (the cache key)."""

    read: Callable[..., None]
    start: Callable[..., None]
    advance: Callable[..., int]
    finish: Callable[..., int]
    gap: Callable[..., float]
    deps: tuple[ModuleType, ...]


# --------------------------------------------------------------------------------------------
# the period's steps (numba jitables, typed once per process, inlined by LLVM into each kernel)
# --------------------------------------------------------------------------------------------
def _sense(j, k, grid, act, inp, true, meas):
    """Steps 1: ``meas`` from the true state, the noise row and the encoder resolution."""
    for r in range(4):
        for c in range(3):
            meas[r, c] = true[r, c]
    if grid.has_noise:
        ni = 0 if inp.noise.shape[0] == 1 else j
        for c in range(3):
            meas[0, c] += inp.noise[ni, k, 0, c]
            meas[1, c] += inp.noise[ni, k, 1, c]
    if grid.quantised:
        res = act.resolution[j]
        if res > 0.0:
            for c in range(3):
                q = res * np.round(true[2, c] / res)
                if k > 0:
                    meas[3, c] = (q - act.lq[j, c]) / grid.control_dt
                act.lq[j, c] = q
                meas[2, c] = q


def _limit(j, grid, laws, out, F):
    """Step 3: the force limit on F (3,) in place; counts a saturated sample."""
    if not grid.limited:
        return
    lim = laws.force_limit[j]
    sat = False
    for c in range(3):
        f = F[c]
        if f != f:  # NaN counts as clipped, as numpy's Fc != F
            sat = True
            continue
        v = min(max(f, -lim), lim)
        if v != f:
            sat = True
        F[c] = v
    if sat:
        out.ints[j, _SAT] += 1


def _record(j, k, inp, out, true, ref, lout, F, D, gap):
    """Step 4: sample k of run j into its rows of the wanted fields (RECORDED order; each
    field by a constant index: a tuple indexed at run time copies its array per write)."""
    rec, want, row = out.rec, out.want, out.rows[j]
    for c in range(3):
        xc = true[0, c]
        vc = true[1, c]
        if want[0]:
            rec[0][row, k, c] = xc
        if want[1]:
            rec[1][row, k, c] = vc
        if want[2]:
            rec[2][row, k, c] = ref[0, c]
        if want[3]:
            rec[3][row, k, c] = ref[1, c]
        if want[4]:
            rec[4][row, k, c] = xc - ref[0, c]
        if want[5]:
            rec[5][row, k, c] = vc - ref[1, c]
        if want[6]:
            rec[6][row, k, c] = F[c]
        if want[7]:
            rec[7][row, k, c] = D[0, c]
        if want[8]:
            rec[8][row, k, c] = lout[1, c]
        if want[9]:
            rec[9][row, k, c] = lout[2, c]
        if want[10]:
            rec[10][row, k, c] = lout[3, c]
        if want[11]:
            rec[11][row, k, c] = true[2, c]
    if want[12]:
        out.lv[row, k] = gap
    out.ints[j, _NS] = k + 1


def actuate(j, k, grid, act, F, U):
    """Step 5: the applied forces U (n_sub, 3) of period k from the commands (delay, hold,
    force-rate limit)."""
    n_sub = grid.n_sub
    hist = act.history[j]
    n_hist = hist.shape[0]
    slot = k % n_hist
    for c in range(3):
        hist[slot, c] = F[c]
        if k == 0:
            act.applied[j, c] = F[c]
            for m in range(n_hist):
                hist[m, c] = F[c]
    step = act.rate[j] * grid.dt
    for i in range(n_sub):
        m = (k * n_sub + i - grid.n_delay) // n_sub
        if m < 0:
            m = 0
        src = m % n_hist
        for c in range(3):
            u = hist[src, c]
            if grid.rate_limited:
                prev = act.applied[j, c]
                u = prev + min(max(u - prev, -step), step)
            act.applied[j, c] = u
            U[i, c] = u


def _disturbance(j, k, grid, inp, D):
    """The disturbance rows D (n_sub, 3) (N) of period k (zeros in DIST_ZERO mode)."""
    if grid.dist_mode == DIST_TABLE:
        di, kk = inp.dist_of[j], k - inp.koff[j]
        for i in range(grid.n_sub):
            for c in range(3):
                D[i, c] = inp.dist[di, kk, i, c]


_JITABLE: list[Callable[..., Any]] = [_sense, _limit, _record, actuate, _disturbance]


# --------------------------------------------------------------------------------------------
# the kernel
# --------------------------------------------------------------------------------------------
def _factory(digest, law, read, start, advance, finish, gap):
    def block(j0, j1, k0, k1, grid, plant, laws, act, inp, out):
        """Control periods k0 .. k1 - 1 of the live runs j0 .. j1 - 1 (module docstring);
        a run that fails gets its code, failing sample and values in ``out``."""
        if digest == 0:
            return
        n_sub = grid.n_sub
        true = np.empty((4, 3))
        meas = np.empty((4, 3))
        ref = np.empty((3, 3))
        lout = np.empty((4, 3))
        F = np.empty(3)
        U = np.empty((n_sub, 3))
        D = np.zeros((n_sub, 3))
        buf = np.empty((core.ROWS, 1))
        pos = np.zeros((1, 3))
        vel = np.zeros((1, 3))
        acc = np.zeros((1, 3))
        ints = out.ints
        for j in range(j0, j1):
            if ints[j, _ACT] == 0:
                continue
            model = law_api.LawModel(
                laws.par[j : j + 1],
                laws.flags[j],
                grid.control_dt,
                buf,
                pos,
                vel,
                acc,
                laws.force_limit[j],
            )
            gains = laws.gains[j]
            mem = laws.mem[j]
            ri = inp.ref_of[j]
            code = _RUNNING
            k = k0
            for k in range(k0, k1):
                read(plant, j, k, true)
                _sense(j, k, grid, act, inp, true, meas)
                for c in range(3):
                    ref[0, c] = inp.rx[ri, k, c]
                    ref[1, c] = inp.rxd[ri, k, c]
                    ref[2, c] = inp.rxdd[ri, k, c]
                for r in range(4):
                    for c in range(3):
                        lout[r, c] = math.nan
                law(meas, ref, gains, model, mem, lout)
                for c in range(3):
                    F[c] = lout[0, c]
                _limit(j, grid, laws, out, F)
                _disturbance(j, k, grid, inp, D)
                g = gap(plant, j) if out.want[12] else math.nan
                _record(j, k, inp, out, true, ref, lout, F, D, g)
                if not (math.isfinite(F[0]) and math.isfinite(F[1]) and math.isfinite(F[2])):
                    for c in range(3):
                        out.values[j, 9 + c] = F[c]
                    code = _FORCE_NONFINITE
                    break
                if k == grid.n_ctrl:
                    code = finish(plant, j)
                    break
                if k == 0:
                    start(plant, j, F)
                actuate(j, k, grid, act, F, U)
                code = advance(plant, j, U, D, out.values[j])
                if code != _RUNNING:
                    break
            if code != _RUNNING:
                ints[j, _ACT] = 0
                ints[j, _CODE] = code
                ints[j, _FK] = k

    return block


def _module_of(fn: Callable[..., Any]) -> ModuleType | None:
    fn = getattr(fn, "py_func", fn)
    return inspect.getmodule(fn)


@functools.cache
def kernel(law: Callable[..., None], plant: Plant) -> Any:
    """The compiled period of ``law`` on ``plant`` (numba; compiled, or loaded from numba's
    on-disk cache keyed on the sources of this module, the law's module, the law API and the
    built-in laws' modules (:func:`rps3_mj.control.law.jit_modules`), the core, the status
    check and the plant's modules, on first use).

    Raises:
        TypeError: the law cannot be compiled (the message names it; no numba traceback).
    """
    from rps3_mj.model import jit

    law_api.register_jitables()
    status.register_jitables()
    # a numba dispatcher pickles with a per-process id (a cache miss in every process): the
    # kernel closes over its Python function instead
    law = getattr(law, "py_func", law)
    jit.register([law])
    jit.register(_JITABLE, llvm_inline=True)  # once per process, not once per kernel
    mod = _module_of(law)
    deps = [*law_api.jit_modules(), status, sys.modules[__name__], *plant.deps]
    if mod is not None and getattr(mod, "__file__", None) and mod not in deps:
        deps.append(mod)
    return jit.compile_cached(
        _factory,
        tuple(deps),
        args=(law, plant.read, plant.start, plant.advance, plant.finish, plant.gap),
    )


# --------------------------------------------------------------------------------------------
# Python side helpers shared by the two drivers
# --------------------------------------------------------------------------------------------
def compiled_law(c: Any) -> bool:
    """Whether controller ``c`` runs in the compiled loops: it has a ``law_spec`` (a law of
    :mod:`rps3_mj.control.law`) and, for the built-in FL / SMC, one parameter set and one
    gain row (a batched controller object runs in the general loop; so does a subclass of
    them, whose ``compute`` may differ from the law)."""
    if not hasattr(c, "law_spec"):
        return False
    if isinstance(c, (FeedbackLinearization, SlidingModeController)):
        if type(c) not in (FeedbackLinearization, SlidingModeController):
            return False
        _, _, G, m = c.kernel_args()
        return bool(G.shape[0] == 1 and m.kpar.shape[0] == 1)
    return True


def law_rows(specs: list[Any], force_limit: NDArray[np.float64]) -> LawRows:
    """:class:`LawRows` of the runs' :class:`~rps3_mj.control.law.LawSpec` s (padded)."""
    L = len(specs)
    n_g = max(1, max(s.gains.shape[0] for s in specs))
    n_m = max(1, max(s.memory for s in specs))
    gains = np.zeros((L, n_g))
    models = [core.model(s.model) for s in specs]
    par = np.zeros((L, models[0].kpar.shape[1]))
    flags = np.zeros(L, dtype=np.int64)
    for j, (s, m) in enumerate(zip(specs, models, strict=True)):
        gains[j, : s.gains.shape[0]] = s.gains
        par[j] = m.kpar[0]
        flags[j] = core.LEGS if m.has_legs else 0
    return LawRows(gains, np.zeros((L, n_m)), par, flags, np.ascontiguousarray(force_limit, float))


def _per_run(v: Any, L: int) -> NDArray[np.float64]:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), (L,)))


def actuation(L: int, grid: Grid, rate: NDArray | None, resolution: NDArray | None) -> Actuation:
    """:class:`Actuation` for L runs (rate limits N/s, encoder resolutions m, or None)."""
    n_hist = grid.n_delay // grid.n_sub + 2
    return Actuation(
        np.full(L, math.inf) if rate is None else _per_run(rate, L),
        np.zeros(L) if resolution is None else _per_run(resolution, L),
        np.zeros((L, n_hist, 3)),
        np.zeros((L, 3)),
        np.zeros((L, 3)),
    )


def recording(rec: tuple, lv: NDArray, want: NDArray, rows: NDArray, L: int) -> Recording:
    """:class:`Recording` with every live run active."""
    ints = np.zeros((L, len(INTS)), dtype=np.int64)
    ints[:, _ACT] = 1
    return Recording(
        rec, lv, want, np.ascontiguousarray(rows, np.int64), ints, np.full((L, 13), np.nan)
    )


def failures(out: Recording) -> list[tuple[int, Status, int, NDArray[np.float64]]]:
    """``(j, status, failing sample, values (13,))`` of every live run the kernel ended with
    a failure (not the runs that reached their last sample: ``Status.DONE``)."""
    ints = out.ints
    done = (ints[:, _ACT] == 0) & (ints[:, _CODE] != int(Status.DONE))
    return [
        (int(j), Status(int(ints[j, _CODE])), int(ints[j, _FK]), out.values[j])
        for j in np.flatnonzero(done)
    ]


def setup(
    spec: Any, out: Any, block: int
) -> tuple[Grid, LawRows, Actuation, Inputs, Recording, bool]:
    """The kernel's records of the live runs of a :class:`~rps3_mj.sim.lockstep.LoopSpec`
    writing into its :class:`~rps3_mj.sim.lockstep.LoopOutput`, and whether the disturbance
    rows must be evaluated per block of ``block`` periods (:func:`fill_disturbance`: too many
    distinct disturbances for a table)."""
    from rps3_mj.sim.lockstep import RECORDED

    L = spec.size
    specs = [c.law_spec() for c in spec.controllers]
    laws = law_rows(specs, spec.force_limit)
    rate, res = spec.force_rate_limit, spec.encoder_resolution
    grid = Grid(
        int(spec.n_ctrl),
        int(spec.n_sub),
        float(spec.dt),
        float(spec.control_dt),
        int(spec.n_delay),
        bool(np.isfinite(spec.force_limit).any()),
        rate is not None and bool(np.isfinite(np.asarray(rate, dtype=float)).any()),
        res is not None and bool((np.asarray(res, dtype=float) > 0).any()),
        spec.noise is not None,
        DIST_ZERO if spec.dist_zero else DIST_TABLE,
    )
    act = actuation(L, grid, rate, res)
    per_slice = not spec.dist_zero and spec.dist_tab is None
    if spec.dist_zero:
        dist, dist_of = np.zeros((1, 1, spec.n_sub, 3)), np.zeros(L, dtype=np.int64)
    elif spec.dist_tab is not None:
        dist = np.ascontiguousarray(spec.dist_tab, dtype=float)
        dist_of = np.ascontiguousarray(spec.dist_of, dtype=np.int64)
    else:  # many distinct disturbances: every run's own rows, evaluated per block
        dist = np.zeros((L, block, spec.n_sub, 3))
        dist_of = np.arange(L, dtype=np.int64)
    noise = (
        np.zeros((1, 1, 2, 3))
        if spec.noise is None
        else np.ascontiguousarray(spec.noise, dtype=float)
    )
    rx, rxd, rxdd = (
        np.ascontiguousarray(np.stack([getattr(r, a) for r in spec.ref_tab]), dtype=float)
        for a in ("x", "xd", "xdd")
    )
    inp = Inputs(
        rx,
        rxd,
        rxdd,
        np.ascontiguousarray(spec.ref_of, dtype=np.int64),
        noise,
        dist,
        dist_of,
        np.zeros(L, dtype=np.int64),
    )
    dummy3, dummy1 = np.zeros((1, 1, 3)), np.zeros((1, 1))
    rec = tuple(out.rec.get(name, dummy3) for name in RECORDED)
    for a in rec:
        if not (a.flags.c_contiguous and a.flags.writeable and a.dtype == np.float64):
            raise ValueError("LoopOutput.rec arrays must be writable C-contiguous float64")
    lv = out.rec.get("loop_violation", dummy1)
    want = np.array([name in out.rec for name in (*RECORDED, "loop_violation")], dtype=np.bool_)
    return grid, laws, act, inp, recording(rec, lv, want, spec.run, L), per_slice


def fill_disturbance(spec: Any, inp: Inputs, runs: Any, k0: int, k1: int) -> None:
    """The disturbance rows of ``runs`` (live run indices) for periods k0 .. k1 - 1 into their
    own rows of ``inp.dist`` (per-block mode of :func:`setup`)."""
    from rps3_mj.sim.scenario import disturbance_values

    t = (np.arange(k0, k1) * spec.control_dt)[:, None] + np.arange(spec.n_sub) * spec.dt
    runs = np.atleast_1d(runs)
    inp.dist[runs, : k1 - k0] = disturbance_values([spec.disturbances[j] for j in runs], t)
    inp.koff[runs] = k0
