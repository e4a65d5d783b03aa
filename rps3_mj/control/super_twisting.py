"""``sta``: the super-twisting algorithm (second-order sliding mode) on the paper's sliding
variable ``s = e' + gamma e`` (eq. 41), e = x - x_r, x = (phi, theta, Zc) (rad, rad, m).

Per axis, with the computed-torque map of eq. (42) (so that ``s' = e''* + gamma e' + f``,
f the matched perturbation)::

    e''* = -gamma e' - k1 |s|^(1/2) sgn(s) + v,     v' = -k2 sgn(s)

hence ``s' = -k1 |s|^(1/2) sgn(s) + v + f``. The force is continuous in s (the
discontinuity is integrated into v), yet s and s' reach 0 in finite time for a perturbation
whose rate is bounded, ``|f'| <= L``: Levant (Int. J. Control 58(6), 1993) for the algorithm;
the sufficient condition ``k2 > L, k1^2 >= 4 L (k2 + L) / (k2 - L)`` as stated in Levant
(Automatica 34(3), 1998); Moreno & Osorio (IEEE TAC 57(4), 2012) prove finite-time convergence
and robustness with a strict quadratic Lyapunov function and bound the convergence time.
:meth:`STAGains.levant_condition` checks the condition for a given L. A step in f (the 100 N
step disturbance) has no bounded rate: it restarts the convergence from a new initial
condition. On s = 0 the error decays as ``e' = -gamma e``.

v is integrated with the control period (forward Euler, ``v_{k+1} = v_k - k2 sgn(s_k) dt``);
sampled at dt, s converges to a band of order ``dt^2`` (Levant 1993) rather than to 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from rps3_mj.control.law import GainLike, LawController, axis_gain, inverse_dynamics

__all__ = ["JITABLE", "STA_GAINS", "STA_RATE_BOUND", "STAGains", "SuperTwisting", "sta_law"]


def sta_law(meas, ref, gains, model, mem, out):
    """Super-twisting SMC (module docstring), per axis:
    ``s = e' + gamma e``, ``e''* = -gamma e' - k1 |s|^(1/2) sgn(s) + v``,
    ``v' = -k2 sgn(s)``; then ``F = M~ S'* + V~`` (eq. 42).

    Gains: ``[gamma (3) (1/s), k1 (3) ((rad or m)^(1/2) / s^(3/2)), k2 (3) (rad/s^3 or
    m/s^3)]``. Memory (3): v (rad/s^2, rad/s^2, m/s^2). ``out[1]`` is s.
    Needs from the model: :func:`~rps3_mj.control.law.inverse_dynamics`, ``dt``.
    """
    edd = np.empty(3)
    sg = np.empty(3)
    for c in range(3):
        e = meas[0, c] - ref[0, c]
        ed = meas[1, c] - ref[1, c]
        g = gains[c]
        s = ed + g * e
        sg[c] = np.sign(s)
        edd[c] = -g * ed - gains[3 + c] * math.sqrt(abs(s)) * sg[c] + mem[c]
        out[1, c] = s
    xdd = out[2]
    for c in range(3):
        xdd[c] = ref[2, c] + edd[c]
    inverse_dynamics(model, meas[0], meas[1], xdd, out[0], out[3])
    for c in range(3):
        mem[c] -= gains[6 + c] * sg[c] * model.dt


#: This module's jitables, registered by :func:`rps3_mj.control.law.register_jitables`.
JITABLE = [sta_law]


@dataclass(frozen=True)
class STAGains:
    """Gains of :func:`sta_law` per axis (phi, theta, Zc); scalars are broadcast.

    Attributes:
        gamma: (3,) sliding-surface slope (1/s), as the paper's SMC.
        k1: (3,) gain of ``|s|^(1/2) sgn(s)`` ((rad or m)^(1/2) / s^(3/2)).
        k2: (3,) gain of the integrated ``sgn(s)`` (rad/s^3 or m/s^3).
    """

    gamma: tuple[float, float, float]
    k1: tuple[float, float, float]
    k2: tuple[float, float, float]

    if TYPE_CHECKING:  # what the generated __init__ accepts (normalized by __post_init__)

        def __init__(self, gamma: GainLike, k1: GainLike, k2: GainLike) -> None: ...

    def __post_init__(self) -> None:
        for name in ("gamma", "k1", "k2"):
            object.__setattr__(self, name, axis_gain(getattr(self, name), f"STAGains.{name}"))

    @classmethod
    def for_perturbation_rate(cls, gamma: float, rate: float) -> STAGains:
        """Gains meeting :meth:`levant_condition` for ``|f'| <= rate`` (L, units of k2):
        ``k2 = 2 L``, ``k1 = sqrt(4 L (k2 + L) / (k2 - L)) = sqrt(12 L)``."""
        L = float(rate)
        return cls(gamma=gamma, k1=math.sqrt(12.0 * L), k2=2.0 * L)

    def levant_condition(self, rate: float) -> bool:
        """Whether ``k2 > L`` and ``k1^2 >= 4 L (k2 + L) / (k2 - L)`` on every axis (the
        sufficient condition of the module docstring) for ``|f'| <= rate`` = L."""
        L = float(rate)
        return all(
            k2 > L and k1 * k1 >= 4.0 * L * (k2 + L) / (k2 - L) * (1.0 - 1e-12)
            for k1, k2 in zip(self.k1, self.k2, strict=True)
        )

    def row(self) -> tuple[float, ...]:
        """``[gamma (3), k1 (3), k2 (3)]``."""
        return (*self.gamma, *self.k1, *self.k2)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready gains."""
        return {"gamma": list(self.gamma), "k1": list(self.k1), "k2": list(self.k2)}


#: The rate bound L (m/s^3 on Zc) of the default gains: the scenarios' 1 Hz, 100 N sine
#: disturbance causes a Zc acceleration of amplitude f_Z ~ 6 m/s^2 (its matched perturbation
#: bound, rps3_mj.studies.scenarios), i.e. a rate 2 pi 1 Hz x 6 m/s^2 ~ 38 m/s^3 < 40.
STA_RATE_BOUND = 40.0
#: Default STA gains: gamma = 15 1/s (the paper run's SMC slope and FL bandwidth, so the
#: comparison is about the reaching law) and the smallest gains of the form k2 = 2 L meeting
#: Levant's condition for L = 40: k1 = sqrt(480) ~ 21.9, k2 = 80 (on every axis; the angles'
#: perturbations from the equal-leg disturbance are smaller).
STA_GAINS = STAGains.for_perturbation_rate(15.0, STA_RATE_BOUND)


class SuperTwisting(LawController):
    """``sta``: super-twisting sliding mode on the paper's ``s`` (:func:`sta_law`). Args as
    :class:`rps3_mj.control.law.LawController` (``gains`` a :class:`STAGains`)."""

    name = "sta"
    function = staticmethod(sta_law)
    memory = 3
    gains_type = STAGains
    gains: STAGains
