"""Theory of the sampled, delayed loop: where FL loses stability and how large a limit cycle a
delay gives the SMC (issue 20, item 4).

**The model, per axis.** After exact linearisation (the controller's model equals the plant's,
no disturbance) each task axis obeys ``e'' = u`` with ``e = x - x_r`` (rad or m) and ``u`` the
commanded error acceleration. The controller samples ``(e, e')`` at ``t_m = m T`` (``T``, the
control period, s), computes a command ``c_m`` and that command acts over
``[t_m + tau, t_{m+1} + tau)`` (zero-order hold, ``tau`` the measurement-to-actuation delay,
s). FL commands ``c_m = -Kp e_m - Kd e'_m``. Nothing else enters: the plant step only matters
through ``T`` and ``tau`` (the plant integrates piecewise-constant inputs of a double
integrator exactly, RK4 included).

**Exact discretisation.** With ``tau = q T + sigma`` (``q`` whole periods, ``0 <= sigma < T``)
the state at the sample instants obeys

    z_{m+1} = Phi z_m + A_sigma c_{m-q-1} + B_sigma c_{m-q},
    Phi = [[1, T], [0, 1]],
    A_sigma = Gamma(0, sigma), B_sigma = Gamma(sigma, T),
    Gamma(a, b) = int_a^b exp(A (T - s)) B ds = [((T - a)^2 - (T - b)^2) / 2, b - a],

(``z = (e, e')``, ``A = [[0, 1], [0, 0]]``, ``B = [0, 1]``); with the past commands
``c_{m-1} ... c_{m-q-1}`` as extra states this is one matrix (:func:`closed_loop`), whose
characteristic polynomial (:func:`characteristic_polynomial`) has the closed-loop poles as
roots. The loop is stable iff every root lies inside the unit circle; :func:`critical_delay`
and :func:`critical_period` find where the largest root modulus crosses 1 (``brentq`` on the
first sign change of a scan; the modulus is continuous in ``tau`` and ``T``). Without delay
the Jury test gives the closed form ``T_c = min(2 / Kd, 2 Kd / Kp)`` (the tests use it); for
``T -> 0`` the critical delay tends to that of ``e'' + Kd e'(t - tau) + Kp e(t - tau) = 0``,
:func:`continuous_critical_delay`.

**SMC.** Inside its boundary layer ``|s| <= Phi`` (``s = e' + gamma e``) the saturated law
``e''* = -(eta + gamma) e' - (beta |e| + eps) s / Phi`` is, neglecting ``beta |e|`` against
``eps`` (``|e| << eps / beta``: 0.27 rad with the scenarios' gains), the PD law
``Kp = eps gamma / Phi``, ``Kd = eta + gamma + eps / Phi`` (:func:`smc_layer_gains`): its
critical delay follows as for FL. Beyond it the loop oscillates and the oscillation grows until
``|s|`` leaves the layer, where the saturation lowers the loop gain: a limit cycle.
:func:`smc_limit_cycle` estimates it by harmonic balance on the exact discrete loop: the linear
part ``G(z)`` from the switching term ``w = -eps sat(s / Phi)`` to ``s`` (the same matrix with
``Kp = 0``, ``Kd = eta + gamma``; ``w`` enters with the command, sampled and delayed) at
``z = exp(i omega T)``, and the describing function of ``eps sat(s / Phi)`` for a sinusoid of
amplitude ``A``, ``N(A) = (2 eps / (pi Phi)) (asin(r) + r sqrt(1 - r^2))``, ``r = Phi / A``
(``eps / Phi`` for ``A <= Phi``). A cycle exists where ``G(exp(i omega T)) = -1 / N(A)``:
``omega`` is the phase crossover of ``G`` and ``A`` solves ``N(A) = -1 / Re G``. Assumptions:
the higher harmonics of ``sat`` are filtered by the loop (``G`` falls at least as 1/omega: the
estimate is an approximation, its error measured in the tests), the term ``beta |e| sw(s)``
is neglected, and ``e`` follows ``s`` through ``e' + gamma e = s``, so the error amplitude is
``A / sqrt(omega^2 + gamma^2)``.

Units: s, 1/s, 1/s^2 for the gains; amplitudes in the axis' unit (rad or m; s in rad/s or
m/s). Pure numpy/scipy, one axis at a time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

__all__ = [
    "LimitCycle",
    "characteristic_polynomial",
    "closed_loop",
    "continuous_critical_delay",
    "critical_delay",
    "critical_period",
    "jury_critical_period",
    "loop_transfer",
    "saturation_describing_function",
    "smc_layer_gains",
    "smc_limit_cycle",
    "spectral_radius",
]

#: Points of the scan that brackets the first crossing of a stability boundary (its spacing
#: must be below the width of any stable window beyond the first boundary: the tests check the
#: found boundary against a finer scan and the closed forms).
_SCAN = 200

#: A remainder of ``tau / T`` closer than this (relative) to a whole period is that period.
_WHOLE_RTOL = 1e-12


def _split(period: float, delay: float) -> tuple[int, float]:
    """``delay = q period + sigma`` with ``0 <= sigma < period``."""
    if not (period > 0 and math.isfinite(period)):
        raise ValueError(f"control period must be > 0 s, got {period!r}")
    if not (delay >= 0 and math.isfinite(delay)):
        raise ValueError(f"delay must be >= 0 s, got {delay!r}")
    n = delay / period
    q = math.floor(n)
    if n - q > 1.0 - _WHOLE_RTOL:
        q += 1
    sigma = max(0.0, delay - q * period)
    if sigma <= _WHOLE_RTOL * period:
        sigma = 0.0
    return q, sigma


def _gamma(T: float, a: float, b: float) -> NDArray[np.float64]:
    """``int_a^b exp(A (T - s)) B ds`` of the double integrator (2,)."""
    return np.array([((T - a) ** 2 - (T - b) ** 2) / 2.0, b - a])


def closed_loop(
    kp: float, kd: float, period: float, delay: float = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The sampled, delayed PD loop of one axis at the sample instants (module docstring).

    Args:
        kp, kd: PD gains of ``c = -kp e - kd e'`` (1/s^2, 1/s).
        period: control period T (s); delay: tau (s), >= 0.

    Returns:
        ``(M, b)``: the (n, n) matrix of ``X_{m+1} = M X_m + b w_m`` with
        ``X = (e, e', c_{m-1}, ..., c_{m-k})`` (the commands still to act, ``k = q`` or
        ``q + 1``) and ``b`` the (n,) column of an extra input ``w`` added to the command
        (``c_m = -kp e_m - kd e'_m + w_m``).
    """
    q, sigma = _split(period, delay)
    T = period
    phi = np.array([[1.0, T], [0.0, 1.0]])
    a_s, b_s = _gamma(T, 0.0, sigma), _gamma(T, sigma, T)
    nb = q + (1 if sigma > 0.0 else 0)
    n = 2 + nb
    M = np.zeros((n, n))
    b = np.zeros(n)
    K = np.array([kp, kd])
    M[:2, :2] = phi
    if q == 0:  # c_{m-q} = c_m = -K z_m + w_m
        M[:2, :2] -= np.outer(b_s, K)
        b[:2] += b_s
    else:  # c_{m-q} is the buffer's entry q
        M[:2, 1 + q] += b_s
    if sigma > 0.0:  # c_{m-q-1}: entry q + 1
        M[:2, 2 + q] += a_s
    if nb:
        M[2, :2] = -K
        b[2] = 1.0
        for i in range(1, nb):
            M[2 + i, 1 + i] = 1.0
    return M, b


