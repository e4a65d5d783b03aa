"""The statistics every report states, defined once (issue 21).

* Proportions (:func:`proportion`): the fraction of draws for which something holds with its
  95% interval, Wilson's score interval by default (good coverage for small n and for rates
  near 0 or 1, where the normal approximation fails) or the exact Clopper-Pearson interval
  (``scipy.stats.binomtest(...).proportion_ci``). A level whose runs are all identical
  (deterministic: no drawn quantity enters it, e.g. model-error scale 0 without noise) has no
  interval: it is one experiment repeated, reported as "deterministic, n identical runs".
* Medians and quantiles: ``numpy.quantile`` (linear interpolation, the conventional
  definition: the median of an even count is the mean of the two middle values), over the
  finite values.
* Paired comparisons (:func:`paired_test`): "A beats B" on the same draws, with the Wilcoxon
  signed-rank test (scipy) or the sign test (exact binomial), a two-sided p-value and an effect
  size (matched-pairs rank-biserial correlation, resp. (wins - losses) / n).
* Ratios (:func:`ratio_interval`): the ratio of two medians with a paired percentile-bootstrap
  interval (``scipy.stats.bootstrap``).
* Margins (:func:`margins`): the distribution of ``band - |steady error|`` (positive: inside
  the band by that much), not only the pass rate.

Pure functions over arrays and frozen dataclasses; nothing prints.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "CONFIDENCE",
    "Distribution",
    "PairedTest",
    "Proportion",
    "RatioInterval",
    "clopper_pearson_interval",
    "distribution",
    "finite",
    "identical_rows",
    "margins",
    "median",
    "paired_test",
    "proportion",
    "quantile",
    "ratio_interval",
    "wilson_interval",
]

#: Confidence level of every interval the reports state.
CONFIDENCE = 0.95

_Z95 = 1.959963984540054  # two-sided 95% normal quantile, scipy.stats.norm.ppf(0.975)


def finite(values: Iterable[float]) -> NDArray[np.float64]:
    """The finite values of ``values`` as a float array (NaN, +-inf dropped)."""
    a = np.asarray([float(v) for v in values], dtype=float)
    return a[np.isfinite(a)]


def quantile(values: Iterable[float], q: float) -> float:
    """``numpy.quantile`` (linear interpolation) of the finite values; NaN if there are none."""
    a = finite(values)
    return float(np.quantile(a, q)) if a.size else math.nan


def median(values: Iterable[float]) -> float:
    """The conventional median of the finite values (mean of the two middle ones for an even
    count); NaN if there are none."""
    return quantile(values, 0.5)


# --------------------------------------------------------------------------------------------
# proportions
# --------------------------------------------------------------------------------------------
def wilson_interval(successes: int, n: int, *, z: float = _Z95) -> tuple[float, float]:
    """The Wilson score interval (low, high) of a binomial proportion; (0, 1) for n = 0.

    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with ``p = successes / n``.
    """
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in 0..n, got {successes} of {n}")
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # the interval always contains p (exact arithmetic); keep it so after rounding
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


def clopper_pearson_interval(
    successes: int, n: int, *, confidence: float = CONFIDENCE
) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval of a binomial proportion, from
    ``scipy.stats.binomtest(successes, n).proportion_ci(confidence, method="exact")``;
    (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in 0..n, got {successes} of {n}")
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(n)).proportion_ci(confidence, method="exact")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class Proportion:
    """A fraction of draws with its interval.

    Attributes:
        k, n: successes and draws.
        low, high: the 95% interval; ``None`` for a deterministic level (no sampling
            variability to bound) or n = 0.
        deterministic: the n runs are identical (one experiment, repeated).
        method: ``"wilson"`` or ``"clopper-pearson"``.
    """

    k: int
    n: int
    low: float | None
    high: float | None
    deterministic: bool = False
    method: str = "wilson"

    @property
    def rate(self) -> float:
        """k / n (NaN for n = 0)."""
        return self.k / self.n if self.n else math.nan

    def text(self) -> str:
        """``"k/n = 0.760 (95% CI 0.668-0.833)"``, or for a deterministic level
        ``"holds (deterministic, 1000 identical runs)"`` / ``"does not hold (...)"``."""
        if self.n == 0:
            return "n/a (no runs)"
        if self.deterministic:
            verdict = "holds" if self.k == self.n else "does not hold"
            return f"{verdict} (deterministic, {self.n} identical runs)"
        return f"{self.k}/{self.n} = {self.rate:.3f} (95% CI {self.low:.3f}-{self.high:.3f})"

    def short(self) -> str:
        """``"0.760 [0.668, 0.833]"`` or ``"1 (deterministic, n = 1000)"``."""
        if self.n == 0:
            return "n/a"
        if self.deterministic:
            return f"{self.rate:g} (deterministic, n = {self.n})"
        return f"{self.rate:.3f} [{self.low:.3f}, {self.high:.3f}]"


def proportion(
    successes: int, n: int, *, deterministic: bool = False, method: str = "wilson"
) -> Proportion:
    """``successes`` of ``n`` draws with its 95% interval (none if ``deterministic``).

    Args:
        successes, n: counts (0 <= successes <= n).
        deterministic: the n runs are identical (:func:`identical_rows`): no interval.
        method: ``"wilson"`` (:func:`wilson_interval`) or ``"clopper-pearson"``
            (:func:`clopper_pearson_interval`).

    Raises:
        ValueError: an unknown method, or successes outside 0..n.
    """
    if method not in ("wilson", "clopper-pearson"):
        raise ValueError(f"method must be 'wilson' or 'clopper-pearson', got {method!r}")
    if not 0 <= successes <= max(n, 0):
        raise ValueError(f"successes must be in 0..n, got {successes} of {n}")
    if deterministic and n > 0 and successes not in (0, n):
        raise ValueError(f"a deterministic level has 0 or n successes, got {successes} of {n}")
    if n <= 0 or deterministic:
        return Proportion(int(successes), int(n), None, None, bool(deterministic and n), method)
    fn = wilson_interval if method == "wilson" else clopper_pearson_interval
    lo, hi = fn(successes, n)
    return Proportion(int(successes), int(n), lo, hi, False, method)


def identical_rows(
    rows: Sequence[Mapping[str, object]], ignore: Iterable[str] = ("run_id", "sample")
) -> bool:
    """Whether every row equals the first on every column but ``ignore`` (the draw's labels):
    a level whose runs are all identical is deterministic. False for fewer than 2 rows."""
    if len(rows) < 2:
        return False
    skip = set(ignore)
    keys = [k for k in rows[0] if k not in skip]

    def same(a: object, b: object) -> bool:
        if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
            return True
        return a == b

    first = rows[0]
    return all(same(r.get(k), first[k]) for r in rows[1:] for k in keys)


# --------------------------------------------------------------------------------------------
# paired comparisons, ratios, margins
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PairedTest:
    """A paired comparison "A below B" on the same draws (lower is better: errors, forces).

    Attributes:
        n: pairs compared (ties included; the Wilcoxon test drops zero differences).
        wins, losses, ties: pairs with a < b, a > b, a == b.
        p_value: two-sided p-value of "no difference" (NaN when every pair ties).
        effect: effect size in [-1, 1], positive when A is lower: for the Wilcoxon test the
            matched-pairs rank-biserial correlation ``(R- - R+) / (R- + R+)`` of the ranks of
            ``|b - a|`` (R-: pairs with a < b); for the sign test ``(wins - losses) / (wins +
            losses)``.
        median_difference: median of ``a - b`` (units of the data).
        method: ``"wilcoxon"`` or ``"sign"``.
        deterministic: every pair is the same experiment (no test is meaningful then; p is
            NaN).
    """

    n: int
    wins: int
    losses: int
    ties: int
    p_value: float
    effect: float
    median_difference: float
    method: str
    deterministic: bool = False

    def text(self, a: str = "A", b: str = "B") -> str:
        """One clause: ``"SMC below FL in 998/1000 pairs (Wilcoxon p = 3e-165, rank-biserial
        r = 0.99)"``."""
        if self.n == 0:
            return f"{a} vs {b}: no pairs"
        head = f"{a} below {b} in {self.wins}/{self.n} pairs"
        if self.deterministic:
            return f"{head} (deterministic, {self.n} identical runs)"
        name = "Wilcoxon" if self.method == "wilcoxon" else "sign test"
        what = "rank-biserial r" if self.method == "wilcoxon" else "(wins - losses) / n"
        return f"{head} ({name} p = {self.p_value:.2g}, {what} = {self.effect:.2f})"


