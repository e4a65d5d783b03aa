"""A closed-loop run live in MuJoCo's interactive viewer (``mujoco.viewer.launch_passive``).

The controller of a scenario (``rps3_mj.studies.scenarios``) runs in the loop on the MuJoCo plant
(:class:`rps3_mj.sim.plants.MujocoPlant`), on the model the scenario's plant parameters call for,
loaded with :func:`rps3_mj.mj.loader.load` (stiffened loops, full-precision geometry): the massless
paper scene ``models/scene_massless.xml``, or the physical ``models/scene.xml`` when the plant has
legs. The mocap body ``ghost`` shows the reference pose. The loop is paced to real time (the
viewer shows simulation time = wall time) and runs until the window is closed or ``duration``
has elapsed. Forces the user applies with the mouse (double-click a body, Ctrl + drag) reach the
simulation through ``data.xfrc_applied``, so the controller's disturbance rejection can be tried.

The same per-sample steps as :func:`rps3_mj.sim.loop.simulate` (measure, reference, control law,
force limit, zero-order hold over ``control_dt``, scenario disturbance), without recording.
The library never prints; the ``rps3 view`` command (``rps3_mj.cli.view``) is the face.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from rps3_mj.errors import SimulationDiverged
from rps3_mj.model import kinematics as kin
from rps3_mj.model.params import Params
from rps3_mj.sim.scenario import Scenario

if TYPE_CHECKING:  # pragma: no cover
    from rps3_mj.control.controllers import Controller
    from rps3_mj.mj.state import Ghost
    from rps3_mj.sim.plants import MujocoPlant

__all__ = ["SYNC_HZ", "ViewStats", "display_problem", "scene_model", "view"]

#: Viewer refresh rate (Hz): ``Handle.sync`` is called at most this often.
SYNC_HZ: float = 60.0


@dataclass(frozen=True)
class ViewStats:
    """What a :func:`view` session did.

    Attributes:
        sim_time: simulated time when the session ended (s).
        wall_time: wall-clock duration of the loop (s).
        control_steps: number of control samples computed.
        syncs: number of viewer refreshes.
        max_loop_gap: largest loop-closure gap seen at the control samples (m).
        max_abs_error: largest ``|x - x_ref|`` per axis (phi, theta in rad; Zc in m) over the second
            half of the session.
        closed_by_user: True if the window was closed before ``duration``.
    """

    sim_time: float
    wall_time: float
    control_steps: int
    syncs: int
    max_loop_gap: float
    max_abs_error: tuple[float, float, float]
    closed_by_user: bool


def display_problem() -> str | None:
    """Why no interactive viewer window can be opened here, or ``None`` when one can.

    On Linux a display is needed (``DISPLAY`` for X11, e.g. under ``xvfb-run``, or
    ``WAYLAND_DISPLAY``), GLFW must initialise on it and open an (invisible) OpenGL window; on
    macOS ``launch_passive`` needs the
    ``mjpython`` launcher.
    """
    if sys.platform == "darwin":
        if "mjpython" not in os.path.basename(sys.executable) and not os.environ.get(
            "MJPYTHON_BIN"
        ):
            return "on macOS the MuJoCo viewer needs the mjpython launcher (mjpython -m rps3_mj.cli view)"
        return None
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no display (DISPLAY is not set); run it in a desktop session or under xvfb-run"
    try:
        import glfw
    except ImportError:
        return "the MuJoCo viewer needs the glfw package (pip install glfw)"
    with warnings.catch_warnings():  # glfw reports failures as GLFWError warnings too
        warnings.simplefilter("ignore")
        if not glfw.init():
            return f"GLFW cannot open the display {os.environ.get('DISPLAY', '')!r}"
        # an OpenGL window must be possible too: launch_passive waits forever for a window
        # its thread failed to create
        glfw.window_hint(glfw.VISIBLE, glfw.FALSE)
        window = glfw.create_window(64, 64, "rps3 probe", None, None)
        if not window:
            return (
                f"no OpenGL window on the display {os.environ.get('DISPLAY', '')!r} "
                "(GLFW could not create an OpenGL context)"
            )
        glfw.destroy_window(window)
        glfw.default_window_hints()
    return None


def scene_model(params: Params) -> Any:
    """The shipped scene (with the ghost) for a plant with ``params``, via ``mjmodel.load``.

    Raises:
        ValueError: ``params`` differ from what the shipped scene embodies (the viewer shows the
            shipped models only; ``rps3 simulate`` runs any parameters).
    """
    from rps3_mj.mj.loader import MODEL_DIR, load, params_from_model

    name = "scene.xml" if params.legs is not None else "scene_massless.xml"
    model = load(MODEL_DIR / name)
    shipped = params_from_model(model)
    # the stroke is checked by the plant; everything else must match
    if shipped.replace(l_min=params.l_min, l_max=params.l_max) != params:
        raise ValueError(
            f"the scenario's plant parameters {params} differ from those of "
            f"models/{name} ({shipped}); the viewer shows the shipped models"
        )
    return model


def view(
    scenario: Scenario,
    controller: str = "smc",
    *,
    duration: float | None = None,
    realtime: bool = True,
    model: Any = None,
    launch: Callable[..., Any] | None = None,
) -> ViewStats:
    """Run ``scenario`` under ``controller`` live in MuJoCo's viewer.

    Args:
        scenario: the scenario (reference, initial state, gains, plant parameters, disturbance).
        controller: ``"smc"`` or ``"fl"``.
        duration: stop after this much simulated time (s); ``None`` runs until the window closes.
        realtime: pace the loop to wall-clock time (False: as fast as possible, for tests).
        model: the scene to simulate (default :func:`scene_model` of the plant's parameters); it
            must have the mocap body :data:`~rps3_mj.mj.state.GHOST_BODY`. The plant simulates it
            at ``scenario.dt`` (a copy if its ``opt.timestep`` differs); the window shows that.
        launch: ``launch(model, data)`` returning a viewer handle (``is_running``, ``sync``,
            ``close``); default ``mujoco.viewer.launch_passive``.

    Returns:
        :class:`ViewStats`.

    Raises:
        ValueError: bad arguments, a model without the ghost, or plant parameters that the
            shipped scenes do not embody.
        WorkspaceError, SingularityError: the reference or the initial state is infeasible.
        SimulationDiverged: the run diverged (e.g. a leg reached its stroke, or a MuJoCo
            warning); ``result`` is None, ``time`` says when.
    """
    from rps3_mj.control.references import check_feasible
    from rps3_mj.mj.state import Ghost
    from rps3_mj.sim.plants import MujocoPlant, Sensor

    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be > 0 s or None, got {duration!r}")
    sc = scenario
    ctrl = sc.controller(controller)
    params = sc.plant_params
    horizon = sc.duration if duration is None else duration
    check_feasible(sc.reference, params, horizon, extra_states=[sc.x0])
    m = scene_model(params) if model is None else model
    ghost = Ghost.of(m)
    estimator = ctrl.params
    assert isinstance(estimator, Params)  # one scenario's controller: one parameter set
    plant = MujocoPlant(
        params, sc.x0, sc.xd0, dt=sc.dt, sensor=Sensor.POSE, estimator=estimator, model=m
    )
    # the plant's model and data (a copy if the timestep differed) are what the window shows
    ghost.show(plant.data, kin.full_pose(sc.reference(0.0).x, params))
    if launch is None:
        import mujoco.viewer

        launch = mujoco.viewer.launch_passive
    before = set(threading.enumerate())
    handle = launch(plant.model, plant.data)
    ui_threads = [th for th in threading.enumerate() if th not in before]
    wall0 = time.perf_counter()
    run = _Run()
    try:
        _control_loop(run, handle, plant, ctrl, sc, ghost, duration=duration, realtime=realtime)
    finally:
        closed = not handle.is_running()
        handle.close()
        for th in ui_threads:  # let the window close before the interpreter may exit
            th.join(timeout=5.0)
    return ViewStats(
        sim_time=run.t,
        wall_time=time.perf_counter() - wall0,
        control_steps=run.k,
        syncs=run.syncs,
        max_loop_gap=run.gap,
        max_abs_error=(float(run.err_max[0]), float(run.err_max[1]), float(run.err_max[2])),
        closed_by_user=closed and (duration is None or run.t < duration - 1e-12),
    )


@dataclass
class _Run:
    """What the control loop of :func:`view` has done so far: control steps ``k``, simulated
    time ``t`` (s), window syncs, the largest loop gap (m) and the largest |x - x_r| over the
    second half (rad, rad, m)."""

    k: int = 0
    t: float = 0.0
    syncs: int = 0
    gap: float = 0.0
    err_max: np.ndarray = field(default_factory=lambda: np.zeros(3))


def _control_loop(
    run: _Run,
    handle: Any,
    plant: MujocoPlant,
    ctrl: Controller,
    sc: Scenario,
    ghost: Ghost,
    *,
    duration: float | None,
    realtime: bool,
) -> None:
    """Sense, control, limit and step the plant every control period until the window closes
    or ``duration`` (s) is simulated, syncing the window at most :data:`SYNC_HZ` times a second
    (and at the end); ``run`` is updated in place.

    Raises:
        SimulationDiverged: the run diverged (``time`` says when).
    """
    from rps3_mj.control.controllers import TaskState
    from rps3_mj.sim.plants import PlantDiverged

    n_sub = int(round(sc.control_dt / sc.dt))
    wall0 = time.perf_counter()
    next_sync = 0.0
    try:
        while handle.is_running() and (duration is None or run.t < duration - 1e-12):
            x, xd = plant.measure()
            ref = sc.reference(run.t)
            F = ctrl.compute(run.t, TaskState(x, xd), ref).F
            if sc.force_limit is not None:
                F = np.clip(F, -sc.force_limit, sc.force_limit)
            if not np.all(np.isfinite(F)):
                raise PlantDiverged(f"controller returned non-finite forces {F.tolist()}")
            if duration is not None and run.t >= 0.5 * duration:
                run.err_max = np.maximum(run.err_max, np.abs(x - ref.x))
            run.gap = max(run.gap, plant.loop_violation())
            # the passive viewer reads data only inside sync(): no lock needed to step
            plant.step(F, sc.disturbance, run.t, n_sub, sc.dt)
            run.k += 1
            run.t = run.k * sc.control_dt
            wall = time.perf_counter() - wall0
            if wall >= next_sync or (duration is not None and run.t >= duration - 1e-12):
                ghost.show(plant.data, kin.full_pose(sc.reference(run.t).x, sc.plant_params))
                handle.sync()
                run.syncs += 1
                next_sync = wall + 1.0 / SYNC_HZ
            if realtime and run.t > wall:
                time.sleep(run.t - wall)
    except (PlantDiverged, np.linalg.LinAlgError, ZeroDivisionError, ValueError) as exc:
        t = run.t
        raise SimulationDiverged(f"viewer run diverged at t = {t:.3f} s: {exc}", time=t) from exc
