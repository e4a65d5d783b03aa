"""Timing helpers shared by the validate/bench*.py scripts (never imported by the tests: speed is
measured and printed, not asserted).

The machine may be shared, so each time is the best of several repetitions (the least disturbed),
and every line is a ratio against a reference measured in the same run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Line", "best", "per_call"]


@dataclass(frozen=True)
class Line:
    """One summary line ``name: ratio (project X, reference Y)``; ratio = project / reference
    (lower is better)."""

    name: str
    ratio: float
    project: str
    reference: str
    note: str = ""

    def __str__(self) -> str:
        extra = f"; {self.note}" if self.note else ""
        return (
            f"{self.name}: {self.ratio:.2f}x (project {self.project}, reference "
            f"{self.reference}{extra})"
        )


def best(fn: Callable[[], object], repeat: int = 3) -> float:
    """Best wall time (s) of ``repeat`` calls of ``fn``."""
    t_best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t_best = min(t_best, time.perf_counter() - t0)
    return t_best


def per_call(fn: Callable[[], object], n: int, repeat: int = 3) -> float:
    """Best mean time per call (s) over ``repeat`` loops of ``n`` calls, after one warm-up call
    (first-call costs such as a numba cache load are not in the figure)."""
    fn()

    def loop() -> None:
        for _ in range(n):
            fn()

    return best(loop, repeat) / n
