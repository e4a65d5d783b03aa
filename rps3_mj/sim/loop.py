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

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rps3_mj.control.controllers import Controller, TaskState
from rps3_mj.control.references import SinusoidalReference, check_feasible
from rps3_mj.errors import SimulationDiverged
from rps3_mj.model.params import Params
from rps3_mj.sim.plants import (AnalyticPlant, MujocoPlant, Plant, PlantDiverged, Sensor,
                                legs_to_task)
from rps3_mj.sim.results import ARRAY_FIELDS, Result
from rps3_mj.sim.scenario import Disturbance, Scenario

__all__ = ["Plant", "Sensor", "simulate", "run_scenario", "legs_to_task"]

ProgressFn = Callable[[float, float], None]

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
        sim: Any = AnalyticPlant(plant_params, x0a, xd0a)
    else:
        sim = MujocoPlant(plant_params, x0a, xd0a, dt=dt, sensor=sensor,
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
                raise PlantDiverged(f"controller returned non-finite forces {F.tolist()}")
            if k == n_ctrl:
                if hasattr(sim, "finish"):
                    sim.finish()
                break
            sim.step(F, dist, t, n_sub, dt)
            if progress is not None and (k + 1) % report_every == 0:
                progress((k + 1) * control_dt, float(duration))
    except (PlantDiverged, ZeroDivisionError, np.linalg.LinAlgError, ValueError) as exc:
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

