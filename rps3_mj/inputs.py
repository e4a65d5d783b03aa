"""Input coercion at the public boundary: one place for "shape (n,), finite" checks."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["vector"]


def vector(value: Any, n: int, name: str) -> np.ndarray:
    """``value`` as a float array of shape ``(n,)``; ValueError naming ``name`` otherwise."""
    a = np.asarray(value, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a
