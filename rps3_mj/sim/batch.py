"""Batched closed loop: B runs advanced in lockstep, the first-class simulation API.

:func:`simulate_batch` runs B closed loops that share the time grid (``duration``, ``dt``,
``control_dt``), the plant kind and the sensor; everything else may differ per run. Pass one
value for all runs or a sequence (list / tuple) of B values:

=================  ==========================================================================
argument           per run
=================  ==========================================================================
``controllers``    one controller (FL / SMC) per run: its ``params`` is the controller's model
                   and its ``gains`` the gains, so per-run model parameters and gains are
                   per-run controllers, e.g. ``[SlidingModeController(p_i, g_i) for ...]``;
                   FL and SMC may be mixed
``reference``      a :class:`~rps3_mj.control.references.SinusoidalReference` (or B of them)
``x0``, ``xd0``    (3,) or (B, 3) initial state [phi, theta (rad), Zc (m)] and rates
``plant_params``   :class:`~rps3_mj.model.params.Params` of the simulated manipulator
``disturbance``    :class:`~rps3_mj.sim.scenario.Disturbance` (leg-force, N)
``force_limit``    actuator limit (N) or None
``mj_model``       MuJoCo only: a prebuilt ``MjModel`` (never modified: a model whose
                   ``opt.timestep`` differs from ``dt`` is copied), or None to build one per
                   distinct ``plant_params``
``metadata``       a dict merged into every run's metadata, or B dicts
``sensor_noise``   additive measurement noise, (N, 2, 3) for all runs or (B, N, 2, 3): row k
                   is added at sample k (t_k = k control_dt, N = duration / control_dt + 1)
                   to what the sensor reads, ``[0]`` the position channel (pose: x in rad,
                   rad, m; encoders: l in m) and ``[1]`` the rate channel (x' / S); draw it
                   from a seeded generator for reproducible runs
=================  ==========================================================================

Per step, every active run is measured, the controllers are evaluated for the whole batch,
the forces are limited and recorded, and the plant advances all active runs: the analytic
plant as one batched RK4, MuJoCo with one ``MjData`` per run over ``threads`` threads
(``mj_step`` releases the GIL). A run that diverges (non-finite values, a MuJoCo warning,
a leg out of its stroke, the workspace left, a failed encoder forward kinematics) is marked
``"diverged"`` with the time of its last sample and keeps its samples up to then; the
others go on. A run whose reference or initial state is infeasible is ``"infeasible"`` (no
samples) and the others run. Runs never interact: a batch gives the samples of the same runs
done one by one (``tests/test_batch.py``).

The result is a :class:`BatchResult`: ``batch[i]`` is run i's :class:`Result` (partial if it
diverged), ``batch.status``, ``batch.divergence_time``, ``batch.errors``, and the stacked
arrays ``batch.arrays[name]`` (B, N[, 3]) (NaN after a run's last sample). ``record=`` limits
the recorded fields (memory: all fields take 320 bytes per run and sample).

:func:`rps3_mj.sim.loop.simulate` is the B = 1 case with the API of before (a
:class:`Result`, :class:`~rps3_mj.errors.SimulationDiverged` with ``.result``) and hands
batched arguments here.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.control.controllers import (
    Controller,
    FeedbackLinearization,
    FLGains,
    SlidingModeController,
    SMCGains,
    TaskState,
    law_group,
)
from rps3_mj.control.references import ReferenceSample, SinusoidalReference, feasibility_errors
from rps3_mj.model.params import Params
from rps3_mj.sim import analytic_rollout, mujoco_rollout
from rps3_mj.sim.lockstep import LoopOutput, LoopSpec
from rps3_mj.sim.plants import AnalyticPlant, MujocoBatch, Plant, Sensor, encoders_to_task
from rps3_mj.sim.results import ARRAY_FIELDS, Result, software_versions
from rps3_mj.sim.scenario import Disturbance, disturbance_values
from rps3_mj.sim.status import Failure, Status
from rps3_mj.sim.status import message as status_message

__all__ = ["STATUS", "BatchResult", "batch_size", "simulate_batch"]

#: The run statuses of a :class:`BatchResult`.
STATUS = ("ok", "diverged", "infeasible")

ProgressFn = Callable[[float, float], None]


@dataclass(frozen=True)
class BatchResult:
    """B simulated runs on one time grid.

    Attributes:
        t: (N,) sample times (s), shared.
        arrays: ``{field: (B, N) or (B, N, 3)}`` for the recorded fields of
            :data:`rps3_mj.sim.results.ARRAY_FIELDS` (``t`` excluded); NaN after a run's
            last sample.
        samples: (B,) number of valid samples per run (N if ok, 0 if infeasible).
        status: (B,) ``"ok"``, ``"diverged"`` or ``"infeasible"``.
        divergence_time: (B,) time of the last sample of a diverged run (s); NaN otherwise.
        errors: per run, the divergence / infeasibility message or None.
        metadata: per run, the metadata of its :class:`Result`.
        wall_time_s: wall time of the simulation (s).
        check_time_s: wall time of the feasibility checks before it (s).
    """

    t: NDArray[np.float64]
    arrays: Mapping[str, NDArray[np.float64]]
    samples: NDArray[np.int64]
    status: NDArray[np.str_]
    divergence_time: NDArray[np.float64]
    errors: tuple[str | None, ...]
    metadata: tuple[dict, ...]
    wall_time_s: float = 0.0
    check_time_s: float = 0.0
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.samples.shape[0])

    @property
    def ok(self) -> NDArray[np.bool_]:
        """(B,) True for the runs that finished."""
        return self.status == "ok"

    def __getitem__(self, i: int) -> Result:
        """Run i as a :class:`Result` (its first ``samples[i]`` samples; fields that were
        not recorded are NaN)."""
        B = len(self)
        if not isinstance(i, (int, np.integer)) or not -B <= i < B:
            raise IndexError(f"run index {i!r} out of range for {B} runs")
        i = int(i) % B
        if i not in self._cache:
            n = int(self.samples[i])
            kw = {}
            for name, w in ARRAY_FIELDS.items():
                if name == "t":
                    kw[name] = self.t[:n]
                elif name in self.arrays:
                    kw[name] = self.arrays[name][i, :n]
                else:
                    kw[name] = np.full((n, w) if w > 1 else (n,), np.nan)
            self._cache[i] = Result(metadata=self.metadata[i], **kw)
        return self._cache[i]

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def results(self) -> list[Result]:
        """Every run's :class:`Result`."""
        return list(self)


