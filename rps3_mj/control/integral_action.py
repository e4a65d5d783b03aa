"""Integral action: feedback linearization with an integral term (``fli``) and sliding mode on
an integral sliding surface (``smc_i``), both on the task error ``e = x - x_r``,
x = (phi, theta, Zc) (rad, rad, m), through the computed-torque map of eq. (42)
(:func:`rps3_mj.control.law.inverse_dynamics`).

Why: FL and the boundary-layer SMC of the paper leave a steady offset under a constant
matched perturbation f (a constant leg-force disturbance, a model error such as the leg mass):
FL ``e = f / Kp`` (26 mm on Zc under the 100 N step), SMC ``|e| <= f Phi / (gamma eps)``
inside its layer. A constant f is rejected by an integrator of the error (the internal model
principle); both laws here add one.

Anti-windup (both laws): **conditional integration** (clamping, Astrom & Hagglund, *Advanced
PID Control*, ISA 2006, sec. 3.5): the integrator holds its value in a control period in which
any leg force the law asks for exceeds the actuator limit ``model.force_limit`` (the loop
clips the force to it), so it does not wind up while the actuators are saturated. With no limit
(inf) it always integrates. The integral is advanced after the force is computed (forward
Euler, ``I_{k+1} = I_k + e_k dt``), so the force at period k uses ``I_k``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from rps3_mj.control.law import (
    GainLike,
    LawController,
    axis_gain,
    integrate_unless_saturated,
    inverse_dynamics,
)

__all__ = [
    "FLI_GAINS",
    "JITABLE",
    "SMC_I_GAINS",
    "FLIGains",
    "FeedbackLinearizationIntegral",
    "IntegralSlidingMode",
    "SMCIGains",
    "fli_law",
    "smc_i_law",
]


# --------------------------------------------------------------------------------------------
# the laws (numba jitables; plain Python on the numpy path)
# --------------------------------------------------------------------------------------------
def fli_law(meas, ref, gains, model, mem, out):
    """Feedback linearization with integral action (task-space PID on the linearized plant):
    ``e''* = -Kd e' - Kp e - Ki int(e) dt`` per axis, then ``F = M~ S'* + V~`` (eq. 42).

    With an exact model each axis obeys ``e''' + Kd e'' + Kp e' + Ki e = f'``: a constant
    matched perturbation f leaves no steady error. With ``Ki = 0`` the law is :func:`~rps3_mj.control.law.fl_law`
    exactly (the same operations in the same order).

    Gains: ``[Kp (3) (1/s^2), Kd (3) (1/s), Ki (3) (1/s^3)]``. Memory (3): ``int(e) dt``
    (rad s, rad s, m s), conditional anti-windup (module docstring). ``out[1]`` (s) is NaN.
    Needs from the model: :func:`~rps3_mj.control.law.inverse_dynamics` (M~, V~, J_x), ``dt``, ``force_limit``.
    """
    edd = np.empty(3)
    e = np.empty(3)
    for c in range(3):
        e[c] = meas[0, c] - ref[0, c]
        ed = meas[1, c] - ref[1, c]
        edd[c] = (-gains[3 + c] * ed - gains[c] * e[c]) - gains[6 + c] * mem[c]
        out[1, c] = math.nan
    xdd = out[2]
    for c in range(3):
        xdd[c] = ref[2, c] + edd[c]
    inverse_dynamics(model, meas[0], meas[1], xdd, out[0], out[3])
    integrate_unless_saturated(model, out[0], mem, e)


def smc_i_law(meas, ref, gains, model, mem, out):
    """Sliding mode on an integral sliding surface (Slotine & Li, *Applied Nonlinear
    Control*, 1991, sec. 7.1, eq. 7.4 with n = 2, "integral control"):
    ``s = e' + 2 lambda e + lambda^2 int(e) dt`` per axis and the paper's reaching law
    ``s' = -eta s - eps sat(s / Phi)``, i.e.
    ``e''* = -2 lambda e' - lambda^2 e - eta s - eps sat(s / Phi)``.

    On s = 0 each axis obeys ``e'' + 2 lambda e' + lambda^2 e = 0`` (double pole at -lambda,
    the paper's FL bandwidth for lambda = 15 1/s); inside the boundary layer a constant
    perturbation f only shifts s to ``f / (eta + eps / Phi)`` and ``s' = 0`` then still gives
    ``e -> 0``: the boundary layer's steady offset ``f Phi / (gamma eps)`` of the paper's SMC
    is removed.

    Gains: ``[lambda (3) (1/s), eta (3) (1/s), eps (3) (rad/s^2, rad/s^2, m/s^2),
    Phi (3) (rad/s, rad/s, m/s)]``. Memory (3): ``int(e) dt``, conditional anti-windup.
    Needs from the model: :func:`~rps3_mj.control.law.inverse_dynamics`, ``dt``, ``force_limit``.
    """
    edd = np.empty(3)
    e = np.empty(3)
    for c in range(3):
        e[c] = meas[0, c] - ref[0, c]
        ed = meas[1, c] - ref[1, c]
        lam = gains[c]
        s = ed + 2.0 * lam * e[c] + lam * lam * mem[c]
        sat = min(max(s / gains[9 + c], -1.0), 1.0)
        edd[c] = -2.0 * lam * ed - lam * lam * e[c] - gains[3 + c] * s - gains[6 + c] * sat
        out[1, c] = s
    xdd = out[2]
    for c in range(3):
        xdd[c] = ref[2, c] + edd[c]
    inverse_dynamics(model, meas[0], meas[1], xdd, out[0], out[3])
    integrate_unless_saturated(model, out[0], mem, e)


#: This module's jitables (callees first), registered by
#: :func:`rps3_mj.control.law.register_jitables`.
JITABLE = [fli_law, smc_i_law]


# --------------------------------------------------------------------------------------------
# gains and controllers
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FLIGains:
    """Gains of :func:`fli_law` per axis (phi, theta, Zc); scalars are broadcast.

    Attributes:
        kp: (3,) stiffness (1/s^2); kd: (3,) damping (1/s); ki: (3,) integral gain (1/s^3),
            0 allowed (then the law is FL). Stability of ``s^3 + Kd s^2 + Kp s + Ki``
            (Routh): ``Kd Kp > Ki``, checked.
    """

    kp: tuple[float, float, float]
    kd: tuple[float, float, float]
    ki: tuple[float, float, float]

    if TYPE_CHECKING:  # what the generated __init__ accepts (normalized by __post_init__)

        def __init__(self, kp: GainLike, kd: GainLike, ki: GainLike) -> None: ...

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            object.__setattr__(self, name, axis_gain(getattr(self, name), f"FLIGains.{name}"))
        object.__setattr__(self, "ki", axis_gain(self.ki, "FLIGains.ki", positive=False))
        for c in range(3):
            if not self.kd[c] * self.kp[c] > self.ki[c]:
                raise ValueError(
                    f"FLIGains: Kd Kp > Ki required for a stable error dynamics (Routh) on axis "
                    f"{c}, got Kd Kp = {self.kd[c] * self.kp[c]:g} <= Ki = {self.ki[c]:g}"
                )

    @classmethod
    def triple_pole(cls, omega: float) -> FLIGains:
        """``(s + omega)^3``: ``Kp = 3 omega^2, Kd = 3 omega, Ki = omega^3`` (omega in 1/s)."""
        w = float(omega)
        return cls(kp=3.0 * w * w, kd=3.0 * w, ki=w**3)

    def row(self) -> tuple[float, ...]:
        """``[Kp (3), Kd (3), Ki (3)]``."""
        return (*self.kp, *self.kd, *self.ki)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready gains."""
        return {"kp": list(self.kp), "kd": list(self.kd), "ki": list(self.ki)}


@dataclass(frozen=True)
class SMCIGains:
    """Gains of :func:`smc_i_law` per axis (phi, theta, Zc); scalars are broadcast.

    Attributes:
        lam: (3,) surface bandwidth lambda (1/s): double pole at -lambda on s = 0.
        eta: (3,) linear reaching gain (1/s).
        eps: (3,) switching gain (rad/s^2, rad/s^2, m/s^2); above the matched perturbation
            bound for reaching the layer (as the paper's SMC).
        boundary: (3,) boundary-layer width Phi (rad/s, rad/s, m/s).
    """

    lam: tuple[float, float, float]
    eta: tuple[float, float, float]
    eps: tuple[float, float, float]
    boundary: tuple[float, float, float] = (0.02, 0.02, 0.02)

    if TYPE_CHECKING:  # what the generated __init__ accepts (normalized by __post_init__)

        def __init__(
            self,
            lam: GainLike,
            eta: GainLike,
            eps: GainLike,
            boundary: GainLike = (0.02, 0.02, 0.02),
        ) -> None: ...

    def __post_init__(self) -> None:
        for name in ("lam", "eta", "eps", "boundary"):
            object.__setattr__(self, name, axis_gain(getattr(self, name), f"SMCIGains.{name}"))

    def row(self) -> tuple[float, ...]:
        """``[lambda (3), eta (3), eps (3), Phi (3)]``."""
        return (*self.lam, *self.eta, *self.eps, *self.boundary)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready gains."""
        return {
            "lam": list(self.lam),
            "eta": list(self.eta),
            "eps": list(self.eps),
            "boundary": list(self.boundary),
        }


#: Default FLI gains: a triple pole at -15 1/s (Kp = 675 1/s^2, Kd = 45 1/s,
#: Ki = 3375 1/s^3), the paper run's FL bandwidth (its double pole at -15 1/s, Kp = 225,
#: Kd = 30: rps3_mj.studies.scenarios.FL_GAINS) with the integrator's pole placed there too.
FLI_GAINS = FLIGains.triple_pole(15.0)
#: Default SMC_I gains: lambda = 15 1/s (on s = 0 the FL run's double pole at -15 1/s) and
#: the paper run's SMC reaching law (eta = 2 1/s, eps = (8, 8, 10), Phi = 0.02:
#: rps3_mj.studies.scenarios.SMC_GAINS), so that the integral surface is the only change.
SMC_I_GAINS = SMCIGains(lam=15.0, eta=2.0, eps=(8.0, 8.0, 10.0), boundary=(0.02, 0.02, 0.02))


class FeedbackLinearizationIntegral(LawController):
    """``fli``: feedback linearization with integral action and conditional anti-windup
    (:func:`fli_law`). Args as :class:`rps3_mj.control.law.LawController`
    (``params``, ``gains`` a :class:`FLIGains`, ``control_dt``, ``force_limit``)."""

    name = "fli"
    function = staticmethod(fli_law)
    memory = 3
    gains_type = FLIGains
    gains: FLIGains


class IntegralSlidingMode(LawController):
    """``smc_i``: sliding mode on an integral sliding surface (:func:`smc_i_law`). Args as
    :class:`rps3_mj.control.law.LawController` (``gains`` a :class:`SMCIGains`)."""

    name = "smc_i"
    function = staticmethod(smc_i_law)
    memory = 3
    gains_type = SMCIGains
    gains: SMCIGains
