"""Manipulator parameters (paper, Table 1)."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

from rps3_mj.model.legs import LegParams

__all__ = ["Params"]


@dataclass(frozen=True)
class Params:
    """Geometric and inertial parameters of the 3-RPS manipulator (SI units).

    The default is the paper's nominal ("certain") column of Table 1.

    Attributes:
        R: base radius, distance from the base centre to each revolute joint P_i (m).
        r: platform radius, distance from the platform centre C to each ball joint B_i (m).
        m_p: platform mass (kg).
        Ixx, Iyy, Izz: principal moments of inertia of the platform about C in the body
            frame xyz (kg m^2).
        g: gravitational acceleration, acting along -Z (m/s^2).
        l_min, l_max: optional leg stroke limits (m); ``None`` (default, as in the paper)
            means unlimited.
        legs: mass properties of the legs (:class:`rps3_mj.LegParams`); ``None`` (default) is
            the paper's massless-leg model. With legs set, the dynamics add the leg bodies'
            kinetic and potential energy (``rps3_mj.model.legs``).
    """

    R: float = 0.4
    r: float = 0.3
    m_p: float = 50.0
    Ixx: float = 5.0
    Iyy: float = 5.0
    Izz: float = 10.0
    g: float = 9.81
    l_min: float | None = None
    l_max: float | None = None
    legs: LegParams | None = None

    def __post_init__(self) -> None:
        # every real number is accepted (Python or numpy: np.float32(50), np.int64(5)) and
        # stored as a Python float; bool, complex, strings and arrays are not
        for name in ("R", "r", "m_p", "Ixx", "Iyy", "Izz", "g", "l_min", "l_max"):
            value = getattr(self, name)
            if value is None and name in ("l_min", "l_max"):
                continue
            if not isinstance(value, numbers.Real) or isinstance(value, (bool, np.bool_)):
                raise ValueError(
                    f"Params.{name} must be a real number, got {value!r} ({type(value).__name__})"
                )
            object.__setattr__(self, name, float(value))
        for name in ("R", "r", "m_p", "Ixx", "Iyy", "Izz"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"Params.{name} must be positive and finite, got {value!r}")
        if not math.isfinite(self.g) or self.g < 0.0:
            raise ValueError(f"Params.g must be finite and >= 0, got {self.g!r}")
        # Principal inertias of a rigid body satisfy the triangle inequality (equality allowed
        # for a planar lamina, e.g. the paper's Izz = Ixx + Iyy).
        i = (self.Ixx, self.Iyy, self.Izz)
        names = ("Ixx", "Iyy", "Izz")
        for k in range(3):
            others = i[(k + 1) % 3] + i[(k + 2) % 3]
            if i[k] > others * (1.0 + 1e-12):
                raise ValueError(
                    f"Params.{names[k]} = {i[k]!r} violates the triangle inequality of principal "
                    f"inertias ({names[k]} <= sum of the other two = {others!r})"
                )
        for name in ("l_min", "l_max"):
            value = getattr(self, name)
            if value is not None and (not math.isfinite(value) or value <= 0.0):
                raise ValueError(
                    f"Params.{name} must be positive and finite or None, got {value!r}"
                )
        if self.l_min is not None and self.l_max is not None and self.l_min >= self.l_max:
            raise ValueError(
                f"Params.l_min ({self.l_min!r}) must be smaller than Params.l_max ({self.l_max!r})"
            )
        if self.legs is not None and not isinstance(self.legs, LegParams):
            raise ValueError(
                f"Params.legs must be a LegParams or None, got {type(self.legs).__name__}"
            )

    @classmethod
    def paper_nominal(cls) -> Params:
        """The paper's nominal ("certain") column of Table 1 (same as ``Params()``)."""
        return cls()

    @classmethod
    def paper_uncertain(cls) -> Params:
        """The paper's uncertain column of Table 1 (what the controller believes)."""
        return cls(R=0.35, r=0.25, m_p=45.0, Ixx=4.5, Iyy=4.5, Izz=9.0)

    def replace(self, **changes: Any) -> Params:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, float | dict[str, float] | None]:
        """The fields as a plain dict (for metadata; ``legs`` as a nested dict or None)."""
        return dataclasses.asdict(self)