def characteristic_polynomial(
    kp: float, kd: float, period: float, delay: float = 0.0
) -> NDArray[np.float64]:
    """Coefficients (highest power first) of ``det(z I - M)`` of :func:`closed_loop`."""
    return np.real(np.poly(closed_loop(kp, kd, period, delay)[0]))


def spectral_radius(kp: float, kd: float, period: float, delay: float = 0.0) -> float:
    """Largest modulus of the closed-loop poles (< 1: stable)."""
    return float(np.max(np.abs(np.linalg.eigvals(closed_loop(kp, kd, period, delay)[0]))))


def _first_crossing(f: Callable[[float], float], lo: float, hi: float, n: int) -> float:
    """The first root of ``f`` on a scan of ``n`` points of ``[lo, hi]`` (``f(lo) < 0``),
    refined by ``brentq``; NaN if ``f`` stays negative."""
    grid = np.linspace(lo, hi, n)
    prev = grid[0]
    if f(prev) >= 0.0:
        raise ValueError(f"the loop is not stable at the start of the scan ({lo:g})")
    for x in grid[1:]:
        if f(x) >= 0.0:
            return float(optimize.brentq(f, prev, x, xtol=1e-12 * max(1.0, x), rtol=1e-12))
        prev = x
    return math.nan


def critical_delay(kp: float, kd: float, period: float, *, max_delay: float = 1.0) -> float:
    """The smallest delay (s) at which the loop of :func:`closed_loop` becomes unstable (its
    largest pole modulus reaches 1), searched up to ``max_delay`` (s; NaN beyond).

    Raises:
        ValueError: the loop is unstable already without delay.
    """
    f = lambda tau: spectral_radius(kp, kd, period, tau) - 1.0  # noqa: E731
    return _first_crossing(f, 0.0, max_delay, _SCAN)


