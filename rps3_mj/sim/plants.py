"""The two simulated manipulators behind one interface, batched over runs: the analytic reduced
model (one RK4 over all runs in the independent coordinates) and MuJoCo (``mj_step`` with one
``MjData`` per run, stepped over a thread pool). See :mod:`rps3_mj.sim.batch` for the closed
loop that drives them.

Batch plant interface (what :func:`rps3_mj.sim.batch.simulate_batch` uses), B runs, ``idx``
the indices of the runs still active:

* ``state() -> (x, x_dot)`` (B, 3) true independent coordinates (rad, rad, m) and rates;
* ``legs() -> (l, S)`` (B, 3) leg lengths (m) and rates (m/s); ``loop_violation()`` (B,) (m);
* ``step(F, D, idx, dt) -> {run: message}`` advances the active runs by one control period
  under leg forces F (B, 3) (N) held and disturbances D (B, n_sub, 3) (N, one row per
  integration step); the returned runs failed (non-finite state, a MuJoCo warning, a leg out
  of its stroke, the workspace left, a singularity crossed) and were not advanced;
* ``finish(idx) -> {run: message}``: the final checks.
"""

from __future__ import annotations

import copy
import enum
import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.errors import ForwardKinematicsError
from rps3_mj.model import core
from rps3_mj.model import kinematics as kin
from rps3_mj.model.params import Params
from rps3_mj.model.task_dynamics import TaskModel
from rps3_mj.sim import status
from rps3_mj.sim.status import Failure, Status

__all__ = [
    "AnalyticPlant",
    "MujocoBatch",
    "MujocoPlant",
    "Plant",
    "PlantDiverged",
    "Sensor",
    "encoders_to_task",
    "legs_to_task",
]


class Plant(enum.StrEnum):
    """The simulated manipulator: the analytic reduced model or MuJoCo."""

    ANALYTIC = "analytic"
    MUJOCO = "mujoco"


class Sensor(enum.StrEnum):
    """What the controller reads: the platform pose and rate (``POSE``; on the analytic plant
    the true state), or the leg encoders (l, S) followed by forward kinematics with the
    controller's own model parameters (``ENCODERS``, both plants)."""

    POSE = "pose"
    ENCODERS = "encoders"


class PlantDiverged(Exception):
    """A plant left the region where it is valid (raised by single-run plant methods)."""


def _runs(value: Any, B: int, what: str) -> list:
    """``value`` per run: a sequence of B, or one value for all."""
    if isinstance(value, (list, tuple)):
        if len(value) != B:
            raise ValueError(f"{what}: {len(value)} values for {B} runs")
        return list(value)
    return [value] * B


# --------------------------------------------------------------------------------------------
# state checks: rps3_mj.sim.status (one check, one message table for every plant)
# --------------------------------------------------------------------------------------------
def _failures(
    codes: NDArray[np.int64],
    rows: NDArray,
    params: Sequence[Params],
    x: NDArray,
    xd: NDArray,
    l: NDArray,
) -> dict[int, str]:
    """{rows[j]: message} for the failed codes (rows of the (n, 3) x, x', l)."""
    out: dict[int, str] = {}
    for j in np.flatnonzero(codes):
        i = int(rows[j])
        f = Failure(Status(int(codes[j])), x=x[j], xd=xd[j], l=l[j])
        out[i] = status.message(f, params[i])
    return out


def _det0(params: Sequence[Params], x: NDArray, xd: NDArray) -> NDArray[np.float64]:
    """(B,) det J_x at the runs' states (the sign the singularity check keeps)."""
    return _core_fill(params, x, xd).det_Jx


def _core_fill(params: Sequence[Params], x: NDArray, xd: NDArray, what: int = 0) -> Any:
    """The physics core at the runs' states, each with its plant's parameters."""
    m = core.model(params[0]) if all(p == params[0] for p in params) else core.Model.stack(params)
    return core.fill(m, x, xd, task=True, what=what)


