"""Closed-loop simulation on two plants with one controller interface and one result type.

* ``analytic``: the reduced model (eq. 36) integrated in the independent coordinates
  x = (phi, theta, Zc) with classical RK4 at a fixed step ``dt`` (no constraint drift: the
  dependent coordinates are recomputed from x).
* ``mujoco``: ``mj_step`` on the MuJoCo model of ``rps3_mj.mjmodel`` (its own integrator,
  RK4 by default, at ``dt``). The controller reads either the platform pose sensor (pose and
  its rate, ``Sensor.POSE``) or the leg encoders (l, S) followed by forward kinematics with
  the controller's own model parameters (``Sensor.ENCODERS``), as a real robot would.

Both plants: the controller is sampled every ``control_dt`` (a multiple of ``dt``) and its
force is held (zero-order hold); the force limit ``|F_i| <= force_limit`` is applied here;
the disturbance d (N) is added to the leg forces (eq. 37) — on MuJoCo as a generalized force on
the slide joints (``qfrc_applied``) — evaluated at the start of each integration step and held
over it, identically on both plants. A run that produces non-finite values, a MuJoCo warning,
a leg outside ``params.l_min``/``l_max`` (or the slide range), or a pose outside the workspace
raises :class:`rps3_mj.errors.SimulationDiverged` carrying the partial :class:`Result`.

The library never prints; ``progress(t, duration)`` is an optional callback.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj import kinematics as kin
from rps3_mj.controllers import Controller, TaskState
from rps3_mj.errors import SimulationDiverged
from rps3_mj.params import Params
from rps3_mj.results import ARRAY_FIELDS, Result
from rps3_mj.scenarios import Disturbance, Scenario
from rps3_mj.task_dynamics import TaskModel
from rps3_mj.trajectories import SinusoidalReference, check_feasible

__all__ = ["Plant", "Sensor", "simulate", "run_scenario", "legs_to_task"]

ProgressFn = Callable[[float, float], None]


class Plant(str, enum.Enum):
    """The simulated manipulator: the analytic reduced model or MuJoCo."""

    ANALYTIC = "analytic"
    MUJOCO = "mujoco"


class Sensor(str, enum.Enum):
    """What the controller reads on the MuJoCo plant (the analytic plant always gives x, x')."""

    POSE = "pose"
    ENCODERS = "encoders"


class _Diverged(Exception):
    pass


# --------------------------------------------------------------------------------------------
# plants
# --------------------------------------------------------------------------------------------
def _check_task_state(x: NDArray, xd: NDArray, l: NDArray | None = None,
                      params: Params | None = None) -> None:
    """Raise _Diverged if (x, x') is non-finite or outside the workspace, or l outside the
    stroke of ``params`` (when given)."""
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(xd))):
        raise _Diverged(f"non-finite state x = {x.tolist()}, x_dot = {xd.tolist()}")
    if x[2] <= 0.0 or math.cos(x[0]) + math.cos(x[1]) <= 0.0:
        raise _Diverged(f"platform left the workspace: x = {x.tolist()}")
    if l is None or params is None:
        return
    if not np.all(np.isfinite(l)):
        raise _Diverged(f"non-finite leg lengths {l.tolist()}")
    if params.l_min is not None and np.any(l < params.l_min):
        raise _Diverged(f"leg below its stroke: l = {l.tolist()} < l_min = {params.l_min} m")
    if params.l_max is not None and np.any(l > params.l_max):
        raise _Diverged(f"leg beyond its stroke: l = {l.tolist()} > l_max = {params.l_max} m")