def critical_period(kp: float, kd: float, delay: float = 0.0, *, max_period: float = 1.0) -> float:
    """The smallest control period (s) at which the loop becomes unstable, at a fixed delay
    (s), searched up to ``max_period`` (NaN beyond)."""
    f = lambda T: spectral_radius(kp, kd, T, delay) - 1.0  # noqa: E731
    lo = max(1e-9, 1e-6 * max_period)
    return _first_crossing(f, lo, max_period, _SCAN)


def jury_critical_period(kp: float, kd: float) -> float:
    """The closed-form critical period (s) without delay, from the Jury conditions of
    ``z^2 + a_1 z + a_0``, ``a_1 = -(2 - Kd T - Kp T^2 / 2)``, ``a_0 = 1 - Kd T + Kp T^2 / 2``:
    ``1 + a_1 + a_0 = Kp T^2 > 0``; ``1 - a_1 + a_0 = 4 - 2 Kd T > 0``; ``a_0 < 1`` iff
    ``T < 2 Kd / Kp``; ``a_0 > -1`` for every T when ``Kd^2 <= 4 Kp`` (damping ratio <= 1,
    required here). Hence ``T_c = min(2 / Kd, 2 Kd / Kp)``."""
    if kd**2 > 4.0 * kp:  # 2 - Kd T + Kp T^2 / 2 > 0 can fail: not this closed form
        raise ValueError("closed form only for Kd^2 <= 4 Kp (no real root of 1 + a_0)")
    return min(2.0 / kd, 2.0 * kd / kp)


def continuous_critical_delay(kp: float, kd: float) -> float:
    """Critical delay (s) of ``e'' + Kd e'(t - tau) + Kp e(t - tau) = 0``: at the crossover
    ``omega^2 = (Kd^2 + sqrt(Kd^4 + 4 Kp^2)) / 2`` (``|Kp + i Kd omega| = omega^2``),
    ``tau = atan2(Kd omega, Kp) / omega``."""
    w = math.sqrt((kd**2 + math.sqrt(kd**4 + 4.0 * kp**2)) / 2.0)
    return math.atan2(kd * w, kp) / w


# ---------------------------------------------------------------------------------------------
# SMC