# --------------------------------------------------------------------------------------------
# per-run arguments
# --------------------------------------------------------------------------------------------
def _is_seq(v: Any) -> bool:
    return isinstance(v, (list, tuple))


def batch_size(
    controllers: Any,
    reference: Any = None,
    x0: Any = None,
    xd0: Any = None,
    plant_params: Any = None,
    disturbance: Any = None,
    force_limit: Any = None,
    mj_model: Any = None,
    metadata: Any = None,
) -> int | None:
    """B implied by the per-run arguments (sequences, (B, 3) states), or None if every
    argument is a single value (one run).

    Raises:
        ValueError: sequences of different lengths.
    """
    sizes = {}
    for name, v in (
        ("controllers", controllers),
        ("reference", reference),
        ("plant_params", plant_params),
        ("disturbance", disturbance),
        ("force_limit", force_limit),
        ("mj_model", mj_model),
        ("metadata", metadata),
    ):
        if _is_seq(v):
            sizes[name] = len(v)
    for name, v in (("x0", x0), ("xd0", xd0)):
        if v is not None and np.ndim(v) == 2:
            sizes[name] = np.shape(v)[0]
    if not sizes:
        return None
    if len(set(sizes.values())) > 1:
        raise ValueError(
            "per-run arguments disagree on the number of runs: "
            + ", ".join(f"{k} {v}" for k, v in sizes.items())
        )
    B = next(iter(sizes.values()))
    if B < 1:
        raise ValueError("a batch needs at least one run")
    return B


def _per_run(v: Any, B: int) -> list:
    return list(v) if _is_seq(v) else [v] * B


