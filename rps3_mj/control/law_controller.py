"""A built-in law of :func:`rps3_mj.control.law.builtin_law` as a controller object.

The controllers of :mod:`rps3_mj.control.integral_action`, :mod:`rps3_mj.control.pid` and
:mod:`rps3_mj.control.super_twisting` are each a law function, a frozen gains record and a
subclass of :class:`LawController`, which gives them what every controller has: ``params``,
``gains``, ``name``, ``to_dict()``, ``law_spec()`` (the compiled loop's
:class:`~rps3_mj.control.law.LawSpec`: :func:`~rps3_mj.control.law.builtin_law` with the gains
row prefixed by the law's code) and ``compute`` (the law in plain Python, through
:class:`~rps3_mj.control.law.CompiledLaw`, for the general loop).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rps3_mj.control.law import CompiledLaw, LawSpec, builtin_law
from rps3_mj.model.kinematics import X_NAMES
from rps3_mj.model.params import Params

__all__ = ["LawController", "LawGains", "axis_gain"]


def axis_gain(
    value: float | ArrayLike, name: str, *, positive: bool = True
) -> tuple[float, float, float]:
    """A per-axis (or per-leg) gain: 3 finite floats (a scalar is broadcast), each > 0 unless
    ``positive`` is False (then >= 0). ``name`` is used in the message."""
    a = np.broadcast_to(np.asarray(value, dtype=float), (3,)) if np.ndim(value) == 0 else None
    if a is None:
        a = np.asarray(value, dtype=float)
        if a.shape != (3,):
            raise ValueError(f"{name} must be a scalar or 3 values, got shape {a.shape}")
    ok = np.isfinite(a) & ((a > 0.0) if positive else (a >= 0.0))
    if not ok.all():
        k = int(np.flatnonzero(~ok)[0])
        raise ValueError(
            f"{name} must be finite and {'> 0' if positive else '>= 0'} on every axis, got "
            f"{a.tolist()} ({X_NAMES[k]}: {a[k]:g})"
        )
    return (float(a[0]), float(a[1]), float(a[2]))


class LawGains(Protocol):
    """What :class:`LawController` needs of a gains record."""

    def row(self) -> tuple[float, ...]:
        """The law's gains row (its own layout), without the code."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready gains (lists per axis)."""
        ...


class LawController:
    """A built-in law as a controller (subclasses set ``name``, ``code``, ``memory`` and
    ``gains_type``).

    Args:
        params: the controller's model parameters.
        gains: the law's gains record.
        control_dt: the control period (s) the law integrates its memory with on the plain-
            Python path (the compiled loop passes its own).
        force_limit: the actuator limit (N) the anti-windup of a law with integral action
            reads on that path (inf: none).

    The memory (integrators) starts from zero at t = 0: ``compute`` at ``t == 0`` forgets it,
    so one controller object can be simulated again (not two runs of one batch at once: give
    each run its own controller).
    """

    name: ClassVar[str] = ""
    code: ClassVar[int] = -1
    memory: ClassVar[int] = 0
    gains_type: ClassVar[type] = object

    def __init__(
        self,
        params: Params,
        gains: Any,
        *,
        control_dt: float = 1e-3,
        force_limit: float | None = math.inf,
    ) -> None:
        if not isinstance(params, Params):
            raise TypeError(f"params must be a rps3_mj.Params, got {type(params).__name__}")
        if not isinstance(gains, self.gains_type):
            raise TypeError(f"gains must be {self.gains_type.__name__}, got {type(gains).__name__}")
        if not (math.isfinite(control_dt) and control_dt > 0.0):
            raise ValueError(f"control_dt must be > 0 s, got {control_dt!r}")
        self.params = params
        self.gains = gains
        self.control_dt = float(control_dt)
        self.force_limit = math.inf if force_limit is None else float(force_limit)
        self._law = CompiledLaw(
            builtin_law,
            params,
            self.gains_row(),
            memory=self.memory,
            name=self.name,
            control_dt=self.control_dt,
            force_limit=self.force_limit,
        )

    def gains_row(self) -> NDArray[np.float64]:
        """``[code, *gains.row()]``: the row :func:`~rps3_mj.control.law.builtin_law` reads."""
        return LawSpec.row([float(self.code), *self.gains.row()])

    def law_spec(self) -> LawSpec:
        """The :class:`~rps3_mj.control.law.LawSpec` the compiled loop runs."""
        return LawSpec(
            builtin_law, self.gains_row(), self.memory, self.name, self.params, {"code": self.code}
        )

    def reset(self) -> None:
        """Forget the memory (the next ``compute`` starts from zeros)."""
        self._law.reset()

    def compute(self, t: float, state: Any, reference: Any) -> Any:
        """The law at one state (3,) or a batch (B, 3), in plain Python (a
        :class:`rps3_mj.control.controllers.ControlOutput`); the memory advances by one
        control period per call and restarts at ``t == 0``."""
        if t == 0.0:
            self._law.reset()
        return self._law.compute(t, state, reference)

    def __call__(self, t: float, state: Any, reference: Any) -> NDArray[np.float64]:
        """Leg forces F (N); see :meth:`compute`."""
        F: NDArray[np.float64] = self.compute(t, state, reference).F
        return F

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (name, gains, memory, limits, model params)."""
        return {
            "controller": self.name,
            **self.gains.to_dict(),
            "law_code": self.code,
            "memory": self.memory,
            "control_dt_s": self.control_dt,
            "force_limit_N": self.force_limit if math.isfinite(self.force_limit) else None,
            "model_params": self.params.to_dict(),
        }