class _AnalyticPlant:
    """RK4 on y = (x, x') with x'' = Mx^-1 (J_x^T (F + d) - bx)."""

    def __init__(self, params: Params, x0: NDArray, xd0: NDArray) -> None:
        self.params = params
        self.model = TaskModel(params)
        self.x = np.array(x0, dtype=float)
        self.xd = np.array(xd0, dtype=float)
        self._terms = self.model.terms(self.x, self.xd)
        self._det0 = float(np.linalg.det(self._terms.J))

    def true_state(self) -> tuple[NDArray, NDArray]:
        return self.x.copy(), self.xd.copy()

    measure = true_state

    def legs(self) -> NDArray:
        return self._terms.l

    def loop_violation(self) -> float:
        return math.nan

    def _acc(self, x: NDArray, xd: NDArray, u: NDArray, terms: Any = None) -> NDArray:
        m = self.model.terms(x, xd) if terms is None else terms
        return np.linalg.solve(m.Mx, m.J.T @ u - m.bx)

    def step(self, F: NDArray, disturbance: Callable[[float], NDArray], t: float,
             n_sub: int, dt: float) -> None:
        x, xd = self.x, self.xd
        try:
            for k in range(n_sub):
                u = F + disturbance(t + k * dt)
                a1 = self._acc(x, xd, u, self._terms if k == 0 else None)
                x2, v2 = x + 0.5 * dt * xd, xd + 0.5 * dt * a1
                a2 = self._acc(x2, v2, u)
                x3, v3 = x + 0.5 * dt * v2, xd + 0.5 * dt * a2
                a3 = self._acc(x3, v3, u)
                x4, v4 = x + dt * v3, xd + dt * a3
                a4 = self._acc(x4, v4, u)
                x = x + dt / 6.0 * (xd + 2.0 * v2 + 2.0 * v3 + v4)
                xd = xd + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
                _check_task_state(x, xd)
        except (ZeroDivisionError, np.linalg.LinAlgError, ValueError) as exc:
            raise _Diverged(f"analytic model failed: {exc}") from exc
        self.x, self.xd = x, xd
        self._terms = self.model.terms(x, xd)
        _check_task_state(x, xd, self._terms.l, self.params)
        if np.sign(np.linalg.det(self._terms.J)) != np.sign(self._det0):
            raise _Diverged(f"crossed a singularity (det J_x changed sign) at x = {x.tolist()}")


def legs_to_task(model: TaskModel, l: ArrayLike, S: ArrayLike, guess: ArrayLike, *,
                 tol: float = 1e-12, max_iter: int = 20) -> tuple[NDArray, NDArray]:
    """Leg encoders to task state: Newton on ``l(x) = l`` from ``guess``, then ``x' = J_x^-1 S``.

    Uses ``model`` (the estimator's parameters). From a guess one control period old, 1-2
    iterations reach ``tol``.

    Args:
        model: task model with the estimator's parameters.
        l: (3,) measured leg lengths (m); S: (3,) measured leg rates (m/s).
        guess: (3,) x guess (rad, rad, m).

    Returns:
        x (3,), x' (3,).

    Raises:
        rps3_mj.errors.ForwardKinematicsError: no convergence.
    """
    from rps3_mj.errors import ForwardKinematicsError

    la = np.asarray(l, dtype=float)
    x = np.array(guess, dtype=float)
    zero = np.zeros(3)
    res = math.inf
    for it in range(max_iter):
        m = model.terms(x, zero)
        r = m.l - la
        res = float(np.max(np.abs(r)))
        if res <= tol:
            return x, np.linalg.solve(m.J, np.asarray(S, dtype=float))
        x = x - np.linalg.solve(m.J, r)
    raise ForwardKinematicsError(f"encoder forward kinematics did not converge: residual "
                                 f"{res:.3g} m after {max_iter} iterations", residual=res,
                                 iterations=max_iter, q=x)