# --------------------------------------------------------------------------------------------
# analytic plant
# --------------------------------------------------------------------------------------------
class AnalyticPlant:
    """RK4 on y = (x, x') with x'' = Mx^-1 (J_x^T (F + d) - bx): each active run's control
    period is :func:`rps3_mj.sim.rk4.period` (the compiled analytic loop's own, called through
    :func:`rps3_mj.sim.rk4.advance`), its state one :data:`rps3_mj.sim.rk4.STATE` record.

    Args:
        params: the simulated manipulator, one :class:`Params` or one per run.
        x0, xd0: (3,) or (B, 3) initial state (rad, rad, m) and rates.

    ``true_state()`` / ``legs()`` keep the single-run shapes (3,) when ``x0`` is (3,).
    ``x`` / ``xd`` are (B, 3) views of the runs' states.
    """

    def __init__(self, params: Params | Sequence[Params], x0: ArrayLike, xd0: ArrayLike) -> None:
        from rps3_mj.sim import rk4

        x0a = np.asarray(x0, dtype=float)
        self._single = x0a.ndim == 1
        x = np.atleast_2d(x0a)
        B = x.shape[0]
        plist = _runs(params, B, "plant params")
        self.params = plist[0] if self._single else plist
        self._params = plist
        self._lims = status.limits(plist)
        st = self._st = np.zeros(B, dtype=rk4.STATE)
        st["x"] = x
        st["xd"] = np.broadcast_to(np.asarray(xd0, dtype=float), (B, 3))
        self.x, self.xd = st["x"], st["xd"]
        d = _core_fill(plist, self.x, self.xd, core.POSE | core.TASK)  # rk4.terms, batched
        st["l"], st["S"], st["bx"], st["det0"] = d.l, d.S, d.bx, d.det_Jx
        st["J"], st["Mx"] = d.Jx.reshape(B, 9), d.Mx.reshape(B, 9)
        m = d.model
        self._plant = (np.array(m.kpar, order="C"), core.LEGS if m.has_legs else 0)
        self._pof = np.zeros(B, dtype=np.int64) if m.kpar.shape[0] == 1 else np.arange(B)

    def state(self) -> tuple[NDArray, NDArray]:
        return self.x, self.xd

    def legs_batch(self) -> tuple[NDArray, NDArray]:
        return self._st["l"], self._st["S"]

    def loop_violation_batch(self) -> NDArray:
        return np.full(self.x.shape[0], math.nan)

    # single-run views (the plant of one run)
    def true_state(self) -> tuple[NDArray, NDArray]:
        if self._single:
            return self.x[0].copy(), self.xd[0].copy()
        return self.x.copy(), self.xd.copy()

    def legs(self) -> NDArray:
        l = self._st["l"]
        return l[0].copy() if self._single else l.copy()

    def loop_violation(self) -> float:
        return math.nan

    def step_batch(
        self, F: NDArray, D: NDArray | None, idx: NDArray, dt: float, n_sub: int
    ) -> dict[int, str]:
        """One control period (``n_sub`` RK4 steps of ``dt``) for the runs ``idx``; D (B,
        n_sub, 3) disturbances (N) or None (none). Returns {run: message} of the runs that
        failed (their state is then the failing one)."""
        from rps3_mj.sim import rk4

        B = self.x.shape[0]
        D = np.zeros((B, n_sub, 3)) if D is None else D
        codes = rk4.advance(self._plant, self._pof, self._st, F, D, idx, dt, self._lims)
        st = self._st
        bad = np.flatnonzero(codes)
        return _failures(codes[bad], bad, self._params, st["x"][bad], st["xd"][bad], st["l"][bad])

    def finish_batch(self, idx: NDArray) -> dict[int, str]:
        return {}

    # single-run API of before the batch (kept for callers of one plant)
    def step(
        self, F: NDArray, disturbance: Callable[[float], NDArray], t: float, n_sub: int, dt: float
    ) -> None:
        if not self._single:
            raise ValueError("AnalyticPlant.step drives one run; use step_batch")
        D = np.array([[disturbance(t + k * dt) for k in range(n_sub)]])
        fails = self.step_batch(np.atleast_2d(F), D, np.array([0]), dt, n_sub)
        if fails:
            raise PlantDiverged(fails[0])


