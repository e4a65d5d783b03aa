"""The two simulated manipulators behind one interface: the analytic reduced model (RK4 in the
independent coordinates) and MuJoCo (``mj_step`` on the rps3 MJCF), with the pose or leg-encoder
sensor. See :mod:`rps3_mj.sim.loop` for the closed loop that drives them.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.model import kinematics as kin
from rps3_mj.model.params import Params
from rps3_mj.model.task_dynamics import TaskModel

__all__ = ["Plant", "Sensor", "PlantDiverged", "AnalyticPlant", "MujocoPlant", "legs_to_task"]



class Plant(str, enum.Enum):
    """The simulated manipulator: the analytic reduced model or MuJoCo."""

    ANALYTIC = "analytic"
    MUJOCO = "mujoco"


class Sensor(str, enum.Enum):
    """What the controller reads on the MuJoCo plant (the analytic plant always gives x, x')."""

    POSE = "pose"
    ENCODERS = "encoders"


class PlantDiverged(Exception):
    pass


# --------------------------------------------------------------------------------------------
# plants
# --------------------------------------------------------------------------------------------
def _check_task_state(x: NDArray, xd: NDArray, l: NDArray | None = None,
                      params: Params | None = None) -> None:
    """Raise PlantDiverged if (x, x') is non-finite or outside the workspace, or l outside the
    stroke of ``params`` (when given)."""
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(xd))):
        raise PlantDiverged(f"non-finite state x = {x.tolist()}, x_dot = {xd.tolist()}")
    if x[2] <= 0.0 or math.cos(x[0]) + math.cos(x[1]) <= 0.0:
        raise PlantDiverged(f"platform left the workspace: x = {x.tolist()}")
    if l is None or params is None:
        return
    if not np.all(np.isfinite(l)):
        raise PlantDiverged(f"non-finite leg lengths {l.tolist()}")
    if params.l_min is not None and np.any(l < params.l_min):
        raise PlantDiverged(f"leg below its stroke: l = {l.tolist()} < l_min = {params.l_min} m")
    if params.l_max is not None and np.any(l > params.l_max):
        raise PlantDiverged(f"leg beyond its stroke: l = {l.tolist()} > l_max = {params.l_max} m")


class AnalyticPlant:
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
            raise PlantDiverged(f"analytic model failed: {exc}") from exc
        self.x, self.xd = x, xd
        self._terms = self.model.terms(x, xd)
        _check_task_state(x, xd, self._terms.l, self.params)
        if np.sign(np.linalg.det(self._terms.J)) != np.sign(self._det0):
            raise PlantDiverged(f"crossed a singularity (det J_x changed sign) at x = {x.tolist()}")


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


class MujocoPlant:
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

        from rps3_mj.mj import builder, state

        self._mj = mujoco
        self.params = params
        self.model = builder.build(params, visual=False) if model is None else model
        m = self.model
        m.opt.timestep = dt
        self.data = mujoco.MjData(m)
        q, qd = kin.full_pose_rates(x0, xd0, params)
        S = kin.leg_rates(q, qd, params)
        state.set_state(m, self.data, q, S, params=params)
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
            raise PlantDiverged(f"MuJoCo warning: {', '.join(names)}")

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
                raise PlantDiverged("MuJoCo reset the simulation (bad qacc/qpos/qvel)")
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise PlantDiverged("MuJoCo state became non-finite")
        l = d.qpos[self._slide_qpos]
        lim = m.jnt_limited[self._slide_jnt].astype(bool)
        rng = m.jnt_range[self._slide_jnt]
        if np.any(lim & ((l < rng[:, 0]) | (l > rng[:, 1]))):
            raise PlantDiverged(f"leg reached its slide range: l = {l.tolist()}")
        self._refresh()
        _check_task_state(self._x, self._xd, l, self.params)

    def finish(self) -> None:
        self._check_warnings()