def _states(v: ArrayLike | None, B: int, name: str) -> NDArray[np.float64]:
    if v is None:
        return np.zeros((B, 3))
    a = np.asarray(v, dtype=float)
    if a.shape not in ((3,), (B, 3)):
        raise ValueError(f"{name} must have shape (3,) or ({B}, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return np.array(np.broadcast_to(a, (B, 3)))


def _steps(value: float, unit: float, what: str) -> int:
    n = round(value / unit)
    if n < 1 or abs(n * unit - value) > 1e-9 * max(1.0, value):
        raise ValueError(f"{what} = {value!r} s must be a positive multiple of {unit!r} s")
    return int(n)


def _integrator(plant: Any) -> str:
    return "mujoco:" + str(int(plant.model.opt.integrator))


# --------------------------------------------------------------------------------------------
# the controllers for the whole batch
# --------------------------------------------------------------------------------------------
def _stacked(values: Sequence[Any]) -> Any:
    """One value if all runs share it, else the (n, 3) array of the per-run values."""
    first = values[0]
    if all(v == first for v in values):
        return first
    return np.array([np.broadcast_to(np.asarray(v, dtype=float), (3,)) for v in values])


def _fuse(ctrls: Sequence[Any]) -> list[tuple[NDArray, Any]]:
    """The runs' controllers as few batched controllers: ``[(rows, controller)]``, one per
    kind (FL; SMC per switching function) with per-run model parameters and gains stacked
    (the core evaluates them in one vectorized call); any other controller object is kept
    as it is for its own row."""
    groups: dict[Any, list[int]] = {}
    for i, c in enumerate(ctrls):
        groups.setdefault(law_group(c) or ("own", i), []).append(i)
    out: list[tuple[NDArray, Any]] = []
    for key, rows in groups.items():
        cs = [ctrls[i] for i in rows]
        if key[0] == "own" or len(rows) == 1:
            out.append((np.array(rows), cs[0]))
            continue
        plist: Any = [c.params for c in cs]
        if all(p == plist[0] for p in plist):
            plist = plist[0]
        if key[0] == "fl":
            g = FLGains(
                kp=_stacked([c.gains.kp for c in cs]), kd=_stacked([c.gains.kd for c in cs])
            )
            fused: Any = FeedbackLinearization(plist, g)
        else:
            sg = SMCGains(
                **{
                    n: _stacked([getattr(c.gains, n) for c in cs])
                    for n in ("gamma", "eta", "beta", "eps", "boundary")
                },
                switching=key[1],
            )
            fused = SlidingModeController(plist, sg)
        out.append((np.array(rows), fused))
    return out


def _control(
    fused: Sequence[tuple[NDArray, Any]],
    ctrls: Sequence[Any],
    t: float,
    X: NDArray,
    XD: NDArray,
    R: Sequence[NDArray],
    idx: NDArray,
    out: Sequence[NDArray],
    safe_x: NDArray,
) -> dict[int, str]:
    """Evaluate the controllers of the active runs ``idx`` into ``out`` = (F, s, xdd*,
    S_dot*) (B, 3): one vectorized call per fused controller; rows of inactive runs are
    evaluated at a safe state (their x0, at rest) and set to NaN. A failing call is redone
    run by run to find the failing run."""
    F, s, xdd, Sd = out
    rx, rxd, rxdd = R
    fails: dict[int, str] = {}
    active = np.zeros(len(ctrls), dtype=bool)
    active[idx] = True
    for rows, c in fused:
        act = active[rows]
        if not act.any():
            continue
        xr, xdr = X[rows], XD[rows]
        if not act.all():
            xr = np.where(act[:, None], xr, safe_x[rows])
            xdr = np.where(act[:, None], xdr, 0.0)
        single = rows.size == 1
        try:
            with np.errstate(all="ignore"):
                if single:
                    o = c.compute(
                        t,
                        TaskState(xr[0], xdr[0]),
                        ReferenceSample(rx[rows[0]], rxd[rows[0]], rxdd[rows[0]]),
                    )
                else:
                    o = c.compute(
                        t, TaskState(xr, xdr), ReferenceSample(rx[rows], rxd[rows], rxdd[rows])
                    )
        except (ZeroDivisionError, np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
            if single:
                fails[int(rows[0])] = f"controller failed: {exc}"
                F[rows] = np.nan
                continue
            for j, i in enumerate(rows):
                if act[j]:
                    fails.update(
                        _control(
                            [(np.array([i]), ctrls[i])],
                            ctrls,
                            t,
                            X,
                            XD,
                            R,
                            np.array([i]),
                            out,
                            safe_x,
                        )
                    )
            continue
        F[rows], s[rows], xdd[rows], Sd[rows] = o.F, o.s, o.xdd_star, o.S_dot_star
        if not act.all():
            dead = rows[~act]
            F[dead] = s[dead] = xdd[dead] = Sd[dead] = np.nan
    return fails


# --------------------------------------------------------------------------------------------
# the loop
# --------------------------------------------------------------------------------------------
def _general_plant(spec: LoopSpec, res: LoopOutput) -> Any:
    """The general loop's plant: an :class:`AnalyticPlant` or a :class:`MujocoBatch` (its
    integrator named in ``res``) of the live runs."""
    if spec.plant is Plant.ANALYTIC:
        return AnalyticPlant(list(spec.params), spec.x0, spec.xd0)
    L = spec.size
    nthreads = min(L, os.cpu_count() or 1) if spec.threads is None else spec.threads
    sim = MujocoBatch(
        list(spec.params), spec.x0, spec.xd0, dt=spec.dt, models=list(spec.models), threads=nthreads
    )
    res.integrator = _integrator(sim)
    return sim


def _limited(
    F: NDArray, lo: NDArray, hi: NDArray, res: LoopOutput, run: NDArray, idx: NDArray
) -> NDArray:
    """The force limit (N) on F (L, 3); the saturated samples of the active runs ``idx``
    counted (NaN counts, as in the compiled period)."""
    with np.errstate(invalid="ignore"):
        Fc = np.minimum(np.maximum(F, lo), hi)
        sat = np.any(Fc != F, axis=1)
    if idx.size == run.size:
        res.saturated[run] += sat
    else:
        res.saturated[run[idx]] += sat[idx]
    return Fc


def _record_sample(
    res: LoopOutput, run: NDArray, idx: NDArray, k: int, values: dict[str, Any], sim: Any
) -> None:
    """Sample k of the active live runs ``idx`` (batch rows ``run[idx]``) into ``res.rec``
    (the errors and the loop gap computed only when recorded)."""
    want = res.rec
    if "e" in want:
        values["e"] = values["x"] - values["x_ref"]
    if "e_dot" in want:
        values["e_dot"] = values["xd"] - values["xd_ref"]
    if "loop_violation" in want:
        values["loop_violation"] = sim.loop_violation_batch()
    L, B = run.size, res.samples.shape[0]
    if idx.size == L:
        if L == B:
            for name, arr in want.items():
                arr[:, k] = values[name]
        else:
            for name, arr in want.items():
                arr[run, k] = values[name]
        res.samples[run] = k + 1
    else:
        rows = run[idx]
        for name, arr in want.items():
            arr[rows, k] = values[name][idx]
        res.samples[rows] = k + 1


def _general_loop(spec: LoopSpec, res: LoopOutput) -> None:
    """The reference loop: any controller, disturbance callable, plant and sensor. Per
    control period the active runs are measured, the controllers evaluated for the whole
    batch (fused), the forces limited and recorded and the plant advanced for all of them."""
    sensor, n_ctrl, n_sub, dt, control_dt = spec.sensor, spec.n_ctrl, spec.n_sub, spec.dt, spec.control_dt  # fmt: skip
    run, L, progress = spec.run, spec.size, spec.progress
    sim = _general_plant(spec, res)
    c_live = list(spec.controllers)
    estimators, fused = [c.params for c in c_live], _fuse(c_live)
    x_est, noise, flim_l, ref_of = spec.x0.copy(), spec.noise, spec.force_limit, spec.ref_of
    ref_rows = [np.stack([getattr(r, a) for r in spec.ref_tab]) for a in ("x", "xd", "xdd")]
    rx, rxd, rxdd = np.empty((L, 3)), np.empty((L, 3)), np.empty((L, 3))
    dist_live, dist_zero, dist_tab, dist_of = spec.disturbances, spec.dist_zero, spec.dist_tab, spec.dist_of  # fmt: skip
    n_dist = 0 if dist_tab is None else dist_tab.shape[0]
    sub_t = np.arange(n_sub) * dt
    D = np.zeros((L, n_sub, 3))
    X0 = spec.x0
    out = tuple(np.full((L, 3), np.nan) for _ in range(4))
    F, s_var, xdd_star, Sd_star = out
    limited = bool(np.isfinite(flim_l).any())
    lo, hi = -flim_l[:, None], flim_l[:, None]
    report_every = max(1, n_ctrl // 100)
    state: dict[str, Any] = {"idx": np.arange(L), "changed": False}

    def mark(fails: Mapping[int, str], t: float) -> None:
        for j, msg in fails.items():
            if res.fail(spec, j, t, msg):
                state["changed"] = True

    def current() -> NDArray:
        if state["changed"]:
            state["idx"] = np.flatnonzero(res.active)
            state["changed"] = False
        return state["idx"]

    try:
        for k in range(n_ctrl + 1):
            idx = current()
            if idx.size == 0:
                break
            t = k * control_dt
            x, xd = sim.state()
            l, S = sim.legs_batch()
            for dst, tab in zip((rx, rxd, rxdd), ref_rows, strict=True):
                dst[:] = tab[0, k] if tab.shape[0] == 1 else tab[ref_of, k]
            if noise is not None:
                nk = noise[:, k]
            if sensor is Sensor.POSE:
                xm, xdm = (x, xd) if noise is None else (x + nk[:, 0], xd + nk[:, 1])
            else:
                lm, Sm = (l, S) if noise is None else (l + nk[:, 0], S + nk[:, 1])
                xm, xdm, fk_fail = encoders_to_task(estimators, lm, Sm, x_est, idx)
                ok_rows = np.isfinite(xm[:, 0])
                x_est[ok_rows] = xm[ok_rows]
                mark(fk_fail, t)
                idx = current()
            c_fail = _control(fused, c_live, t, xm, xdm, (rx, rxd, rxdd), idx, out, X0)
            Fc = _limited(F, lo, hi, res, run, idx) if limited else F
            if not dist_zero:
                D[:] = (
                    disturbance_values(dist_live, t + sub_t)
                    if dist_tab is None
                    else dist_tab[0 if n_dist == 1 else dist_of, k]
                )
            values = {
                "x": x,
                "xd": xd,
                "x_ref": rx,
                "xd_ref": rxd,
                "F": Fc,
                "disturbance": D[:, 0],
                "s": s_var,
                "xdd_star": xdd_star,
                "S_dot_star": Sd_star,
                "l": l,
            }
            _record_sample(res, run, idx, k, values, sim)
            mark(c_fail, t)
            if not np.isfinite(Fc[idx]).all():
                bad_F = ~np.all(np.isfinite(Fc[idx]), axis=1)
                msg = {
                    int(j): status_message(
                        Failure(Status.FORCE_NONFINITE, F=Fc[j]), spec.params[int(j)]
                    )
                    for j in idx[bad_F]
                    if j not in c_fail
                }
                mark(msg, t)
            idx = current()
            if k == n_ctrl:
                mark(sim.finish_batch(idx), t)
                break
            if idx.size:
                mark(sim.step_batch(Fc, None if dist_zero else D, idx, dt, n_sub), t)
            if progress is not None and (k + 1) % report_every == 0:
                progress((k + 1) * control_dt, float(spec.duration))
    finally:
        if isinstance(sim, MujocoBatch):
            sim.close()


_COMPILED_ONLY = (
    "implementation: a delay, an actuator bandwidth, a force-rate limit or an encoder "
    "resolution run in the compiled loop only (controllers with a law_spec, the pose sensor, "
    "the numba backend); this run needs the general loop"
)


def _effects(impl: Any, dt: float, duration: float) -> dict[str, Any]:
    """What the loop needs of an :class:`rps3_mj.sim.effects.Implementation` (or None):
    control period (s) or None, delay (plant steps), first-order actuator time constant (s)
    or None, force-rate limit (N/s) and encoder resolution (m) or None, noise stds."""
    out: dict[str, Any] = {
        "control_period": None,
        "n_delay": 0,
        "tau": None,
        "rate": None,
        "resolution": None,
        "pose_noise": 0.0,
        "rate_noise": 0.0,
        "seed": None,
        "compiled_only": False,
        "meta": None,
    }
    if impl is None:
        return out
    impl.validate(dt, duration)
    cp = impl.control_period
    out["control_period"] = None if cp is None else float(cp)
    out["n_delay"] = int(impl.steps(dt)[1])
    bw = impl.actuator_bandwidth
    out["tau"] = None if bw is None else 1.0 / (2.0 * math.pi * float(bw))
    out["rate"] = impl.force_rate_limit
    out["resolution"] = impl.encoder_resolution
    out["pose_noise"] = float(impl.pose_noise)
    out["rate_noise"] = float(impl.rate_noise)
    out["seed"] = impl.seed
    out["compiled_only"] = bool(
        out["n_delay"] or bw is not None or out["rate"] is not None or out["resolution"]
    )
    out["meta"] = impl.to_dict()
    return out


def _effect_noise(effects: dict[str, Any], noise: NDArray | None, B: int, n: int) -> NDArray | None:
    """The additive sensor noise table (B, n, 2, 3) with the implementation's Gaussian pose
    and rate noise (std, SI units of x and x') added (seeded: the same draws every run of
    the same seed), or ``noise`` unchanged."""
    sp, sr = effects["pose_noise"], effects["rate_noise"]
    if sp == 0.0 and sr == 0.0:
        return noise
    rng = np.random.default_rng(effects["seed"])
    draw = rng.standard_normal((B, n, 2, 3)) * np.array([sp, sr])[:, None]
    return draw if noise is None else noise + draw


@dataclass(frozen=True, eq=False)
class _Runs:
    """The B runs of a :func:`simulate_batch` call, validated (one value per run)."""

    plant: Plant
    sensor: Sensor
    duration: float
    dt: float
    control_dt: float
    n_sub: int
    n_ctrl: int
    ctrls: list[Any]
    refs: list[Any]
    params: list[Any]
    dists: list[Any]
    limits: list[Any]
    flim: NDArray[np.float64]
    models: list[Any]
    metas: list[Any]
    X0: NDArray[np.float64]
    XD0: NDArray[np.float64]
    noise: NDArray[np.float64] | None
    fields: list[str]
    threads: int | None
    effects: dict[str, Any]

    @property
    def B(self) -> int:
        return len(self.ctrls)

    @property
    def t_grid(self) -> NDArray[np.float64]:
        return cast(NDArray[np.float64], np.arange(self.n_ctrl + 1) * self.control_dt)

    @classmethod
    def of(cls, kw: dict[str, Any]) -> _Runs:
        """Validate :func:`simulate_batch`'s arguments ``kw`` (by name; ValueError naming the
        bad one)."""
        plant, sensor = Plant(kw["plant"]), Sensor(kw["sensor"])
        duration, dt = kw["duration"], kw["dt"]
        control_dt, threads, record = kw["control_dt"], kw["threads"], kw["record"]
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be finite and > 0 s, got {duration!r}")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0 s, got {dt!r}")
        effects = _effects(kw["implementation"], float(dt), float(duration))
        if effects["control_period"] is not None:
            control_dt = effects["control_period"]
        n_sub = _steps(control_dt, dt, "control_dt")
        n_ctrl = _steps(duration, control_dt, "duration")
        per = (
            "controllers",
            "reference",
            "x0",
            "xd0",
            "plant_params",
            "disturbance",
            "force_limit",
        )
        B = batch_size(**{k: kw[k] for k in (*per, "mj_model", "metadata")}) or 1
        ctrls, refs, params = (
            _per_run(kw[k], B) for k in ("controllers", "reference", "plant_params")
        )
        for name, vals, typ in (
            ("plant_params", params, Params),
            ("reference", refs, SinusoidalReference),
        ):
            bad = [v for v in vals if not isinstance(v, typ)]
            if bad:
                raise ValueError(f"{name} must be {typ.__name__}, got {type(bad[0]).__name__}")
        for c in ctrls:
            if not (hasattr(c, "compute") and isinstance(getattr(c, "params", None), Params)):
                raise ValueError(
                    f"controllers must be FL / SMC controllers, got {type(c).__name__}"
                )
        limits = _per_run(kw["force_limit"], B)
        flim = np.empty(B)
        for i, f in enumerate(limits):
            if f is not None and not (isinstance(f, (int, float)) and math.isfinite(f) and f > 0):
                raise ValueError(f"force_limit must be > 0 N or None, got {f!r}")
            flim[i] = math.inf if f is None else float(f)
        fields = list(ARRAY_FIELDS) if record is None else list(dict.fromkeys(["t", *record]))
        unknown = [f for f in fields if f not in ARRAY_FIELDS]
        if unknown:
            raise ValueError(f"unknown record field(s) {unknown}; known: {list(ARRAY_FIELDS)}")
        if threads is not None and int(threads) < 1:
            raise ValueError(f"threads must be >= 1, got {threads!r}")
        noise = _noise(kw["sensor_noise"], B, n_ctrl + 1)
        noise = _effect_noise(effects, noise, B, n_ctrl + 1)
        return cls(
            plant, sensor, float(duration), float(dt), float(control_dt), n_sub, n_ctrl,
            ctrls, refs, params,
            [Disturbance() if d is None else d for d in _per_run(kw["disturbance"], B)],
            limits, flim, _per_run(kw["mj_model"], B), _per_run(kw["metadata"], B),
            _states(kw["x0"], B, "x0"), _states(kw["xd0"], B, "xd0"), noise, fields,
            None if threads is None else int(threads), effects,
        )  # fmt: skip


def _noise(sensor_noise: Any, B: int, n: int) -> NDArray[np.float64] | None:
    """The (B, n, 2, 3) additive sensor noise table of ``sensor_noise`` (or None)."""
    if sensor_noise is None:
        return None
    noise = np.asarray(sensor_noise, dtype=float)
    if noise.shape == (n, 2, 3):
        noise = np.broadcast_to(noise, (B,) + noise.shape)
    if noise.shape != (B, n, 2, 3) or not np.all(np.isfinite(noise)):
        raise ValueError(
            f"sensor_noise must be finite with shape ({n}, 2, 3) or ({B}, {n}, 2, 3), "
            f"got {noise.shape}"
        )
    return noise


def _screen(runs: _Runs, check: bool, raise_infeasible: bool) -> tuple[NDArray, list]:
    """Feasibility before anything runs: ``(status, errors)`` per run.

    Each plant must reach its reference and x0, and each controller's model must be able to
    evaluate them. The check is kinematic (it depends on R, r and the stroke only), so it
    runs once per reference and geometry with all the x0 of that group, in one batched
    screen (:func:`~rps3_mj.control.references.feasibility_errors`: check_feasible's own
    verdicts and messages); a group that fails is checked run by run to find its runs."""
    B, X0 = runs.B, runs.X0
    status = np.array(["ok"] * B, dtype="<U10")
    errors: list[str | None] = [None] * B
    groups: dict[tuple, tuple[Params, list[int]]] = {}
    for i in range(B):
        for p in (runs.params[i], runs.ctrls[i].params):
            key = (runs.refs[i], p.R, p.r, p.l_min, p.l_max)
            rows = groups.setdefault(key, (p, []))[1]
            if not rows or rows[-1] != i:
                rows.append(i)
    items = list(groups.items()) if check else []
    verdicts = feasibility_errors(
        [(ref, p, np.unique(X0[rows], axis=0)) for (ref, *_), (p, rows) in items], runs.duration
    )
    redo = [
        (ref, p, rows)
        for ((ref, *_), (p, rows)), err in zip(items, verdicts, strict=True)
        if err is not None
    ]
    per_run = iter(
        feasibility_errors(
            [(ref, p, X0[i : i + 1]) for ref, p, rows in redo for i in rows], runs.duration
        )
    )
    first_exc: dict[int, Exception] = {}
    for _ref, _p, rows in redo:
        for i in rows:
            exc = next(per_run)
            if exc is not None and i not in first_exc:
                first_exc[i] = exc
    for i in sorted(first_exc):
        if raise_infeasible:
            raise first_exc[i]
        status[i], errors[i] = "infeasible", str(first_exc[i])
    return status, errors


def _loop(runs: _Runs, run: NDArray, progress: ProgressFn | None) -> tuple[LoopSpec, LoopOutput]:
    """The :class:`LoopSpec` of the live runs ``run`` (their batch indices) and an empty
    :class:`LoopOutput`: each distinct reference sampled on the time grid; the disturbances
    at the integration instants t_k + i dt as a table per distinct one when there are few
    (else evaluated per block by the loop)."""
    B, n, n_sub, dt = runs.B, runs.n_ctrl + 1, runs.n_sub, runs.dt
    t_grid = runs.t_grid
    ref_ids: dict[SinusoidalReference, int] = {}
    ref_of = np.array([ref_ids.setdefault(runs.refs[i], len(ref_ids)) for i in run], dtype=int)
    dist_live = runs.dists if run.size == B else [runs.dists[i] for i in run]
    sub_t = np.arange(n_sub) * dt
    dist_ids: dict[Any, int] = {}
    dist_of = np.array([dist_ids.setdefault(d, len(dist_ids)) for d in dist_live], dtype=int)
    if not all(isinstance(d, Disturbance) for d in dist_live):  # any callable d(t) (N)
        dist_tab = np.array([[[d(tk + tj) for tj in sub_t] for tk in t_grid] for d in dist_ids])
    elif len(dist_ids) <= 32:
        dist_tab = disturbance_values(tuple(dist_ids), t_grid[:, None] + sub_t)
    else:
        dist_tab = None
    eff = runs.effects
    spec = LoopSpec(
        plant=runs.plant,
        sensor=runs.sensor,
        n_ctrl=runs.n_ctrl,
        n_sub=n_sub,
        dt=dt,
        control_dt=runs.control_dt,
        run=run,
        controllers=[runs.ctrls[i] for i in run],
        params=[runs.params[i] for i in run],
        models=[runs.models[i] for i in run],
        x0=runs.X0[run],
        xd0=runs.XD0[run],
        force_limit=runs.flim[run],
        noise=None if runs.noise is None else runs.noise[run],
        ref_tab=[r(t_grid) for r in ref_ids],
        ref_of=ref_of,
        disturbances=dist_live,
        dist_zero=all(isinstance(d, Disturbance) and d.kind == "none" for d in dist_live),
        dist_tab=dist_tab,
        dist_of=dist_of,
        threads=runs.threads,
        progress=progress,
        n_delay=eff["n_delay"],
        force_rate_limit=eff["rate"],
        encoder_resolution=eff["resolution"],
        actuator_tau=eff["tau"],
    )
    rec = {
        name: np.full((B, n, w) if w > 1 else (B, n), np.nan)
        for name, w in ARRAY_FIELDS.items()
        if name in runs.fields and name != "t"
    }
    out = LoopOutput(
        rec=rec,
        samples=np.zeros(B, dtype=np.int64),
        divergence_time=np.full(B, np.nan),
        saturated=np.zeros(B, dtype=np.int64),
        active=np.ones(run.size, dtype=bool),
        integrator="RK4" if runs.plant is Plant.ANALYTIC else "mujoco",
    )
    return spec, out


def _metadata(
    runs: _Runs,
    spec: LoopSpec,
    out: LoopOutput,
    status: NDArray,
    errors: list,
    i: int,
    wall: float,
) -> dict[str, Any]:
    """Run i's metadata; a live run that the loop ended becomes ``"diverged"`` (``status``
    and ``errors`` updated)."""
    c, run, plant = runs.ctrls[i], spec.run, runs.plant
    j = int(np.searchsorted(run, i)) if run.size else 0
    if status[i] == "ok" and not out.active[j]:
        status[i] = "diverged"
        errors[i] = (
            f"simulation diverged at t = {out.divergence_time[i]:.4f} s ({plant.value} "
            f"plant, {c.name}): {out.messages[j]}"
        )
    ref, dist = runs.refs[i], runs.dists[i]
    m = {
        "plant": plant.value,
        "sensor": runs.sensor.value
        if (plant is Plant.MUJOCO or runs.sensor is Sensor.ENCODERS)
        else "state",
        "controller": c.name,
        "controller_config": c.to_dict() if hasattr(c, "to_dict") else {},
        "plant_params": runs.params[i].to_dict(),
        "reference": ref.to_dict(),
        "disturbance": dist.to_dict() if isinstance(dist, Disturbance) else repr(dist),
        "x0": runs.X0[i].tolist(),
        "xd0": runs.XD0[i].tolist(),
        "duration_s": runs.duration,
        "dt_s": runs.dt,
        "control_dt_s": runs.control_dt,
        "integrator": out.integrator,
        "force_limit_N": runs.limits[i],
        "versions": software_versions(),
    }
    if runs.effects["meta"] is not None:
        m["implementation"] = runs.effects["meta"]
    if runs.noise is not None:
        m["sensor_noise"] = True
    m.update(runs.metas[i] or {})
    m.update(
        status=str(status[i]),
        samples=int(out.samples[i]),
        saturated_samples=int(out.saturated[i]),
        wall_time_s=wall,
    )
    if errors[i] is not None:
        m["error"] = errors[i]
    return m


def simulate_batch(
    controllers: Controller | Sequence[Controller],
    reference: SinusoidalReference | Sequence[SinusoidalReference],
    *,
    x0: ArrayLike,
    duration: float,
    plant_params: Params | Sequence[Params],
    xd0: ArrayLike | None = None,
    plant: Plant | str = Plant.ANALYTIC,
    dt: float = 1e-3,
    control_dt: float = 1e-3,
    disturbance: Disturbance | Sequence[Disturbance] | None = None,
    force_limit: float | Sequence[float | None] | None = None,
    sensor: Sensor | str = Sensor.POSE,
    mj_model: Any = None,
    threads: int | None = None,
    record: Sequence[str] | None = None,
    progress: ProgressFn | None = None,
    metadata: dict | Sequence[dict] | None = None,
    sensor_noise: ArrayLike | None = None,
    on_infeasible: str = "mark",
    check_feasibility: bool = True,
    loop: str = "auto",
    implementation: Any = None,
) -> BatchResult:
    """Simulate B closed loops in lockstep (see the module docstring for what is per run).

    Args:
        controllers: one controller or B (their ``params`` = controller model, and gains).
        reference: reference for x = (phi, theta, Zc), one or B.
        x0: (3,) or (B, 3) initial x (rad, rad, m); xd0: initial rates (default 0).
        duration: simulated time (s), a multiple of ``control_dt``.
        plant_params: parameters of the simulated manipulator, one or B.
        plant: ``"analytic"`` or ``"mujoco"`` (all runs).
        dt: integration step (s); control_dt: control period (s), a multiple of dt.
        disturbance: leg-force disturbance, one or B (default none).
        force_limit: actuator force limit (N) or None, one or B.
        sensor: ``"pose"`` (the true pose and rate) or ``"encoders"`` (leg lengths and rates
            through the forward kinematics of each run's CONTROLLER parameters), all runs.
        mj_model: MuJoCo only: a prebuilt model (one or B; see the module docstring).
        threads: MuJoCo only: worker threads (default: min(B, CPU count)).
        record: the :data:`~rps3_mj.sim.results.ARRAY_FIELDS` to keep (default all).
        progress: optional ``progress(t, duration)`` (s), called ~100 times.
        metadata: merged into each run's metadata (one dict, or B).
        sensor_noise: (N, 2, 3) or (B, N, 2, 3) additive measurement noise (module
            docstring), or None.
        on_infeasible: ``"mark"`` (status ``"infeasible"``, the others run) or ``"raise"``
            (the WorkspaceError / SingularityError of the first infeasible run, before any
            run starts).
        check_feasibility: False skips the feasibility check (for callers that screened
            their runs already, e.g. a sweep); an infeasible run then diverges instead.
        loop: ``"auto"`` (the compiled loop, :mod:`rps3_mj.sim.period`, where it applies:
            module docstring) or ``"general"`` (always the general loop).
        implementation: a :class:`rps3_mj.sim.effects.Implementation` (control period,
            delay, actuator bandwidth, force-rate limit, encoder resolution, pose / rate
            noise; its control period replaces ``control_dt``) or None (ideal).

    Returns:
        The :class:`BatchResult`.

    Raises:
        ValueError: bad arguments (shapes, steps, unknown plant / sensor / field).
    """
    arguments = dict(locals())  # every argument, by name, for _Runs.of
    if on_infeasible not in ("mark", "raise"):
        raise ValueError(f"on_infeasible must be 'mark' or 'raise', got {on_infeasible!r}")
    if loop not in ("auto", "general"):
        raise ValueError(f"loop must be 'auto' or 'general', got {loop!r}")
    runs = _Runs.of(arguments)
    check0 = time.perf_counter()
    status, errors = _screen(runs, check_feasibility, on_infeasible == "raise")
    wall0 = time.perf_counter()
    spec, out = _loop(runs, np.flatnonzero(status == "ok"), progress)
    if spec.size:
        if loop == "auto" and mujoco_rollout.supports(spec):
            mujoco_rollout.run(spec, out)
        elif loop == "auto" and analytic_rollout.supports(spec):
            analytic_rollout.run(spec, out)  # the same samples, compiled (its docstring)
        else:
            if runs.effects["compiled_only"]:
                raise ValueError(_COMPILED_ONLY)
            _general_loop(spec, out)
    wall = time.perf_counter() - wall0
    metas = [_metadata(runs, spec, out, status, errors, i, wall) for i in range(runs.B)]
    # NaN after the last sample of a diverged run (its rows were not written after it)
    return BatchResult(
        t=runs.t_grid,
        arrays=out.rec,
        samples=out.samples,
        status=status,
        divergence_time=out.divergence_time,
        errors=tuple(errors),
        metadata=tuple(metas),
        wall_time_s=wall,
        check_time_s=wall0 - check0,
    )