def _finite_pairs(a: ArrayLike, b: ArrayLike, what: str) -> tuple[NDArray, NDArray]:
    """``a``, ``b`` as (n,) float arrays without the pairs that hold a non-finite value."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"{what} must be (n,) arrays of one length, got {x.shape}, {y.shape}")
    keep = np.isfinite(x) & np.isfinite(y)
    return x[keep], y[keep]


def paired_test(
    a: ArrayLike, b: ArrayLike, *, method: str = "wilcoxon", deterministic: bool = False
) -> PairedTest:
    """Paired test of ``a < b`` (e.g. SMC's vs FL's steady RMS error on the same draws).

    Args:
        a, b: (n,) paired values; pairs with a non-finite value are dropped.
        method: ``"wilcoxon"`` (``scipy.stats.wilcoxon``, two-sided, zero differences dropped)
            or ``"sign"`` (``scipy.stats.binomtest`` of wins among non-tied pairs, p = 1/2).
        deterministic: the pairs are identical repetitions: counts only, p = NaN.

    Raises:
        ValueError: a and b of different lengths, or an unknown method.
    """
    if method not in ("wilcoxon", "sign"):
        raise ValueError(f"method must be 'wilcoxon' or 'sign', got {method!r}")
    x, y = _finite_pairs(a, b, "a and b")
    d = x - y
    wins, losses = int(np.sum(d < 0)), int(np.sum(d > 0))
    ties = int(d.size - wins - losses)
    med = float(np.median(d)) if d.size else math.nan
    if deterministic or wins + losses == 0:
        eff = math.nan if wins + losses == 0 else (wins - losses) / (wins + losses)
        return PairedTest(
            int(d.size), wins, losses, ties, math.nan, eff, med, method, deterministic
        )
    if method == "sign":
        from scipy.stats import binomtest

        p = float(binomtest(wins, wins + losses, 0.5).pvalue)
        eff = (wins - losses) / (wins + losses)
    else:
        from scipy.stats import rankdata, wilcoxon

        nz = d[d != 0]
        ranks = rankdata(np.abs(nz))
        r_minus, r_plus = float(ranks[nz < 0].sum()), float(ranks[nz > 0].sum())
        eff = (r_minus - r_plus) / (r_minus + r_plus)
        p = float(wilcoxon(x, y, zero_method="wilcox").pvalue)
    return PairedTest(int(d.size), wins, losses, ties, p, eff, med, method)


@dataclass(frozen=True)
class RatioInterval:
    """``median(num) / median(den)`` with a paired percentile-bootstrap 95% interval.

    Attributes:
        ratio: the point estimate; low, high: the interval (equal to ``ratio`` for a
            deterministic or constant sample); n: pairs used.
    """

    ratio: float
    low: float
    high: float
    n: int

    def text(self) -> str:
        """``"x12.3 (95% CI 11.8-12.9)"``."""
        if not math.isfinite(self.ratio):
            return "-"
        if self.low == self.high == self.ratio:
            return f"x{self.ratio:.3g}"
        return f"x{self.ratio:.3g} (95% CI {self.low:.3g}-{self.high:.3g})"


def ratio_interval(
    num: ArrayLike, den: ArrayLike, *, resamples: int = 2000, seed: int = 0
) -> RatioInterval:
    """Ratio of medians of paired samples with its 95% bootstrap interval
    (``scipy.stats.bootstrap(..., paired=True, method="percentile")``, seeded).

    Pairs with a non-finite value are dropped; NaN if none is left or ``median(den) == 0``.
    """
    x, y = _finite_pairs(num, den, "num and den")
    if x.size == 0 or np.median(y) == 0:
        return RatioInterval(math.nan, math.nan, math.nan, int(x.size))
    r = float(np.median(x) / np.median(y))
    if x.size < 2 or (np.ptp(x) == 0 and np.ptp(y) == 0):
        return RatioInterval(r, r, r, int(x.size))
    from scipy.stats import bootstrap

    def stat(a: NDArray, b: NDArray, axis: int = -1) -> NDArray:
        return np.median(a, axis=axis) / np.median(b, axis=axis)

    res = bootstrap(
        (x, y),
        stat,
        paired=True,
        vectorized=True,
        n_resamples=resamples,
        confidence_level=CONFIDENCE,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    ci = res.confidence_interval
    return RatioInterval(r, float(ci.low), float(ci.high), int(x.size))


@dataclass(frozen=True)
class Distribution:
    """Summary of a sample: n, min, 5th percentile, median, 95th percentile, max (finite
    values, ``numpy.quantile``)."""

    n: int
    min: float
    p05: float
    median: float
    p95: float
    max: float

    def text(self, scale: float = 1.0, unit: str = "") -> str:
        """``"median 0.81, 5-95% 0.52-0.97, min 0.31 mm"`` (values times ``scale``)."""
        if self.n == 0:
            return "no finite values"
        u = f" {unit}" if unit else ""
        return (
            f"median {self.median * scale:.3g}, 5-95% {self.p05 * scale:.3g} to "
            f"{self.p95 * scale:.3g}, min {self.min * scale:.3g}{u}"
        )


def distribution(values: Iterable[float]) -> Distribution:
    """:class:`Distribution` of the finite values of ``values``."""
    a = finite(values)
    if a.size == 0:
        return Distribution(0, *(math.nan,) * 5)
    q = np.quantile(a, [0.0, 0.05, 0.5, 0.95, 1.0])
    return Distribution(int(a.size), *(float(v) for v in q))


def margins(band: float, steady_error: Iterable[float]) -> Distribution:
    """Distribution of ``band - |steady error|`` over runs (same unit as ``band``): how far
    inside the band (positive) or outside it (negative) each run ends."""
    return distribution(band - np.abs(finite(steady_error)))
