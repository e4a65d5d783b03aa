"""Closed-loop simulation on two plants with one controller interface and one result type.

* ``analytic``: the reduced model (eq. 36) integrated in the independent coordinates
  x = (phi, theta, Zc) with classical RK4 at a fixed step ``dt`` (no constraint drift: the
  dependent coordinates are recomputed from x).
* ``mujoco``: ``mj_step`` on the MuJoCo model of ``rps3_mj.mjmodel`` (its own integrator,
  RK4 by default, at ``dt``).

On both plants the controller reads either the platform pose and its rate (``Sensor.POSE``;
the true state) or the leg encoders (l, S) followed by forward kinematics with the
controller's own model parameters (``Sensor.ENCODERS``), as a real robot would.

Both plants: the controller is sampled every ``control_dt`` (a multiple of ``dt``) and its
force is held (zero-order hold); the force limit ``|F_i| <= force_limit`` is applied here;
the disturbance d (N) is added to the leg forces (eq. 37) — on MuJoCo as a generalized force on
the slide joints (``qfrc_applied``) — evaluated at the start of each integration step and held
over it, identically on both plants. A run that produces non-finite values, a MuJoCo warning,
a leg outside ``params.l_min``/``l_max`` (or the slide range), or a pose outside the workspace
raises :class:`rps3_mj.errors.SimulationDiverged` carrying the partial :class:`Result`.

Batches: :func:`simulate` and :func:`run_scenario` also take B runs at once (per-run
controllers, references, initial states, plant parameters, disturbances, force limits: pass
sequences or (B, 3) arrays) and then return a :class:`rps3_mj.sim.batch.BatchResult`, in
which a diverged run is marked instead of raised; see :mod:`rps3_mj.sim.batch`. One run is the
B = 1 case of the same loop.

The library never prints; ``progress(t, duration)`` is an optional callback.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, overload

import numpy as np
from numpy.typing import ArrayLike

from rps3_mj.control.controllers import Controller
from rps3_mj.control.references import SinusoidalReference
from rps3_mj.errors import SimulationDiverged
from rps3_mj.model.params import Params
from rps3_mj.sim.batch import BatchResult, batch_size, simulate_batch
from rps3_mj.sim.plants import Plant, Sensor
from rps3_mj.sim.results import Result
from rps3_mj.sim.scenario import Disturbance, Scenario

__all__ = [
    "run_scenario",
    "simulate",
]

ProgressFn = Callable[[float, float], None]


# --------------------------------------------------------------------------------------------
# one run (B = 1) or a batch
# --------------------------------------------------------------------------------------------
def simulate(
    controller: Controller | Sequence[Controller],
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
    progress: ProgressFn | None = None,
    metadata: dict[str, Any] | Sequence[dict[str, Any]] | None = None,
    threads: int | None = None,
) -> Result | BatchResult:
    """Run a closed-loop simulation (or B of them: see below).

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
        sensor: ``"pose"`` or ``"encoders"`` (leg lengths + the forward kinematics of the
            controller's params), on either plant.
        mj_model: MuJoCo only: a prebuilt ``MjModel`` (default
            ``mjmodel.build(plant_params, visual=False)``: the visual meshes carry no mass and
            take 0.9 s to build); never modified (a copy is stepped if its ``opt.timestep``
            is not ``dt``).
        progress: optional callback ``progress(t, duration)`` (s), called ~100 times.
        metadata: extra metadata merged into the result's.
        threads: batches on MuJoCo: worker threads (default min(B, CPU count)).

    Batches: if any of ``controller``, ``reference``, ``plant_params``, ``disturbance``,
    ``force_limit``, ``mj_model``, ``metadata`` is a list / tuple of B values or ``x0`` /
    ``xd0`` is (B, 3), the B runs are simulated in lockstep and a
    :class:`~rps3_mj.sim.batch.BatchResult` is returned (diverged and infeasible runs are
    marked in it, nothing is raised for them): :func:`rps3_mj.sim.batch.simulate_batch`.

    Returns:
        The :class:`Result`, sampled at the control instants 0, control_dt, ..., duration.

    Raises:
        ValueError: bad arguments.
        WorkspaceError, SingularityError: the reference or x0 is infeasible for the plant or
            the controller model (checked before anything runs).
        SimulationDiverged: the run diverged (``.result`` holds the samples up to then).
    """
    kw = dict(
        x0=x0,
        duration=duration,
        plant_params=plant_params,
        xd0=xd0,
        plant=plant,
        dt=dt,
        control_dt=control_dt,
        disturbance=disturbance,
        force_limit=force_limit,
        sensor=sensor,
        mj_model=mj_model,
        threads=threads,
        record=None,
        progress=progress,
        metadata=metadata,
    )
    if (
        batch_size(
            controller,
            reference,
            x0,
            xd0,
            plant_params,
            disturbance,
            force_limit,
            mj_model,
            metadata,
        )
        is not None
    ):
        return simulate_batch(controller, reference, **kw)
    batch = simulate_batch(controller, reference, on_infeasible="raise", **kw)
    res = batch[0]
    if batch.status[0] == "diverged":
        raise SimulationDiverged(
            str(batch.errors[0]), result=res, time=float(batch.divergence_time[0])
        )
    return res


@overload
def run_scenario(
    scenario: Scenario,
    controller: str = ...,
    *,
    plant: Plant | str = ...,
    duration: float | None = ...,
    sensor: Sensor | str = ...,
    mj_model: Any = ...,
    progress: ProgressFn | None = ...,
    threads: int | None = ...,
) -> Result: ...
@overload
def run_scenario(
    scenario: Scenario | Sequence[Scenario],
    controller: list[str] | tuple[str, ...],
    *,
    plant: Plant | str = ...,
    duration: float | None = ...,
    sensor: Sensor | str = ...,
    mj_model: Any = ...,
    progress: ProgressFn | None = ...,
    threads: int | None = ...,
) -> BatchResult: ...
@overload
def run_scenario(
    scenario: list[Scenario] | tuple[Scenario, ...],
    controller: str | Sequence[str] = ...,
    *,
    plant: Plant | str = ...,
    duration: float | None = ...,
    sensor: Sensor | str = ...,
    mj_model: Any = ...,
    progress: ProgressFn | None = ...,
    threads: int | None = ...,
) -> BatchResult: ...
def run_scenario(
    scenario: Scenario | Sequence[Scenario],
    controller: str | Sequence[str] = "smc",
    *,
    plant: Plant | str = Plant.MUJOCO,
    duration: float | None = None,
    sensor: Sensor | str = Sensor.POSE,
    mj_model: Any = None,
    progress: ProgressFn | None = None,
    threads: int | None = None,
) -> Result | BatchResult:
    """Simulate a named scenario (``rps3_mj.scenarios``) with the ``"smc"`` or ``"fl"``
    controller it defines; ``duration`` overrides the scenario's (s).

    A sequence of scenarios and/or of controller names (broadcast against each other, e.g.
    ``run_scenario(sc, ["smc", "fl"])``) runs them as one batch and returns a
    :class:`~rps3_mj.sim.batch.BatchResult`; the scenarios must share ``duration``, ``dt``
    and ``control_dt``.
    """
    if isinstance(scenario, Scenario) and isinstance(controller, str):
        ctrl = scenario.controller(controller)
        return simulate(
            ctrl,
            scenario.reference,
            x0=scenario.x0,
            xd0=scenario.xd0,
            duration=scenario.duration if duration is None else duration,
            plant_params=scenario.plant_params,
            plant=plant,
            dt=scenario.dt,
            control_dt=scenario.control_dt,
            disturbance=scenario.disturbance,
            force_limit=scenario.force_limit,
            sensor=sensor,
            mj_model=mj_model,
            progress=progress,
            metadata={"scenario": scenario.name, "scenario_config": scenario.to_dict()},
        )
    scs = list(scenario) if isinstance(scenario, (list, tuple)) else None
    kinds = list(controller) if isinstance(controller, (list, tuple)) else None
    B = len(scs) if scs is not None else len(kinds)  # type: ignore[arg-type]
    if scs is not None and kinds is not None and len(scs) != len(kinds):
        raise ValueError(f"{len(scs)} scenarios for {len(kinds)} controllers")
    scs = scs or [scenario] * B
    kinds = kinds or [controller] * B
    if B < 1:
        raise ValueError("run_scenario needs at least one scenario")
    grid = {(s.duration if duration is None else duration, s.dt, s.control_dt) for s in scs}
    if len(grid) > 1:
        raise ValueError(
            f"a batch of scenarios must share duration, dt and control_dt, got {sorted(grid)}"
        )
    dur, dt, cdt = grid.pop()
    return simulate_batch(
        [s.controller(k) for s, k in zip(scs, kinds, strict=True)],
        [s.reference for s in scs],
        x0=np.array([s.x0 for s in scs]),
        xd0=np.array([s.xd0 for s in scs]),
        duration=dur,
        plant_params=[s.plant_params for s in scs],
        plant=plant,
        dt=dt,
        control_dt=cdt,
        disturbance=[s.disturbance for s in scs],
        force_limit=[s.force_limit for s in scs],
        sensor=sensor,
        mj_model=mj_model,
        threads=threads,
        progress=progress,
        metadata=[{"scenario": s.name, "scenario_config": s.to_dict()} for s in scs],
    )
