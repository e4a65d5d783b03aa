"""Input coercion at the public boundary: one place for shape and finiteness checks.

Every function returns float data and raises ``ValueError`` with a message in plain words that
names the argument and says what was expected and what was given (no numpy reprs):
``x must be finite; x[0] is nan``, ``trailing dimension of q must be 6, got shape (5,)``.

* :func:`vector`: exactly shape ``(n,)``, finite (the MuJoCo layer's single states);
* :func:`batch`: trailing dimension ``n``, any leading batch dimensions,
  finite (the analytic model's batched arrays);
* :func:`same_batch`: two batched arrays whose leading dimensions broadcast;
* :func:`per_axis`: a scalar (broadcast) or 3 values (phi, theta, Zc) as a tuple of floats
  (gains, amplitudes), optionally > 0;
* :func:`shaped`: an array of a given shape with ``None`` as "any length" (time series).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["batch", "per_axis", "same_batch", "shaped", "vector"]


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


def batch(value: Any, n: int, name: str) -> NDArray[np.float64]:
    """``value`` as a float array with trailing dimension ``n`` (any leading batch dimensions),
    every entry finite; ValueError naming ``name`` and the first bad entry otherwise."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be an array of numbers with trailing dimension {n}, got "
            f"{type(value).__name__}"
        ) from None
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


def per_axis(
    value: float | ArrayLike, name: str, *, positive: bool = False
) -> tuple[float, float, float]:
    """A per-axis value (phi, theta, Zc) as a tuple of 3 finite floats; a scalar is
    broadcast. With ``positive`` every entry must be > 0."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(3, float(a))
    if a.shape != (3,):
        raise ValueError(
            f"{name} must be a scalar or 3 values (phi, theta, Zc), got shape {a.shape}"
        )
    if not np.all(np.isfinite(a)) or (positive and np.any(a <= 0.0)):
        raise ValueError(
            f"{name} must be finite{' and > 0' if positive else ''} per axis, got {a.tolist()}"
        )
    return (float(a[0]), float(a[1]), float(a[2]))


def shaped(
    value: ArrayLike, shape: tuple[int | None, ...], name: str, *, finite: bool = False
) -> NDArray[np.float64]:
    """``value`` as a float array of ``shape`` (``None``: any length along that axis);
    with ``finite`` every entry must be finite."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim != len(shape) or any(
        s is not None and s != k for s, k in zip(shape, arr.shape, strict=True)
    ):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr
