"""Exceptions of rps3_mj.

All subclass :class:`ValueError` (or :class:`RuntimeError` for simulation failures) so that
callers may catch the builtin; each carries the offending quantity as attributes.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "ForwardKinematicsError",
    "SimulationDiverged",
    "SingularityError",
    "WorkspaceError",
]


class WorkspaceError(ValueError):
    """A pose outside the manipulator's workspace.

    Raised for a pose below the base (Zc <= 0), where the loop-closure constraints have no
    solution (cos(phi) + cos(theta) <= 0), off the constraint manifold, or with a leg outside
    its stroke limits.

    Attributes:
        quantity: name of the violated quantity (e.g. ``"Zc"``, ``"cos(phi)+cos(theta)"``).
        value: its value at the first offending batch element.
        index: batch index (tuple) of the first offending element, ``()`` for unbatched input.
    """

    def __init__(
        self, message: str, *, quantity: str = "", value: Any = None, index: tuple[int, ...] = ()
    ) -> None:
        super().__init__(message)
        self.quantity = quantity
        self.value = value
        self.index = index


class SingularityError(ValueError):
    """A (near) singular configuration: the inverse Jacobian cannot be inverted reliably.

    Attributes:
        cond: condition number of the offending matrix.
        index: batch index (tuple) of the first offending element.
    """

    def __init__(
        self, message: str, *, cond: float = float("inf"), index: tuple[int, ...] = ()
    ) -> None:
        super().__init__(message)
        self.cond = cond
        self.index = index


class ForwardKinematicsError(ValueError):
    """Newton's forward kinematics did not converge, or converged to another assembly mode.

    Attributes:
        residual: norm of the leg-length + constraint residual at the last iterate (m).
        iterations: number of Newton iterations performed.
        q: the last iterate (6,) [Xc, Yc, Zc, phi, theta, psi].
    """

    def __init__(self, message: str, *, residual: float, iterations: int, q: Any = None) -> None:
        super().__init__(message)
        self.residual = residual
        self.iterations = iterations
        self.q = q


class SimulationDiverged(RuntimeError):
    """A simulation produced NaN, a MuJoCo warning, or left the workspace.

    Attributes:
        result: the partial result computed up to the failure (a ``Result`` or ``None``).
        time: simulation time of the failure (s).
    """

    def __init__(self, message: str, *, result: Any = None, time: float = float("nan")) -> None:
        super().__init__(message)
        self.result = result
        self.time = time
