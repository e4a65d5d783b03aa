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

One run, one type: :func:`simulate` and :func:`run_scenario` return a :class:`Result` and
raise :class:`~rps3_mj.errors.SimulationDiverged`; a batched argument (a list / tuple, a (B, 3)
state) is a TypeError. B runs at once: :func:`rps3_mj.sim.batch.simulate_batch` and
:func:`run_scenarios` return a :class:`rps3_mj.sim.batch.BatchResult`, in which a diverged run
is marked instead of raised. One run is the B = 1 case of the same loop.

The library never prints; ``progress(t, duration)`` is an optional callback.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rps3_mj.control.controllers import Controller
from rps3_mj.control.references import SinusoidalReference
from rps3_mj.errors import SimulationDiverged
from rps3_mj.model.params import Params
from rps3_mj.sim.batch import BatchResult, simulate_batch
from rps3_mj.sim.plants import Plant, Sensor
from rps3_mj.sim.results import Result
from rps3_mj.sim.scenario import Disturbance, Scenario

__all__ = [
    "run_scenario",
    "run_scenarios",
    "simulate",
]

ProgressFn = Callable[[float, float], None]


# --------------------------------------------------------------------------------------------
# one run
# --------------------------------------------------------------------------------------------
def simulate(
    controller: Controller,
    reference: SinusoidalReference,
    *,
    x0: ArrayLike,
    duration: float,
    plant_params: Params,
    xd0: ArrayLike | None = None,
    plant: Plant | str = Plant.ANALYTIC,
    dt: float = 1e-3,
    control_dt: float = 1e-3,
    disturbance: Disturbance | None = None,
    force_limit: float | None = None,
    sensor: Sensor | str = Sensor.POSE,
    mj_model: Any = None,
    progress: ProgressFn | None = None,
    metadata: dict[str, Any] | None = None,
    implementation: Any = None,
) -> Result:
    """Run one closed-loop simulation (B runs: :func:`rps3_mj.sim.batch.simulate_batch`).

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
        implementation: the effects of a real implementation
            (:class:`rps3_mj.sim.effects.Implementation`: control period, delay, actuator
            bandwidth, force-rate limit, encoder resolution, pose / rate noise) or None
            (ideal); see :func:`~rps3_mj.sim.batch.simulate_batch`.

    Returns:
        The :class:`Result`, sampled at the control instants 0, control_dt, ..., duration.

    Raises:
        TypeError: a per-run argument given as a batch (a list / tuple, or (B, 3) ``x0`` /
            ``xd0``): that is :func:`~rps3_mj.sim.batch.simulate_batch`.
        ValueError: bad arguments.
        WorkspaceError, SingularityError: the reference or x0 is infeasible for the plant or
            the controller model (checked before anything runs).
        SimulationDiverged: the run diverged (``.result`` holds the samples up to then).
    """
    _refuse_batch(
        "simulate",
        "rps3_mj.sim.batch.simulate_batch",
        controller=controller,
        reference=reference,
        x0=x0,
        xd0=xd0,
        plant_params=plant_params,
        disturbance=disturbance,
        force_limit=force_limit,
        mj_model=mj_model,
        metadata=metadata,
    )
    batch = simulate_batch(
        controller,
        reference,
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
        progress=progress,
        metadata=metadata,
        on_infeasible="raise",
        implementation=implementation,
    )
    res = batch[0]
    if batch.status[0] == "diverged":
        raise SimulationDiverged(
            str(batch.errors[0]), result=res, time=float(batch.divergence_time[0])
        )
    return res


def _refuse_batch(function: str, batch_function: str, **per_run: Any) -> None:
    """A one-run function given a batch (a list / tuple; for the states ``x0`` / ``xd0``, a
    (B, 3) array, since a (3,) list is one state): one-line TypeError that names the batch
    function."""
    for name, value in per_run.items():
        state = name in ("x0", "xd0")
        if (state and value is not None and np.ndim(value) == 2) or (
            not state and isinstance(value, (list, tuple))
        ):
            raise TypeError(
                f"{function}() runs one closed loop, but {name} is a batch "
                f"({type(value).__name__} of {len(value)}); use {batch_function}() for B runs"
            )


def run_scenario(
    scenario: Scenario,
    controller: str = "smc",
    *,
    plant: Plant | str = Plant.MUJOCO,
    duration: float | None = None,
    sensor: Sensor | str = Sensor.POSE,
    mj_model: Any = None,
    progress: ProgressFn | None = None,
    implementation: Any = None,
) -> Result:
    """Simulate a named scenario (``rps3_mj.scenarios``) with the ``"smc"`` or ``"fl"``
    controller it defines; ``duration`` overrides the scenario's (s); ``implementation`` as
    for :func:`simulate`.

    Several scenarios and/or controllers as one batch: :func:`run_scenarios`.

    Raises:
        TypeError: a list / tuple of scenarios or controller names (:func:`run_scenarios`).
        ValueError, WorkspaceError, SingularityError, SimulationDiverged: as :func:`simulate`.
    """
    _refuse_batch(
        "run_scenario",
        "rps3_mj.sim.loop.run_scenarios",
        scenario=scenario,
        controller=controller,
        mj_model=mj_model,
    )
    return simulate(
        scenario.controller(controller),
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
        metadata=_scenario_metadata(scenario),
        implementation=implementation,
    )


# --------------------------------------------------------------------------------------------
# a batch of scenarios
# --------------------------------------------------------------------------------------------
def run_scenarios(
    scenarios: Scenario | Sequence[Scenario],
    controllers: str | Sequence[str] = "smc",
    *,
    plant: Plant | str = Plant.MUJOCO,
    duration: float | None = None,
    sensor: Sensor | str = Sensor.POSE,
    mj_model: Any = None,
    progress: ProgressFn | None = None,
    threads: int | None = None,
    implementation: Any = None,
) -> BatchResult:
    """Simulate B scenario runs as one batch (:func:`rps3_mj.sim.batch.simulate_batch`).

    ``scenarios`` and ``controllers`` (``"smc"`` / ``"fl"`` names) are each one value or a
    sequence of B, broadcast against each other: ``run_scenarios(sc, ["smc", "fl"])`` runs
    both controllers on one scenario. The scenarios must share ``duration`` (or give
    ``duration``, s), ``dt`` and ``control_dt``. Diverged and infeasible runs are marked in the
    :class:`~rps3_mj.sim.batch.BatchResult`, not raised. ``threads``: MuJoCo worker threads
    (default min(B, CPU count)); ``implementation`` as for :func:`simulate` (all runs).

    Raises:
        ValueError: sequences of different lengths, an empty batch, or scenarios on
            different time grids.
    """
    scs = list(scenarios) if isinstance(scenarios, (list, tuple)) else None
    kinds = list(controllers) if isinstance(controllers, (list, tuple)) else None
    B = len(scs) if scs is not None else len(kinds) if kinds is not None else 1
    if scs is not None and kinds is not None and len(scs) != len(kinds):
        raise ValueError(f"{len(scs)} scenarios for {len(kinds)} controllers")
    if B < 1:
        raise ValueError("run_scenarios needs at least one scenario")
    scs = scs or [scenarios] * B
    kinds = kinds or [controllers] * B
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
        metadata=[_scenario_metadata(s) for s in scs],
        implementation=implementation,
    )


def _scenario_metadata(scenario: Scenario) -> dict[str, Any]:
    """What a scenario run records of its scenario."""
    return {"scenario": scenario.name, "scenario_config": scenario.to_dict()}