# --------------------------------------------------------------------------------------------
# encoders -> task state (the controller's forward kinematics)
# --------------------------------------------------------------------------------------------
def legs_to_task(
    model: TaskModel,
    l: ArrayLike,
    S: ArrayLike,
    guess: ArrayLike,
    *,
    tol: float = 1e-12,
    max_iter: int = 20,
) -> tuple[NDArray, NDArray]:
    """Deprecated alias of :func:`rps3_mj.model.kinematics.task_from_legs` (the guarded
    forward kinematics) with the estimator given as a :class:`TaskModel`.

    Args:
        model: task model with the estimator's parameters (``model.params``).
        l: (3,) measured leg lengths (m); S: (3,) measured leg rates (m/s).
        guess: (3,) x guess (rad, rad, m).

    Returns:
        x (3,), x' (3,).

    Raises:
        rps3_mj.errors.ForwardKinematicsError: no convergence, or another assembly mode.
    """
    params = model.params
    assert isinstance(params, Params)  # a per-run TaskModel has no single forward kinematics
    return kin.task_from_legs(l, S, params, guess, tol=tol, max_iter=max_iter)


def encoders_to_task(
    estimators: Sequence[Params], l: NDArray, S: NDArray, guess: NDArray, idx: NDArray
) -> tuple[NDArray, NDArray, dict[int, str]]:
    """Guarded forward kinematics (:func:`rps3_mj.model.kinematics.task_from_legs`) of the
    runs ``idx`` (rows of the (B, 3) arrays), each with its estimator ``estimators[i]``: one
    batched call per distinct estimator (run by run only to find a failing run). Returns
    x, x' (B, 3) (NaN rows where it failed) and the failures ``{run: message}``."""
    x = np.full(l.shape, np.nan)
    xd = np.full(l.shape, np.nan)
    fails: dict[int, str] = {}
    groups: dict[Params, list[int]] = {}
    for i in idx:
        groups.setdefault(estimators[i], []).append(int(i))
    for p, rows in groups.items():
        r = np.array(rows)
        try:
            x[r], xd[r] = kin.task_from_legs(l[r], S[r], p, guess[r])
            continue
        except (ForwardKinematicsError, np.linalg.LinAlgError, ZeroDivisionError, ValueError):
            pass
        for i in rows:
            try:
                x[i], xd[i] = kin.task_from_legs(l[i], S[i], p, guess[i])
            except (
                ForwardKinematicsError,
                np.linalg.LinAlgError,
                ZeroDivisionError,
                ValueError,
            ) as exc:
                fails[i] = str(exc)
    return x, xd, fails


# --------------------------------------------------------------------------------------------
# MuJoCo plant
# --------------------------------------------------------------------------------------------
class _Frames:
    """Per-run buffers the MuJoCo plants read into (B rows), converted in one batched call."""

    def __init__(self, B: int, nq: int, nv: int, nsite: int) -> None:
        self.xmat = np.zeros((B, 9))
        self.xpos = np.zeros((B, 3))
        self.vel = np.zeros((B, 6))
        self.qpos = np.zeros((B, nq))
        self.qvel = np.zeros((B, nv))
        self.site = np.zeros((B, nsite, 3))
        self.time = np.zeros(B)