class _MujocoPlant:
    """mj_step on the rps3 MuJoCo model; disturbance via qfrc_applied on the slides.

    The per-sample reads (platform pose and rate, leg state, loop gaps) use ids cached here
    instead of ``mjmodel.platform_pose`` / ``leg_state`` / ``loop_violation``, which look the
    names up on every call (~0.1 ms each); ``tests/test_simulate.py`` checks that both agree.
    """

    #: MuJoCo's warning counters are read every this many control steps (reading all eight
    #: costs ~0.2 ms); in between, a warning that resets the state is caught by the clock.
    WARNING_STRIDE = 50

    def __init__(self, params: Params, x0: NDArray, xd0: NDArray, *, dt: float,
                 sensor: Sensor, estimator: Params, model: Any = None) -> None:
        import mujoco

        from rps3_mj import mjmodel

        self._mj = mujoco
        self.params = params
        self.model = mjmodel.build(params, visual=False) if model is None else model
        m = self.model
        m.opt.timestep = dt
        self.data = mujoco.MjData(m)
        q, qd = kin.full_pose_rates(x0, xd0, params)
        S = kin.leg_rates(q, qd, params)
        mjmodel.set_state(m, self.data, q, S, params=params)
        slide = [m.joint(f"leg{i}_slide").id for i in (1, 2, 3)]
        self._slide_jnt = np.array(slide)
        self._slide_dof = m.jnt_dofadr[slide].copy()
        self._slide_qpos = m.jnt_qposadr[slide].copy()
        self._act = np.array([m.actuator(f"leg{i}").id for i in (1, 2, 3)])
        self._platform = m.body("platform").id
        self._tips = np.array([m.site(f"leg{i}_tip").id for i in (1, 2, 3)])
        self._balls = np.array([m.site(f"platform_b{i}").id for i in (1, 2, 3)])
        self._vel = np.zeros(6)
        self._steps = 0
        self.sensor = sensor
        self._estimator = TaskModel(estimator)
        self._x_est = np.array(x0, dtype=float)
        self._refresh()
        if sensor is Sensor.ENCODERS:
            l0, _ = self._leg_state()
            q_est = kin.forward_kinematics(l0, estimator)       # from the home guess
            self._x_est = q_est[list(kin.X_INDEX)]

    def _refresh(self) -> None:
        """Kinematics of the current qpos/qvel (mj_step leaves xpos at the step's start)."""
        mj, m, d = self._mj, self.model, self.data
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        mj.mj_comVel(m, d)
        eul = kin.euler_angles(d.xmat[self._platform].reshape(3, 3))
        mj.mj_objectVelocity(m, d, mj.mjtObj.mjOBJ_BODY, self._platform, self._vel, 0)
        eul_dot = np.linalg.solve(kin.euler_rate_matrix(eul), self._vel[:3])
        self._x = np.array([eul[0], eul[1], d.xpos[self._platform, 2]])
        self._xd = np.array([eul_dot[0], eul_dot[1], self._vel[5]])
        gap = d.site_xpos[self._tips] - d.site_xpos[self._balls]
        self._gap = float(np.sqrt(np.max(np.sum(gap * gap, axis=1))))

    def _leg_state(self) -> tuple[NDArray, NDArray]:
        d = self.data
        return d.qpos[self._slide_qpos].copy(), d.qvel[self._slide_dof].copy()

    def true_state(self) -> tuple[NDArray, NDArray]:
        return self._x.copy(), self._xd.copy()

    def measure(self) -> tuple[NDArray, NDArray]:
        if self.sensor is Sensor.POSE:
            return self.true_state()
        l, S = self._leg_state()
        x, xd = legs_to_task(self._estimator, l, S, self._x_est)
        self._x_est = x
        return x, xd

    def legs(self) -> NDArray:
        return self._leg_state()[0]

    def loop_violation(self) -> float:
        return self._gap

    def _check_warnings(self) -> None:
        d = self.data
        names = [self._mj.mjtWarning(i).name for i, w in enumerate(d.warning) if w.number > 0]
        if names:
            raise _Diverged(f"MuJoCo warning: {', '.join(names)}")

    def step(self, F: NDArray, disturbance: Callable[[float], NDArray], t: float,
             n_sub: int, dt: float) -> None:
        m, d = self.model, self.data
        d.ctrl[self._act] = F
        t0 = d.time
        for k in range(n_sub):
            d.qfrc_applied[self._slide_dof] = disturbance(t + k * dt)
            self._mj.mj_step(m, d)
        self._steps += 1
        if abs(d.time - (t0 + n_sub * dt)) > 1e-9 or self._steps % self.WARNING_STRIDE == 0:
            self._check_warnings()
            if abs(d.time - (t0 + n_sub * dt)) > 1e-9:
                raise _Diverged("MuJoCo reset the simulation (bad qacc/qpos/qvel)")
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise _Diverged("MuJoCo state became non-finite")
        l = d.qpos[self._slide_qpos]
        lim = m.jnt_limited[self._slide_jnt].astype(bool)
        rng = m.jnt_range[self._slide_jnt]
        if np.any(lim & ((l < rng[:, 0]) | (l > rng[:, 1]))):
            raise _Diverged(f"leg reached its slide range: l = {l.tolist()}")
        self._refresh()
        _check_task_state(self._x, self._xd, l, self.params)

    def finish(self) -> None:
        self._check_warnings()


