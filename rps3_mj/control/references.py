"""Reference trajectories for x = (phi, theta, Zc) and their feasibility over a horizon.

A reference gives x_r(t) (rad, rad, m) and its first and second time derivatives in closed
form; the dependent pose coordinates (Xc, Yc, psi) follow from the loop-closure constraints
through :func:`rps3_mj.kinematics.full_pose_accelerations`. :func:`check_feasible` samples the
whole horizon before any simulation starts and raises if a leg leaves its stroke or the pose
comes close to a singularity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.inputs import per_axis

from rps3_mj.model import kinematics as kin
from rps3_mj.errors import SingularityError, WorkspaceError
from rps3_mj.model.params import Params

__all__ = ["ReferenceSample", "SinusoidalReference", "Feasibility", "check_feasible",
           "jacobian_condition"]


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at some time(s).

    Attributes:
        x: (..., 3) [phi_r, theta_r (rad), Zc_r (m)]; xd: (..., 3) rates; xdd: (..., 3)
            accelerations.
    """

    x: NDArray[np.float64]
    xd: NDArray[np.float64]
    xdd: NDArray[np.float64]


def _vec3(value: ArrayLike, name: str) -> tuple[float, float, float]:
    return per_axis(value, name)


@dataclass(frozen=True)
class SinusoidalReference:
    """``x_r,k(t) = mean_k + amplitude_k sin(2 pi frequency_k t + phase_k)``, k = phi, theta, Zc.

    Attributes:
        mean: (3,) offsets (rad, rad, m).
        amplitude: (3,) amplitudes (rad, rad, m), >= 0.
        frequency: (3,) frequencies (Hz), >= 0.
        phase: (3,) phases (rad).
    """

    mean: tuple[float, float, float] = (0.0, 0.0, 0.5)
    amplitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frequency: tuple[float, float, float] = (0.0, 0.0, 0.0)
    phase: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("mean", "amplitude", "frequency", "phase"):
            object.__setattr__(self, name, _vec3(getattr(self, name),
                                                 f"SinusoidalReference.{name}"))
        if min(self.amplitude) < 0.0 or min(self.frequency) < 0.0:
            raise ValueError("SinusoidalReference: amplitude and frequency must be >= 0, got "
                             f"{self.amplitude}, {self.frequency}")

    def __call__(self, t: ArrayLike) -> ReferenceSample:
        """Reference at time(s) t (s), scalar or (...,): arrays (..., 3)."""
        ta = np.asarray(t, dtype=float)[..., None]
        w = 2.0 * math.pi * np.asarray(self.frequency)
        a = np.asarray(self.amplitude)
        arg = w * ta + np.asarray(self.phase)
        sn, cs = np.sin(arg), np.cos(arg)
        return ReferenceSample(x=np.asarray(self.mean) + a * sn, xd=a * w * cs,
                               xdd=-a * w**2 * sn)

    def pose(self, t: ArrayLike, params: Params) -> tuple[NDArray, NDArray, NDArray]:
        """Full reference pose, rates and accelerations (..., 6) at time(s) t (s)."""
        r = self(t)
        return kin.full_pose_accelerations(r.x, r.xd, r.xdd, params)

    def describe(self) -> dict:
        """JSON-ready description."""
        return {"type": "sinusoidal", "mean": list(self.mean),
                "amplitude": list(self.amplitude), "frequency_hz": list(self.frequency),
                "phase": list(self.phase)}

    #: The same JSON-ready dict under the package-wide name (``describe`` kept).
    to_dict = describe


@dataclass(frozen=True)
class Feasibility:
    """Summary of a successful feasibility check.

    Attributes:
        t: (N,) sample times checked (s).
        l_min, l_max: shortest and longest leg length over the samples (m).
        cond_max: largest condition number of the scaled task Jacobian (see
            :func:`jacobian_condition`).
    """

    t: NDArray[np.float64]
    l_min: float
    l_max: float
    cond_max: float


def jacobian_condition(q: ArrayLike, params: Params) -> NDArray[np.float64]:
    """Condition number (...) of ``J_x diag(1/r, 1/r, 1)``: the task Jacobian with the angle
    columns per unit of ball-joint displacement ``r dphi`` (all columns in m/m; about 1.4 at
    the level home pose of the paper's manipulator)."""
    J = kin.task_jacobian(q, params)
    return np.linalg.cond(J / np.array([params.r, params.r, 1.0]))


def check_feasible(reference: SinusoidalReference, params: Params, duration: float, *,
                   dt: float = 0.005, cond_max: float = 20.0,
                   extra_states: ArrayLike | None = None) -> Feasibility:
    """Check the reference over [0, duration] before any simulation.

    Every sample must be inside the workspace (``kinematics.check_workspace``: above the
    base, loop closure solvable, legs within ``params.l_min``/``l_max`` if set) and the
    scaled task Jacobian must have condition number <= ``cond_max`` (away from
    singularities).

    Args:
        reference: the reference.
        params: the parameters of the manipulator that will track it.
        duration: horizon (s), > 0.
        dt: sampling step of the check (s).
        cond_max: largest accepted condition number.
        extra_states: (M, 3) further x to check (e.g. the initial state).

    Returns:
        A :class:`Feasibility` summary.

    Raises:
        ValueError: bad duration or dt.
        WorkspaceError: a sample is outside the workspace (message names the time).
        SingularityError: a sample is too close to a singularity.
    """
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration must be finite and > 0 s, got {duration!r}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and > 0 s, got {dt!r}")
    t = np.linspace(0.0, duration, int(math.ceil(duration / dt)) + 1)
    x = reference(t).x
    labels = [f"t = {ti:.3f} s" for ti in t]
    if extra_states is not None:
        ex = np.atleast_2d(np.asarray(extra_states, dtype=float))
        x = np.concatenate([x, ex], axis=0)
        labels += [f"extra state {k}" for k in range(len(ex))]
    try:
        q = kin.full_pose(x, params)
        kin.check_workspace(q, params)
    except WorkspaceError as exc:
        k = exc.index[0] if exc.index else 0
        raise WorkspaceError(f"reference infeasible at {labels[k]} (x = {x[k].tolist()}): "
                             f"{exc}", quantity=exc.quantity, value=exc.value,
                             index=exc.index) from exc
    except SingularityError as exc:
        k = exc.index[0] if exc.index else 0
        raise SingularityError(f"reference singular at {labels[k]}: {exc}", cond=exc.cond,
                               index=exc.index) from exc
    c = jacobian_condition(q, params)
    if np.any(~(c <= cond_max)):
        k = int(np.argmax(~(c <= cond_max)))
        raise SingularityError(
            f"reference too close to a singularity at {labels[k]} (x = {x[k].tolist()}): "
            f"condition number of the scaled task Jacobian {c[k]:.3g} > {cond_max:g}",
            cond=float(c[k]), index=(k,))
    l = kin.leg_lengths(q, params)
    return Feasibility(t=t, l_min=float(l.min()), l_max=float(l.max()),
                       cond_max=float(c.max()))