class MujocoPlant:
    """mj_step on the rps3 MuJoCo model of one run; disturbance via qfrc_applied on the slides.

    The model is not modified: if its ``opt.timestep`` differs from ``dt`` a copy with
    ``timestep = dt`` is used (``self.model``). Every read goes through the model's
    :class:`rps3_mj.mj.index.ModelIndex`; MuJoCo's warning counters are compared before and
    after EVERY ``mj_step`` (a grown counter is divergence), as is the clock (a reset).

    Args:
        params: the simulated manipulator (the model is built from it unless ``model``).
        x0, xd0: (3,) initial state (rad, rad, m) and rates.
        dt: integration step (s).
        sensor, estimator: what :meth:`measure` returns (``ENCODERS``: forward kinematics with
            the ``estimator`` parameters, default ``params``).
        model: a prebuilt ``MjModel`` of ``params`` (default
            ``rps3_mj.mj.builder.build(params, visual=False)``).
    """

    def __init__(
        self,
        params: Params,
        x0: ArrayLike,
        xd0: ArrayLike,
        *,
        dt: float,
        sensor: Sensor | str = Sensor.POSE,
        estimator: Params | None = None,
        model: Any = None,
        _frames: tuple[_Frames, int] | None = None,
    ) -> None:
        import mujoco

        from rps3_mj.mj import builder, state
        from rps3_mj.mj.index import ModelIndex

        self._mj = mujoco
        self.params = params
        if model is None:
            m = builder.build(params, visual=False)
            m.opt.timestep = dt
        elif model.opt.timestep != dt:
            m = copy.copy(model)  # never change the caller's model
            m.opt.timestep = dt
        else:
            m = model
        self.model = m
        self.index = ix = ModelIndex.of(m)
        self.data = mujoco.MjData(m)
        q, qd = kin.full_pose_rates(
            np.asarray(x0, dtype=float), np.asarray(xd0, dtype=float), params
        )
        S = kin.leg_rates(q, qd, params)
        state.set_state(m, self.data, q, S, params=params)
        self.dt = float(m.opt.timestep)
        self._frames, self._row = (
            (_Frames(1, ix.nq, ix.nv, ix.nsite), 0) if _frames is None else _frames
        )
        self._refresh()
        self.sensor = Sensor(sensor)
        self._estimator = params if estimator is None else estimator
        self._x_est = self.true_state()[0]
        if self.sensor is Sensor.ENCODERS:
            l0, _ = self._leg_state()
            q_est = kin.forward_kinematics(l0, self._estimator)  # from the home guess
            self._x_est = q_est[list(kin.X_INDEX)]

    def _refresh(self) -> None:
        """Read the current qpos/qvel into the frame buffers (kinematics recomputed first:
        ``mj_step`` leaves ``xpos`` at the step's start)."""
        mj, m, d, ix, f, i = self._mj, self.model, self.data, self.index, self._frames, self._row
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        mj.mj_comVel(m, d)
        mj.mj_objectVelocity(m, d, mj.mjtObj.mjOBJ_BODY, ix.platform, f.vel[i], 0)
        f.xmat[i] = d.xmat[ix.platform]
        f.xpos[i] = d.xpos[ix.platform]
        f.qpos[i] = d.qpos
        f.qvel[i] = d.qvel
        f.site[i] = d.site_xpos
        f.time[i] = d.time

    def _leg_state(self) -> tuple[NDArray, NDArray]:
        f, i, ix = self._frames, self._row, self.index
        return f.qpos[i, ix.slide_qpos], f.qvel[i, ix.slide_dof]

    def true_state(self) -> tuple[NDArray, NDArray]:
        from rps3_mj.mj.state import task_state_from_frames

        f, i = self._frames, self._row
        return task_state_from_frames(f.xmat[i], f.xpos[i], f.vel[i])

    def measure(self) -> tuple[NDArray, NDArray]:
        if self.sensor is Sensor.POSE:
            return self.true_state()
        l, S = self._leg_state()
        x, xd = kin.task_from_legs(l, S, self._estimator, self._x_est)
        self._x_est = x
        return x, xd

    def legs(self) -> NDArray:
        return self._leg_state()[0]

    def loop_violation(self) -> float:
        f, i, ix = self._frames, self._row, self.index
        gap = f.site[i, ix.tip_sites] - f.site[i, ix.ball_sites]
        return float(np.sqrt(np.max(np.sum(gap * gap, axis=1))))

    def _check_warnings(self) -> None:
        names = self.index.new_warnings(np.zeros(len(self.data.warning.number), int), self.data)
        if names:
            raise PlantDiverged(_mujoco_message(Status.MUJOCO_WARNING, names=", ".join(names)))

    def advance(self, F: NDArray, D: NDArray | None, n_sub: int | None = None) -> None:
        """Apply leg forces F (3,) (N) for ``n_sub`` steps with disturbances D (n_sub, 3) (N;
        None: none, ``qfrc_applied`` untouched), then read the new state into the frame
        buffers. Raises :class:`PlantDiverged` on a MuJoCo warning (counters compared after
        every step) or a reset clock. The state checks are ``check_state`` (the batch
        does them for all runs at once)."""
        mj, m, d, ix = self._mj, self.model, self.data, self.index
        if ix.actuators_are_ctrl:
            d.ctrl[:] = F
        else:
            d.ctrl[ix.actuators] = F
        steps = len(D) if D is not None else int(n_sub or 1)
        t_end = d.time + steps * self.dt
        warn = d.warning.number  # a live view of the counters
        before = warn.copy()
        step = mj.mj_step
        if D is None:
            for _ in range(steps):
                step(m, d)
                if (warn > before).any():
                    break
        else:
            dof = ix.slide_dof
            for Dk in D:
                d.qfrc_applied[dof] = Dk
                step(m, d)
                if (warn > before).any():
                    break
        if (warn > before).any():
            names = ", ".join(ix.new_warnings(before, d))
            raise PlantDiverged(_mujoco_message(Status.MUJOCO_WARNING, names=names))
        if abs(d.time - t_end) > 1e-9:
            raise PlantDiverged(_mujoco_message(Status.MUJOCO_RESET))
        self._refresh()

    def step(
        self, F: NDArray, disturbance: Callable[[float], NDArray], t: float, n_sub: int, dt: float
    ) -> None:
        """One control period of ``n_sub`` steps of ``dt`` (must equal the model's) with the
        disturbance evaluated at the start of each step; then the state checks of
        :func:`rps3_mj.sim.status.state_status` (those of every plant), then the slide range."""
        if abs(dt - self.dt) > 1e-15:
            raise ValueError(f"dt = {dt!r} s differs from the plant's timestep {self.dt!r} s")
        if not hasattr(self, "_det0"):
            self._det0 = _det0([self.params], *(a[None] for a in self.true_state()))
        self.advance(
            np.asarray(F, dtype=float), np.array([disturbance(t + k * dt) for k in range(n_sub)])
        )
        f, i = self._frames, self._row
        x, xd = self.true_state()
        fails = _mujoco_checks(
            [self.params],
            self._det0,
            (f.qpos[i : i + 1], f.qvel[i : i + 1], x[None], xd[None]),
            np.array([self.loop_violation()]),
            (self.index.slide_limited[None], self.index.slide_range[None], self.index),
        )
        if fails:
            raise PlantDiverged(fails[0])

    def finish(self) -> None:
        self._check_warnings()