def smc_layer_gains(gamma: float, eta: float, eps: float, boundary: float) -> tuple[float, float]:
    """``(Kp, Kd)`` of the SMC inside its boundary layer: ``eps gamma / Phi`` (1/s^2) and
    ``eta + gamma + eps / Phi`` (1/s) (module docstring; ``beta |e|`` neglected)."""
    return eps * gamma / boundary, eta + gamma + eps / boundary


def loop_transfer(gamma: float, eta: float, period: float, delay: float, omega: float) -> complex:
    """``G(exp(i omega T))``: from the switching term ``w`` (added to the command, sampled and
    delayed with it) to ``s = e' + gamma e`` at the sample instants, with the linear part of
    the SMC law (``-(eta + gamma) e'``) closed; ``omega`` in rad/s."""
    M, b = closed_loop(0.0, eta + gamma, period, delay)
    c = np.zeros(M.shape[0])
    c[:2] = (gamma, 1.0)
    z = np.exp(1j * omega * period)
    return complex(c @ np.linalg.solve(z * np.eye(M.shape[0]) - M, b))


def saturation_describing_function(amplitude: float, eps: float, boundary: float) -> float:
    """Describing function of ``eps sat(s / Phi)`` for ``s = A sin(omega t)`` (1/s): ``eps/Phi``
    for ``A <= Phi``, else ``(2 eps / (pi Phi)) (asin(r) + r sqrt(1 - r^2))``, ``r = Phi/A``."""
    if amplitude <= boundary:
        return eps / boundary
    r = boundary / amplitude
    return 2.0 * eps / (math.pi * boundary) * (math.asin(r) + r * math.sqrt(1.0 - r * r))


@dataclass(frozen=True)
class LimitCycle:
    """The SMC's delay-induced limit cycle on one axis, by harmonic balance.

    Attributes:
        frequency: oscillation frequency (Hz).
        s_amplitude: amplitude of the sliding variable s (rad/s or m/s).
        e_amplitude: amplitude of the error e (rad or m), ``A / sqrt(omega^2 + gamma^2)``.
        layer_ratio: ``s_amplitude / Phi`` (> 1: the cycle leaves the boundary layer).
    """

    frequency: float
    s_amplitude: float
    e_amplitude: float
    layer_ratio: float


def smc_limit_cycle(
    gamma: float, eta: float, eps: float, boundary: float, period: float, delay: float
) -> LimitCycle | None:
    """The limit cycle a delay (s) causes, at control period T (s) (module docstring), or
    ``None`` when the loop inside the boundary layer is stable (no cycle)."""
    kp, kd = smc_layer_gains(gamma, eta, eps, boundary)
    if spectral_radius(kp, kd, period, delay) < 1.0:
        return None
    nyq = math.pi / period
    im = lambda w: loop_transfer(gamma, eta, period, delay, w).imag  # noqa: E731
    grid = np.linspace(nyq * 1e-4, nyq * (1 - 1e-9), 4096)
    vals = [im(w) for w in grid]
    omega = math.nan
    for k in range(1, len(grid)):
        if vals[k - 1] * vals[k] <= 0.0:
            w = float(optimize.brentq(im, grid[k - 1], grid[k], xtol=1e-12))
            if loop_transfer(gamma, eta, period, delay, w).real < 0.0:
                omega = w
                break
    if not math.isfinite(omega):
        return None
    n_needed = -1.0 / loop_transfer(gamma, eta, period, delay, omega).real
    if n_needed >= eps / boundary:  # the layer is not the reason; no saturation cycle
        return None
    f = lambda A: saturation_describing_function(A, eps, boundary) - n_needed  # noqa: E731
    hi = boundary * 2.0
    while f(hi) > 0.0:
        hi *= 2.0
    A = float(optimize.brentq(f, boundary, hi, xtol=1e-14 * hi))
    return LimitCycle(
        frequency=omega / (2.0 * math.pi),
        s_amplitude=A,
        e_amplitude=A / math.hypot(omega, gamma),
        layer_ratio=A / boundary,
    )
