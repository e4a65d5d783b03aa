"""Input coercion at the public boundary: one place for the shape and finiteness checks.

Messages name the argument and say what was expected and what came, in plain words (no numpy
reprs): ``x must be finite; x[0] is nan``, ``trailing dimension of q must be 6, got shape (5,)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["vector", "array", "same_batch"]


def _where(name: str, index: tuple[int, ...]) -> str:
    return f"{name}[{', '.join(str(int(i)) for i in index)}]"


def _check_finite(a: NDArray[np.float64], name: str) -> None:
    if not np.all(np.isfinite(a)):
        index = tuple(np.argwhere(~np.isfinite(a))[0])
        raise ValueError(f"{name} must be finite; {_where(name, index)} is {float(a[index])}")


def vector(value: Any, n: int, name: str) -> NDArray[np.float64]:
    """``value`` as a float array of shape ``(n,)``; ValueError naming ``name`` otherwise."""
    a = np.asarray(value, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    _check_finite(a, name)
    return a


def array(value: Any, n: int, name: str) -> NDArray[np.float64]:
    """``value`` as a float array with trailing dimension ``n`` (any leading batch dimensions)
    and finite entries; ValueError naming ``name`` otherwise."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers with trailing dimension {n}, got "
                         f"{type(value).__name__}") from None
    if a.ndim == 0 or a.shape[-1] != n:
        raise ValueError(f"trailing dimension of {name} must be {n}, got shape {a.shape}")
    _check_finite(a, name)
    return a


def same_batch(a: NDArray[Any], b: NDArray[Any], na: str, nb: str) -> None:
    """ValueError unless the batch shapes (all but the last axis) of a and b broadcast."""
    if a.shape[:-1] != b.shape[:-1]:
        try:
            np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
        except ValueError:
            raise ValueError(
                f"batch shapes of {na} {a.shape[:-1]} and {nb} {b.shape[:-1]} do not broadcast"
            ) from None