def _mujoco_message(code: Status, **values: str) -> str:
    return status.MESSAGE[code].format(**values)


def _mujoco_checks(
    params: Sequence[Params],
    det0: NDArray,
    state: tuple[NDArray, NDArray, NDArray, NDArray],
    gap: NDArray,
    slides: tuple[NDArray, NDArray, Any],
) -> dict[int, str]:
    """{row: message} of the MuJoCo runs (rows of the arrays) whose state after a control
    period fails: non-finite ``qpos`` / ``qvel``, then :func:`rps3_mj.sim.status.state_status`
    (x, x' from the frames, the legs from ``qpos``, det J_x of the plant's parameters at x,
    the loop gap), then a slide at its range (MuJoCo's own limit, checked last: the stroke
    check above names the same limit where the model was built from ``params``)."""
    qpos, qvel, x, xd = state
    limited, rng, ix = slides
    l = qpos[:, ix.slide_qpos]
    with np.errstate(invalid="ignore"):
        bad_q = ~(np.isfinite(qpos).all(axis=1) & np.isfinite(qvel).all(axis=1))
        at_range = np.any(limited & ((l < rng[..., 0]) | (l > rng[..., 1])), axis=1)
        det = _core_fill(params, x, xd)  # det J_x (NaN outside the workspace: checked first)
    codes = status.state_statuses(x, xd, l, det.det_Jx, det0, gap, status.limits(params))
    codes[bad_q] = Status.STATE_NONFINITE
    codes[(codes == 0) & at_range] = Status.SLIDE_RANGE
    rows = np.arange(len(params))
    return _failures(codes, rows, params, x, xd, l)


