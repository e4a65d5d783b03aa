"""A simulation experiment as data: :class:`Scenario` (reference, initial state, parameters,
disturbance, gains, step sizes) and the additive leg-force :class:`Disturbance`.

The paper's concrete scenarios are chosen in :mod:`rps3_mj.studies.scenarios`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rps3_mj.control.controllers import (
    FeedbackLinearization,
    FLGains,
    SlidingModeController,
    SMCGains,
    matched_perturbation_bound,
)
from rps3_mj.control.integral_action import (
    FLI_GAINS,
    SMC_I_GAINS,
    FeedbackLinearizationIntegral,
    IntegralSlidingMode,
)
from rps3_mj.control.law import LawController
from rps3_mj.control.pid import PID_GAINS, LegPID
from rps3_mj.control.references import SinusoidalReference
from rps3_mj.control.super_twisting import STA_GAINS, SuperTwisting
from rps3_mj.model.params import Params

__all__ = [
    "CONTROLLER_NAMES",
    "SLIDING_CONTROLLERS",
    "Disturbance",
    "DisturbanceKind",
    "Scenario",
    "disturbance_values",
]

#: The controllers a scenario can build, by name: the paper's two (``smc``, ``fl``), then
#: FL with integral action (``fli``), leg-space PID with gravity compensation (``pid``),
#: super-twisting SMC (``sta``) and SMC on an integral sliding surface (``smc_i``).
CONTROLLER_NAMES = ("smc", "fl", "fli", "pid", "sta", "smc_i")
#: The controllers whose law records a sliding variable s (the others record NaN).
SLIDING_CONTROLLERS = ("smc", "sta", "smc_i")

#: The controllers a scenario carries no gains for, with each module's justified defaults.
_LAWS: dict[str, tuple[type[LawController], Any]] = {
    "fli": (FeedbackLinearizationIntegral, FLI_GAINS),
    "pid": (LegPID, PID_GAINS),
    "sta": (SuperTwisting, STA_GAINS),
    "smc_i": (IntegralSlidingMode, SMC_I_GAINS),
}


class DisturbanceKind(StrEnum):
    """The shape of a :class:`Disturbance` in time. A ``str``: compares equal to (and
    serialises as) its value, so ``Disturbance("step")`` and ``kind == "step"`` keep working."""

    NONE = "none"
    STEP = "step"
    SINE = "sine"


@dataclass(frozen=True)
class Disturbance:
    """Additive leg-force disturbance d(t) (N), ``F_applied = F + d`` (eq. 37 with F_p = -d).

    Attributes:
        kind: a :class:`DisturbanceKind` (the strings ``"none"``, ``"step"``, ``"sine"`` are
            accepted and converted).
        amplitude: peak force per unit channel weight (N).
        frequency: sine frequency (Hz).
        onset: time the disturbance starts (s); d = 0 before.
        channel: (3,) weights of the three legs.
    """

    kind: DisturbanceKind = DisturbanceKind.NONE
    amplitude: float = 0.0
    frequency: float = 0.0
    onset: float = 0.0
    channel: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "kind", DisturbanceKind(self.kind))
        except ValueError:
            raise ValueError(
                f"Disturbance.kind must be 'none', 'step' or 'sine', got {self.kind!r}"
            ) from None
        for name in ("amplitude", "frequency", "onset"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0.0:
                raise ValueError(f"Disturbance.{name} must be finite and >= 0, got {v!r}")
        object.__setattr__(self, "channel", tuple(float(c) for c in self.channel))
        if len(self.channel) != 3:
            raise ValueError(f"Disturbance.channel needs 3 weights, got {self.channel!r}")

    @property
    def peak(self) -> NDArray[np.float64]:
        """(3,) the largest ``|d|`` per leg (N)."""
        if self.kind == "none":
            return np.zeros(3)
        return self.amplitude * np.abs(np.asarray(self.channel))

    def __call__(self, t: float) -> NDArray[np.float64]:
        """d(t) (3,) (N)."""
        return disturbance_values((self,), t)[0]

    def to_dict(self) -> dict:
        """JSON-ready dict of every value (N, Hz, s)."""
        return {
            "kind": self.kind.value,
            "amplitude_N": self.amplitude,
            "frequency_hz": self.frequency,
            "onset_s": self.onset,
            "channel": list(self.channel),
        }


_KINDS = {"none": 0, "step": 1, "sine": 2}


def disturbance_values(
    disturbances: Sequence[Disturbance], t: float | NDArray[np.floating[Any]]
) -> NDArray[np.float64]:
    """d(t) of B disturbances at once: ``(B, *shape(t), 3)`` (N); the one formula of
    ``Disturbance.__call__``. ``t`` (s) is a scalar or an array of times."""
    ds = tuple(disturbances)
    ta = np.asarray(t, dtype=float)
    kind = np.array([_KINDS[d.kind] for d in ds])
    amp = np.array([d.amplitude for d in ds])
    freq = np.array([d.frequency for d in ds])
    onset = np.array([d.onset for d in ds])
    channel = np.array([d.channel for d in ds], dtype=float)
    shape = (len(ds),) + (1,) * ta.ndim
    kind, amp, freq, onset = (a.reshape(shape) for a in (kind, amp, freq, onset))
    w = np.where(kind == 2, np.sin(2.0 * math.pi * freq * (ta - onset)), 1.0)
    w = np.where((kind == 0) | (ta < onset), 0.0, w)
    return (amp * w)[..., None] * channel.reshape((len(ds),) + (1,) * ta.ndim + (3,))


@dataclass(frozen=True)
class Scenario:
    """One simulation experiment: reference, initial state, plant, disturbance, gains.

    Attributes:
        name, description: identification.
        reference: the reference trajectory.
        initial_offset: (3,) ``x(0) - x_r(0)`` (rad, rad, m); the platform starts at rest.
        disturbance: leg-force disturbance.
        plant_params: parameters of the simulated manipulator.
        controller_params: parameters the controllers believe.
        fl_gains, smc_gains: controller gains.
        duration: simulated time (s).
        dt: integration step (s).
        control_dt: control period (s), a multiple of dt.
        force_limit: actuator force saturation ``|F_i|`` <= force_limit (N), or None.
        reach_band: (3,) error band that defines the reaching time (rad, rad, m).
    """

    name: str
    description: str
    reference: SinusoidalReference
    initial_offset: tuple[float, float, float]
    disturbance: Disturbance
    plant_params: Params
    controller_params: Params
    fl_gains: FLGains
    smc_gains: SMCGains
    duration: float
    dt: float
    control_dt: float
    force_limit: float | None
    reach_band: tuple[float, float, float]
    tags: tuple[str, ...] = field(default=())

    @property
    def x0(self) -> NDArray[np.float64]:
        """(3,) initial independent coordinates (rad, rad, m)."""
        return self.reference(0.0).x + np.asarray(self.initial_offset)

    @property
    def xd0(self) -> NDArray[np.float64]:
        """(3,) initial rates: at rest."""
        return np.zeros(3)

    def perturbation_bound(self, *, samples: int = 201) -> NDArray[np.float64]:
        """(3,) f_m of the disturbance over the reference, with the controller's model."""
        if self.disturbance.kind == "none":
            return np.zeros(3)
        t = np.linspace(0.0, self.duration, samples)
        r = self.reference(t)
        return matched_perturbation_bound(self.controller_params, r.x, r.xd, self.disturbance.peak)

    def controller(
        self, kind: str, gains: Any = None
    ) -> FeedbackLinearization | SlidingModeController | LawController:
        """Build the controller named ``kind`` (one of :data:`CONTROLLER_NAMES`) for this
        scenario: its controller model, control period and actuator limit.

        ``gains`` (the controller's gains record, e.g. an
        :class:`~rps3_mj.control.integral_action.FLIGains` for ``"fli"``) replaces the default:
        the scenario's ``fl_gains``/``smc_gains`` for ``fl``/``smc``, each module's default
        (e.g. :data:`~rps3_mj.control.integral_action.FLI_GAINS`) for the others. The SMC is
        given the disturbance's matched-perturbation bound, so ``eps > f_m`` is checked (its
        ``margin`` attribute reports ``eps / f_m``).
        """
        if kind == "fl":
            return FeedbackLinearization(self.controller_params, gains or self.fl_gains)
        if kind == "smc":
            return SlidingModeController(
                self.controller_params,
                gains or self.smc_gains,
                perturbation_bound=self.perturbation_bound(),
            )
        if kind in _LAWS:
            cls, default = _LAWS[kind]
            return cls(
                self.controller_params,
                default if gains is None else gains,
                control_dt=self.control_dt,
                force_limit=self.force_limit,
            )
        raise ValueError(
            f"unknown controller {kind!r}; expected one of {', '.join(CONTROLLER_NAMES)}"
        )

    def to_dict(self) -> dict:
        """JSON-ready description of every value."""
        return {
            "name": self.name,
            "description": self.description,
            "reference": self.reference.to_dict(),
            "initial_offset": list(self.initial_offset),
            "disturbance": self.disturbance.to_dict(),
            "plant_params": self.plant_params.to_dict(),
            "controller_params": self.controller_params.to_dict(),
            "duration_s": self.duration,
            "dt_s": self.dt,
            "control_dt_s": self.control_dt,
            "force_limit_N": self.force_limit,
            "reach_band": list(self.reach_band),
        }
