"""Measurement noise and leg-encoder sensing in front of a controller.

:class:`NoisySensing` wraps an FL or SMC controller: the loop hands it the TRUE task state
(the analytic plant always does; the MuJoCo plant with its pose sensor), and it gives the
controller what the chosen sensor would read:

* ``pose``: ``x + n_x``, ``x' + n_xd`` with white Gaussian noise of std ``pose_std``,
  ``pose_rate_std`` per axis (rad, rad, m and per second);
* ``encoders``: the leg lengths and rates of the TRUE pose with the PLANT's geometry
  (``l = l(x)``, ``S = J_x x'``), plus white noise of std ``encoder_std`` (m),
  ``encoder_rate_std`` (m/s) per leg, then forward kinematics with the CONTROLLER's geometry
  (guarded Newton from the previous estimate, :func:`rps3_mj.model.kinematics.task_from_legs`),
  as a real
  robot would. On MuJoCo this reads the legs from the platform pose instead of the slide
  joints; the two agree to the loop-closure gap (~1e-7 m, docs/model_vs_mujoco/report.md).

The noise of sample k (the control instant t_k = k control_dt) is row k of a table drawn once
from the run's generator, so it does not depend on how often the controller is called.

``rps3 sweep`` no longer goes through this wrapper (it ran one run at a time): it hands the
same noise table, :func:`rps3_mj.studies.robustness.runs.sensor_noise`, to the batch
(``simulate_batch(sensor_noise=...)``, with ``sensor="encoders"`` for the leg encoders). The
wrapper stays for single runs and as the reference the batched noise is tested against
(``tests/test_sweep_batching.py``: the same metrics; bit for bit with the pose sensor).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.control.controllers import Controller, ControlOutput, TaskState
from rps3_mj.control.references import ReferenceSample
from rps3_mj.model.kinematics import task_from_legs
from rps3_mj.model.params import Params
from rps3_mj.model.task_dynamics import TaskModel

__all__ = ["NoisySensing"]


class NoisySensing:
    """A controller that reads a noisy pose sensor or noisy leg encoders (module docstring).

    Args:
        controller: the FL or SMC controller.
        sensor: ``"pose"`` or ``"encoders"``.
        plant_params: the simulated manipulator (encoders: to compute the true leg state).
        std: (3,) or scalar noise std of the position reading (pose: rad, rad, m; encoders:
            m per leg).
        rate_std: (3,) or scalar noise std of the rate reading (per second).
        rng: generator of the noise; samples: number of control instants (duration /
            control_dt + 1); control_dt: control period (s).
        x0: (3,) initial guess of the encoders' forward kinematics (rad, rad, m).
    """

    def __init__(
        self,
        controller: Controller,
        sensor: str,
        plant_params: Params,
        *,
        std: ArrayLike,
        rate_std: ArrayLike,
        rng: np.random.Generator,
        samples: int,
        control_dt: float,
        x0: ArrayLike,
    ) -> None:
        if sensor not in ("pose", "encoders"):
            raise ValueError(f"sensor must be 'pose' or 'encoders', got {sensor!r}")
        self.inner = controller
        self.name = controller.name
        params = controller.params
        if not isinstance(params, Params):
            raise TypeError("encoder sensing needs a controller with one parameter set")
        self.params = params
        self.sensor = sensor
        self._std = np.broadcast_to(np.asarray(std, dtype=float), (3,)).copy()
        self._rate_std = np.broadcast_to(np.asarray(rate_std, dtype=float), (3,)).copy()
        self._noise: NDArray[np.float64] = rng.standard_normal((samples, 2, 3))
        self._dt = float(control_dt)
        self._plant = TaskModel(plant_params)
        self._x_est = np.array(x0, dtype=float).reshape(3)

    def measure(self, t: float, state: TaskState) -> TaskState:
        """What the sensor reads at time t (s) for the true ``state``."""
        k = min(int(round(t / self._dt)), len(self._noise) - 1)
        n = self._noise[k]
        x, xd = np.asarray(state.x, dtype=float), np.asarray(state.xd, dtype=float)
        if self.sensor == "pose":
            return TaskState(x + self._std * n[0], xd + self._rate_std * n[1])
        m = self._plant.terms(x, xd)
        l = m.l + self._std * n[0]
        S = m.S + self._rate_std * n[1]
        xm, xdm = task_from_legs(l, S, self.params, self._x_est)
        self._x_est = xm
        return TaskState(xm, xdm)

    def compute(self, t: float, state: TaskState, reference: ReferenceSample) -> ControlOutput:
        """The controller's output for the sensor's reading of the true ``state``."""
        return self.inner.compute(t, self.measure(t, state), reference)

    def __call__(self, t: float, state: TaskState, reference: ReferenceSample) -> NDArray:
        return self.compute(t, state, reference).F

    def to_dict(self) -> dict:
        return dict(
            self.inner.to_dict(),
            sensing=self.sensor,
            noise_std=self._std.tolist(),
            noise_rate_std=self._rate_std.tolist(),
        )