def _check_actuator_lag(model: Any, tau: float | None) -> None:
    """A caller's model must have the leg actuators' lag the run asks for (none or tau)."""
    import mujoco

    dyn = np.asarray(model.actuator_dyntype)
    if tau is None:
        ok = bool(np.all(dyn == mujoco.mjtDyn.mjDYN_NONE))
    else:
        ok = bool(
            np.all(dyn == mujoco.mjtDyn.mjDYN_FILTER)
            and np.allclose(model.actuator_dynprm[:, 0], tau, rtol=1e-12, atol=0.0)
        )
    if not ok:
        want = "no actuator dynamics" if tau is None else f'dyntype="filter" with tau = {tau:g} s'
        raise ValueError(
            f"mj_model: the run needs leg actuators with {want}; build the model with "
            "rps3_mj.mj.builder.build(params, actuator_tau=...) or pass mj_model=None"
        )


class MujocoBatch:
    """B MuJoCo runs, one :class:`MujocoPlant` (one ``MjData``) each, stepped in lockstep over
    ``threads`` threads (``mj_step`` releases the GIL; each thread steps a contiguous chunk of
    runs). Models are built once per distinct :class:`Params` (or taken from ``models``).

    Args:
        params: one :class:`Params` or one per run.
        x0, xd0: (B, 3) initial states and rates.
        dt: integration step (s).
        models: None, one ``MjModel`` for all runs, or one per run.
        threads: worker threads (1: no pool).
        actuator_tau: time constant (s) of a first-order lag of every leg actuator (MuJoCo's
            ``dyntype="filter"``, :func:`rps3_mj.mj.builder.build_spec`) or None; a given
            model must have exactly that lag already.
    """

    def __init__(
        self,
        params: Params | Sequence[Params],
        x0: NDArray,
        xd0: NDArray,
        *,
        dt: float,
        models: Any = None,
        threads: int = 1,
        actuator_tau: float | None = None,
    ) -> None:
        from rps3_mj.mj import builder
        from rps3_mj.mj.index import ModelIndex

        B = x0.shape[0]
        plist = _runs(params, B, "plant params")
        mlist = _runs(models, B, "mj_model")
        built: dict[Params, Any] = {}
        copies: dict[int, Any] = {}
        for k, (p, m) in enumerate(zip(plist, mlist, strict=True)):
            if m is None:
                if p not in built:
                    built[p] = builder.build(p, visual=False, actuator_tau=actuator_tau)
                    built[p].opt.timestep = dt
                mlist[k] = built[p]
                continue
            _check_actuator_lag(m, actuator_tau)
            if m.opt.timestep != dt:  # one copy per caller's model, never modified
                if id(m) not in copies:
                    copies[id(m)] = copy.copy(m)
                    copies[id(m)].opt.timestep = dt
                mlist[k] = copies[id(m)]
        ix0 = ModelIndex.of(mlist[0])
        frames = _Frames(B, ix0.nq, ix0.nv, ix0.nsite)
        self.plants: list[MujocoPlant] = []
        for k in range(B):
            ix = ModelIndex.of(mlist[k])
            if (ix.nq, ix.nv, ix.nsite) != (ix0.nq, ix0.nv, ix0.nsite):
                raise ValueError("all MuJoCo models of a batch must have the same structure")
            self.plants.append(
                MujocoPlant(plist[k], x0[k], xd0[k], dt=dt, model=mlist[k], _frames=(frames, k))
            )
        self.frames = frames
        self.index = ix0
        # slide limits per run: the runs' models may differ in them (same structure)
        self._slide_limited = np.array([p.index.slide_limited for p in self.plants])
        self._slide_range = np.array([p.index.slide_range for p in self.plants])
        self.params = plist
        self.model = self.plants[0].model
        self.threads = max(1, min(int(threads), B))
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self._x = np.empty((B, 3))
        self._xd = np.empty((B, 3))
        self._convert(np.arange(B))
        #: (B,) det J_x at x0 (plant parameters): the sign the singularity check keeps.
        self.initial_det = _det0(plist, self._x, self._xd)

    def _convert(self, idx: NDArray) -> None:
        from rps3_mj.mj.state import task_state_from_frames

        f = self.frames
        if idx.size == f.xmat.shape[0]:
            self._x[:], self._xd[:] = task_state_from_frames(f.xmat, f.xpos, f.vel)
        else:
            self._x[idx], self._xd[idx] = task_state_from_frames(
                f.xmat[idx], f.xpos[idx], f.vel[idx]
            )

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def state(self) -> tuple[NDArray, NDArray]:
        return self._x, self._xd

    def legs_batch(self) -> tuple[NDArray, NDArray]:
        ix, f = self.index, self.frames
        return f.qpos[:, ix.slide_qpos], f.qvel[:, ix.slide_dof]

    def loop_violation_batch(self) -> NDArray:
        ix, f = self.index, self.frames
        gap = f.site[:, ix.tip_sites] - f.site[:, ix.ball_sites]
        return np.sqrt(np.max(np.sum(gap * gap, axis=-1), axis=-1))

    def step_batch(
        self, F: NDArray, D: NDArray | None, idx: NDArray, dt: float, n_sub: int
    ) -> dict[int, str]:
        fails: dict[int, str] = {}
        plants = self.plants

        def run(chunk: NDArray) -> None:
            for i in chunk:
                try:
                    plants[i].advance(F[i], None if D is None else D[i], n_sub)
                except PlantDiverged as exc:
                    fails[int(i)] = str(exc)

        if self._pool is None or idx.size < 2:
            run(idx)
        else:
            chunks = [c for c in np.array_split(idx, self.threads) if c.size]
            for fut in [self._pool.submit(run, c) for c in chunks]:
                fut.result()
        ok = np.array([i for i in idx if i not in fails], dtype=int) if fails else idx
        if ok.size:
            self._convert(ok)
            f, ix, full = self.frames, self.index, ok.size == self.frames.qpos.shape[0]
            sub = (lambda a: a) if full else (lambda a: a[ok])
            params = self.params if full else [self.params[i] for i in ok]
            found = _mujoco_checks(
                params,
                sub(self.initial_det),
                (sub(f.qpos), sub(f.qvel), sub(self._x), sub(self._xd)),
                sub(self.loop_violation_batch()),
                (sub(self._slide_limited), sub(self._slide_range), ix),
            )
            fails.update({int(ok[j]): msg for j, msg in found.items()})
        return fails

    def finish_batch(self, idx: NDArray) -> dict[int, str]:
        fails: dict[int, str] = {}
        for i in idx:
            try:
                self.plants[i].finish()
            except PlantDiverged as exc:
                fails[int(i)] = str(exc)
        return fails
