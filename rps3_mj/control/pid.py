"""``pid``: decentralised leg-space PID with gravity compensation, the industrial baseline.

Each actuator runs its own PID on its own leg error, from the leg encoders alone; the only
model the law uses is the inverse kinematics and the gravity forces at the REFERENCE pose::

    l_r = l(x_r),  l_r' = J_x(x_r) x_r'                  (inverse kinematics of the reference)
    e_l = l_r - l,  e_l' = l_r' - S                        (l, S: the encoders, meas[2], meas[3])
    F   = G(x_r) + Kp e_l + Ki int(e_l) dt + Kd e_l'      (G = V~(q_r, 0): gravity forces)

Gravity is compensated at the reference x_r, not at the measured pose ("PD control with
desired gravity compensation", Kelly, Int. J. Robotics Research 16(5), 1997): on a parallel
manipulator the measured pose needs the forward kinematics of the encoders (iterative, with
several assembly modes) in the loop, while G(x_r) depends on the reference only (it could be
tabulated offline), so the law stays "encoders alone". The integral removes what G(x_r) misses
(model error, G(x) - G(x_r), constant disturbances). At rest on the reference (e_l = 0,
e_l' = 0, zero integral) F = G(x_r) exactly: the platform is held.

Anti-windup: conditional integration against ``model.force_limit``
(:func:`rps3_mj.control.law.integrate_unless_saturated`).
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
    gravity_forces,
    integrate_unless_saturated,
    leg_jacobian,
    leg_lengths,
)

__all__ = ["JITABLE", "PID_GAINS", "LegPID", "PIDGains", "pid_law"]


def pid_law(meas, ref, gains, model, mem, out):
    """Decentralised leg-space PID with gravity compensation at the reference (module
    docstring): ``F_i = G_i(x_r) + Kp_i e_l,i + Ki_i int(e_l,i) dt + Kd_i e_l,i'``.

    Gains: ``[Kp (3) (N/m), Ki (3) (N/(m s)), Kd (3) (N s/m)]`` per leg. Memory (3):
    ``int(e_l) dt`` (m s), conditional anti-windup. ``out[1:]`` (s, x''*, S'*) are NaN.
    Needs from the model: :func:`~rps3_mj.control.law.leg_lengths`, :func:`~rps3_mj.control.law.leg_jacobian` and
    :func:`~rps3_mj.control.law.gravity_forces` at the reference pose, ``dt``, ``force_limit``; from the sensors
    only ``meas[2]`` (l) and ``meas[3]`` (S).
    """
    lr = np.empty(3)
    J = np.empty((3, 3))
    el = np.empty(3)
    leg_lengths(model, ref[0], lr)
    leg_jacobian(model, ref[0], J)
    F = out[0]
    gravity_forces(model, ref[0], F)
    for i in range(3):
        Sr = J[i, 0] * ref[1, 0] + J[i, 1] * ref[1, 1] + J[i, 2] * ref[1, 2]
        el[i] = lr[i] - meas[2, i]
        eld = Sr - meas[3, i]
        F[i] += gains[i] * el[i] + gains[3 + i] * mem[i] + gains[6 + i] * eld
        for r in range(1, 4):
            out[r, i] = math.nan
    integrate_unless_saturated(model, F, mem, el)


#: This module's jitables, registered by :func:`rps3_mj.control.law.register_jitables`.
JITABLE = [pid_law]


@dataclass(frozen=True)
class PIDGains:
    """Gains of :func:`pid_law` per leg (1, 2, 3); scalars are broadcast.

    Attributes:
        kp: (3,) N/m; ki: (3,) N/(m s) (0 allowed: PD + gravity); kd: (3,) N s/m.
    """

    kp: tuple[float, float, float]
    ki: tuple[float, float, float]
    kd: tuple[float, float, float]

    if TYPE_CHECKING:  # what the generated __init__ accepts (normalized by __post_init__)

        def __init__(self, kp: GainLike, ki: GainLike, kd: GainLike) -> None: ...

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", axis_gain(self.kp, "PIDGains.kp"))
        object.__setattr__(self, "ki", axis_gain(self.ki, "PIDGains.ki", positive=False))
        object.__setattr__(self, "kd", axis_gain(self.kd, "PIDGains.kd"))

    @classmethod
    def triple_pole(cls, mass: float, omega: float) -> PIDGains:
        """Gains placing ``m s^3 + Kd s^2 + Kp s + Ki`` at ``m (s + omega)^3`` for a leg of
        effective mass ``mass`` (kg): ``Kp = 3 m omega^2, Kd = 3 m omega, Ki = m omega^3``."""
        m, w = float(mass), float(omega)
        return cls(kp=3.0 * m * w * w, ki=m * w**3, kd=3.0 * m * w)

    def row(self) -> tuple[float, ...]:
        """``[Kp (3), Ki (3), Kd (3)]``."""
        return (*self.kp, *self.ki, *self.kd)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready gains."""
        return {"kp": list(self.kp), "ki": list(self.ki), "kd": list(self.kd)}


#: Default PID gains: each leg tuned alone, as a decentralised designer would, for the
#: paper run's FL bandwidth (poles at -15 1/s) on the effective mass one leg sees at the home
#: pose: the diagonal of M~ there, 31.5 kg for the nominal platform (its modes, the
#: eigenvalues of M~, are 17.3 kg (heave) and 38.5 kg (tilt): the closed-loop poles spread
#: around 15 1/s, each mode stable since Kd Kp > m Ki for m < 9 x 32 kg). Triple pole with
#: m = 32 kg: Kp = 21,600 N/m, Kd = 1,440 N s/m, Ki = 108,000 N/(m s).
PID_GAINS = PIDGains.triple_pole(32.0, 15.0)


class LegPID(LawController):
    """``pid``: decentralised leg-space PID with gravity compensation at the reference
    (:func:`pid_law`). Args as :class:`rps3_mj.control.law.LawController`
    (``gains`` a :class:`PIDGains`)."""

    name = "pid"
    function = staticmethod(pid_law)
    memory = 3
    gains_type = PIDGains
    gains: PIDGains