# --------------------------------------------------------------------------------------------
# the loop
# --------------------------------------------------------------------------------------------
def _steps(value: float, unit: float, what: str) -> int:
    n = round(value / unit)
    if n < 1 or abs(n * unit - value) > 1e-9 * max(1.0, value):
        raise ValueError(f"{what} = {value!r} s must be a positive multiple of {unit!r} s")
    return int(n)


def simulate(controller: Controller, reference: SinusoidalReference, *, x0: ArrayLike,
             duration: float, plant_params: Params, xd0: ArrayLike | None = None,
             plant: Plant | str = Plant.ANALYTIC, dt: float = 1e-3, control_dt: float = 1e-3,
             disturbance: Disturbance | None = None, force_limit: float | None = None,
             sensor: Sensor | str = Sensor.POSE, mj_model: Any = None,
             progress: ProgressFn | None = None, metadata: dict | None = None) -> Result:
    """Run a closed-loop simulation.

    Args:
        controller: an FL or SMC controller (its ``params`` is the controller's model).
        reference: reference for x = (phi, theta, Zc).
        x0: (3,) initial x (rad, rad, m); xd0: (3,) initial rates (default 0).
        duration: simulated time (s), a multiple of ``control_dt``.
        plant_params: parameters of the simulated manipulator.
        plant: ``"analytic"`` or ``"mujoco"``.
        dt: integration step (s); control_dt: control period (s), a multiple of dt.
        disturbance: leg-force disturbance (default none).
        force_limit: actuator force limit (N) or None.
        sensor: MuJoCo only: ``"pose"`` or ``"encoders"`` (estimator = controller's params).
        mj_model: MuJoCo only: a prebuilt ``MjModel`` (default
            ``mjmodel.build(plant_params, visual=False)``: the visual meshes carry no mass and
            take 0.9 s to build); its ``opt.timestep`` is set to ``dt``.
        progress: optional callback ``progress(t, duration)`` (s), called ~100 times.
        metadata: extra metadata merged into the result's.

    Returns:
        The :class:`Result`, sampled at the control instants 0, control_dt, ..., duration.

    Raises:
        ValueError: bad arguments.
        WorkspaceError, SingularityError: the reference or x0 is infeasible for the plant or
            the controller model (checked before anything runs).
        SimulationDiverged: the run diverged (``.result`` holds the samples up to then).
    """
    plant = Plant(plant)
    sensor = Sensor(sensor)
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be finite and > 0 s, got {duration!r}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be finite and > 0 s, got {dt!r}")
    n_sub = _steps(control_dt, dt, "control_dt")
    n_ctrl = _steps(duration, control_dt, "duration")
    if force_limit is not None and not (math.isfinite(force_limit) and force_limit > 0):
        raise ValueError(f"force_limit must be > 0 N or None, got {force_limit!r}")
    x0a = np.asarray(x0, dtype=float).reshape(3)
    xd0a = np.zeros(3) if xd0 is None else np.asarray(xd0, dtype=float).reshape(3)
    dist = Disturbance() if disturbance is None else disturbance
    # feasibility before anything runs: the plant must reach the reference and x0, and the
    # controller's model must be able to evaluate them
    check_feasible(reference, plant_params, duration, extra_states=[x0a])
    if controller.params != plant_params:
        check_feasible(reference, controller.params, duration, extra_states=[x0a])

    wall0 = time.perf_counter()
    if plant is Plant.ANALYTIC:
        sim: Any = _AnalyticPlant(plant_params, x0a, xd0a)
    else:
        sim = _MujocoPlant(plant_params, x0a, xd0a, dt=dt, sensor=sensor,
                           estimator=controller.params, model=mj_model)

    n = n_ctrl + 1
    rec = {name: np.full((n, w) if w > 1 else (n,), np.nan) for name, w in ARRAY_FIELDS.items()}
    saturated = 0
    report_every = max(1, n_ctrl // 100)
    meta = {"plant": plant.value, "sensor": sensor.value if plant is Plant.MUJOCO else "state",
            "controller": controller.name, "controller_config": controller.describe(),
            "plant_params": plant_params.to_dict(), "reference": reference.describe(),
            "disturbance": dist.describe(), "x0": x0a.tolist(), "xd0": xd0a.tolist(),
            "duration_s": float(duration), "dt_s": dt, "control_dt_s": control_dt,
            "integrator": "RK4" if plant is Plant.ANALYTIC else "mujoco:" + str(
                sim.model.opt.integrator), "force_limit_N": force_limit}
    meta.update(metadata or {})

    def _result(k_last: int, status: str) -> Result:
        m = dict(meta, status=status, samples=k_last + 1, saturated_samples=saturated,
                 wall_time_s=time.perf_counter() - wall0)
        return Result(metadata=m, **{name: a[:k_last + 1] for name, a in rec.items()})

    k = 0
    t = 0.0
    try:
        for k in range(n):
            t = k * control_dt
            x, xd = sim.true_state()
            xm, xdm = sim.measure()
            ref = reference(t)
            out = controller.compute(t, TaskState(xm, xdm), ref)
            F = out.F
            if force_limit is not None:
                Fc = np.clip(F, -force_limit, force_limit)
                saturated += int(np.any(Fc != F))
                F = Fc
            rec["t"][k] = t
            rec["x"][k], rec["xd"][k] = x, xd
            rec["x_ref"][k], rec["xd_ref"][k] = ref.x, ref.xd
            rec["e"][k], rec["e_dot"][k] = x - ref.x, xd - ref.xd
            rec["F"][k] = F
            rec["disturbance"][k] = dist(t)
            rec["s"][k] = out.s
            rec["xdd_star"][k] = out.xdd_star
            rec["S_dot_star"][k] = out.S_dot_star
            rec["l"][k] = sim.legs()
            rec["loop_violation"][k] = sim.loop_violation()
            if not np.all(np.isfinite(F)):
                raise _Diverged(f"controller returned non-finite forces {F.tolist()}")
            if k == n_ctrl:
                if hasattr(sim, "finish"):
                    sim.finish()
                break
            sim.step(F, dist, t, n_sub, dt)
            if progress is not None and (k + 1) % report_every == 0:
                progress((k + 1) * control_dt, float(duration))
    except (_Diverged, ZeroDivisionError, np.linalg.LinAlgError, ValueError) as exc:
        partial = _result(k, "diverged")
        raise SimulationDiverged(f"simulation diverged at t = {t:.4f} s ({plant.value} plant, "
                                 f"{controller.name}): {exc}", result=partial,
                                 time=t) from exc
    return _result(n_ctrl, "ok")


def run_scenario(scenario: Scenario, controller: str = "smc", *,
                 plant: Plant | str = Plant.MUJOCO, duration: float | None = None,
                 sensor: Sensor | str = Sensor.POSE, mj_model: Any = None,
                 progress: ProgressFn | None = None) -> Result:
    """Simulate a named scenario (``rps3_mj.scenarios``) with the ``"smc"`` or ``"fl"``
    controller it defines; ``duration`` overrides the scenario's (s)."""
    ctrl = scenario.controller(controller)
    return simulate(ctrl, scenario.reference, x0=scenario.x0, xd0=scenario.xd0,
                    duration=scenario.duration if duration is None else duration,
                    plant_params=scenario.plant_params, plant=plant, dt=scenario.dt,
                    control_dt=scenario.control_dt, disturbance=scenario.disturbance,
                    force_limit=scenario.force_limit, sensor=sensor, mj_model=mj_model,
                    progress=progress,
                    metadata={"scenario": scenario.name, "scenario_config": scenario.describe()})
