"""Effort and chattering measures of a leg-force history, each defined once.

Pure functions over sampled arrays: ``t`` (N,) sample times (s), uniformly spaced (the control
instants of a run), ``F`` (N, 3) the leg forces applied over ``[t_k, t_k+1)`` (N; zero-order
hold, as every plant of the package applies them) and ``S`` (N, 3) the leg extension rates
(m/s). Windows are selected by the caller (see :func:`rps3_mj.sim.results.metrics`).

The measures, each defined once with its formula and unit in the reference's guide page
"Effort and chattering" (``docs/reference/effort.rst``): force total variation per second
(N/s, :func:`total_variation_rate`), the share of the force power above ``f_cut`` (1,
:func:`high_frequency_share`), RMS force (N, :func:`rms_force`), the integral of F^2 (N^2 s,
:func:`force_squared_integral`), actuator energy ``integral sum_i |F_i S_i| dt`` (J,
:func:`actuator_energy`) and time at the force limit (s, :func:`saturation_time`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "HF_CUTOFF_HZ",
    "Effort",
    "actuator_energy",
    "effort",
    "force_squared_integral",
    "high_frequency_share",
    "rms_force",
    "saturation_time",
    "total_variation_rate",
]

#: Default cut-off of :func:`high_frequency_share` (Hz).
HF_CUTOFF_HZ = 20.0

#: Relative tolerance of "at the force limit" in :func:`saturation_time`: the limit is applied
#: by clipping, so a saturated sample equals the limit to rounding.
_SAT_RTOL = 1e-9


def _series(t: ArrayLike, F: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    t = np.asarray(t, dtype=float)
    F = np.asarray(F, dtype=float)
    if t.ndim != 1 or F.ndim != 2 or F.shape[0] != t.shape[0]:
        raise ValueError(f"t must be (N,) and F (N, legs), got {t.shape} and {F.shape}")
    return t, F


def _holds(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N,) time each sample holds: t_k+1 - t_k, 0 for the last one."""
    return np.append(np.diff(t), 0.0)


def total_variation_rate(t: ArrayLike, F: ArrayLike) -> float:
    """Mean over legs of the total variation of F_i per second (N/s); NaN below 2 samples."""
    t, F = _series(t, F)
    if t.shape[0] < 2 or t[-1] <= t[0]:
        return math.nan
    return float(np.mean(np.sum(np.abs(np.diff(F, axis=0)), axis=0)) / (t[-1] - t[0]))


def high_frequency_share(t: ArrayLike, F: ArrayLike, f_cut: float = HF_CUTOFF_HZ) -> float:
    """Share of the (mean-removed) force power above ``f_cut`` Hz, in [0, 1]; NaN when the
    window is too short to resolve ``f_cut`` (fewer than 2 samples, or its Nyquist rate
    not above ``f_cut``) and 0 for a constant force."""
    t, F = _series(t, F)
    if t.shape[0] < 2 or t[-1] <= t[0]:
        return math.nan
    fs = (t.shape[0] - 1) / (t[-1] - t[0])
    if not 0.0 < f_cut < fs / 2:
        return math.nan
    # imported here: scipy.signal takes 1-5 s to import on 2 busy cores, and importing it with
    # the module delayed rps3 simulate's first-run notice by as much
    from scipy import signal

    f, p = signal.periodogram(F, fs=fs, detrend="constant", axis=0, scaling="spectrum")
    total = float(np.sum(p))
    if total <= 0.0:
        return 0.0
    return float(np.sum(p[f > f_cut]) / total)


def rms_force(F: ArrayLike) -> float:
    """RMS of F over legs and samples (N)."""
    F = np.asarray(F, dtype=float)
    return float(np.sqrt(np.mean(F**2))) if F.size else math.nan


def force_squared_integral(t: ArrayLike, F: ArrayLike) -> float:
    """``sum_i integral F_i^2 dt`` with zero-order hold (N^2 s)."""
    t, F = _series(t, F)
    return float(np.sum(np.sum(F**2, axis=1) * _holds(t)))


def actuator_energy(t: ArrayLike, F: ArrayLike, S: ArrayLike) -> float:
    """``integral sum_i |F_i S_i| dt`` with zero-order hold (J)."""
    t, F = _series(t, F)
    S = np.asarray(S, dtype=float)
    if S.shape != F.shape:
        raise ValueError(f"S must have the shape of F {F.shape}, got {S.shape}")
    return float(np.sum(np.sum(np.abs(F * S), axis=1) * _holds(t)))


def saturation_time(t: ArrayLike, F: ArrayLike, limit: float | None) -> float:
    """Time (s) during which any leg's force is at ``limit`` (N); 0 for no limit."""
    t, F = _series(t, F)
    if limit is None or not math.isfinite(limit):
        return 0.0
    at = np.any(np.abs(F) >= abs(limit) * (1.0 - _SAT_RTOL), axis=1)
    return float(np.sum(_holds(t)[at]))


@dataclass(frozen=True)
class Effort:
    """Effort and chattering of a window of a run (definitions in the module docstring).

    Attributes:
        total_variation: mean per-leg force total variation per second (N/s).
        high_frequency_share: share of force power above ``f_cut`` (1).
        f_cut: the cut-off used (Hz).
        rms_force: RMS force (N).
        force_squared_integral: ``sum_i integral F_i^2 dt`` (N^2 s).
        actuator_energy: ``integral sum_i |F_i S_i| dt`` (J).
        saturation_time: time at the force limit (s).
    """

    total_variation: float
    high_frequency_share: float
    f_cut: float
    rms_force: float
    force_squared_integral: float
    actuator_energy: float
    saturation_time: float


def effort(
    t: ArrayLike,
    F: ArrayLike,
    S: ArrayLike,
    *,
    force_limit: float | None = None,
    f_cut: float = HF_CUTOFF_HZ,
) -> Effort:
    """Every measure of this module over one window (arrays as in the module docstring)."""
    return Effort(
        total_variation=total_variation_rate(t, F),
        high_frequency_share=high_frequency_share(t, F, f_cut),
        f_cut=float(f_cut),
        rms_force=rms_force(F),
        force_squared_integral=force_squared_integral(t, F),
        actuator_energy=actuator_energy(t, F, S),
        saturation_time=saturation_time(t, F, force_limit),
    )
