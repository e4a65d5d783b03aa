"""rps3_mj.studies.statistics against independent values: Wilson bounds from the formula's
published values, scipy's own tests on hand-checkable data, hand-computed medians."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rps3_mj.studies.statistics import (
    clopper_pearson_interval,
    distribution,
    identical_rows,
    margins,
    median,
    paired_test,
    proportion,
    quantile,
    ratio_interval,
    wilson_interval,
)


def test_median_is_the_conventional_one_not_the_upper_middle_value() -> None:
    # hand-computed: the mean of the two middle values of an even count
    assert median([13.5, 13.6, 1.0, 20.0]) == pytest.approx(13.55)
    assert median([3.0, 1.0, 2.0]) == 2.0
    assert median([1.0, math.nan, math.inf, 3.0]) == 2.0  # non-finite values dropped
    assert math.isnan(median([]))
    # linear interpolation: the 95th percentile of 0..100 is 95, of 0..10 is 9.5
    assert quantile(range(101), 0.95) == pytest.approx(95.0)
    assert quantile(range(11), 0.95) == pytest.approx(9.5)


def test_wilson_and_clopper_pearson_bounds_match_published_values() -> None:
    # Wilson (1927) / Newcombe (1998), table I: 0/10 -> (0, 0.2775); 81/263 -> (0.2553, 0.3662)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(81, 263) == pytest.approx((0.2553, 0.3662), abs=1e-4)
    # Clopper-Pearson, Newcombe (1998) table I: 0/10 -> (0, 0.3085); 81/263 -> (0.2527, 0.3676)
    assert clopper_pearson_interval(0, 10) == pytest.approx((0.0, 0.3085), abs=1e-4)
    assert clopper_pearson_interval(81, 263) == pytest.approx((0.2527, 0.3676), abs=1e-4)
    # 0 of n exactly: the upper bound is 1 - 0.025^(1/n)
    assert clopper_pearson_interval(0, 100)[1] == pytest.approx(1 - 0.025 ** (1 / 100), rel=1e-9)


def test_a_deterministic_level_has_no_interval() -> None:
    p = proportion(1000, 1000, deterministic=True)
    assert p.low is None and p.high is None
    assert p.text() == "holds (deterministic, 1000 identical runs)"
    assert proportion(0, 40, deterministic=True).text().startswith("does not hold")
    q = proportion(1000, 1000)
    assert (q.low, q.high) == pytest.approx((0.99617, 1.0), abs=1e-5)
    assert q.text() == "1000/1000 = 1.000 (95% CI 0.996-1.000)"
    assert proportion(3, 10, method="clopper-pearson").low == pytest.approx(0.0667, abs=1e-4)
    with pytest.raises(ValueError, match="0 or n successes"):
        proportion(3, 10, deterministic=True)
    with pytest.raises(ValueError, match="method"):
        proportion(3, 10, method="wald")


def test_identical_rows_ignore_the_draw_labels_only() -> None:
    rows = [{"run_id": i, "sample": i, "rms": 1.0, "x": math.nan} for i in range(3)]
    assert identical_rows(rows)
    rows[2] = dict(rows[2], rms=1.0 + 1e-15)
    assert not identical_rows(rows)
    assert not identical_rows(rows[:1])  # one run says nothing about repetition


def test_paired_wilcoxon_matches_scipy_and_a_hand_computed_effect() -> None:
    from scipy.stats import wilcoxon

    a = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    b = a + np.array([0.5, 1.5, -0.25, 2.0, 3.0, 1.0])  # a lower in 5 of 6
    t = paired_test(a, b)
    assert (t.n, t.wins, t.losses, t.ties) == (6, 5, 1, 0)
    assert t.p_value == pytest.approx(wilcoxon(a, b).pvalue, rel=1e-12)
    # |d| ranks: 0.25 -> 1 (a > b), 0.5 -> 2, 1 -> 3, 1.5 -> 4, 2 -> 5, 3 -> 6 (a < b)
    # R- = 20, R+ = 1: r = (20 - 1) / 21
    assert t.effect == pytest.approx(19 / 21)
    assert t.median_difference == pytest.approx(np.median(a - b))
    assert "5/6 pairs" in t.text("SMC", "FL") and "Wilcoxon" in t.text()


def test_sign_test_is_the_exact_binomial() -> None:
    a, b = np.zeros(10), np.r_[np.ones(9), -np.ones(1)]  # a lower in 9 of 10
    t = paired_test(a, b, method="sign")
    # two-sided exact: 2 * P(X >= 9 | n = 10, p = 1/2) = 2 * 11 / 1024
    assert t.p_value == pytest.approx(22 / 1024)
    assert t.effect == pytest.approx(0.8)
    d = paired_test(np.ones(5), 2 * np.ones(5), deterministic=True)
    assert math.isnan(d.p_value) and d.wins == 5 and "deterministic" in d.text()


def test_ratio_interval_contains_the_ratio_and_narrows_with_n() -> None:
    rng = np.random.default_rng(1)
    den = rng.lognormal(0.0, 0.3, 400)
    num = 10.0 * den * rng.lognormal(0.0, 0.05, 400)
    r = ratio_interval(num, den)
    assert r.ratio == pytest.approx(np.median(num) / np.median(den))
    assert r.low < r.ratio < r.high and r.low > 9.0 and r.high < 11.0
    small = ratio_interval(num[:40], den[:40])
    assert small.high - small.low > r.high - r.low
    const = ratio_interval(np.full(5, 2.0), np.full(5, 4.0))
    assert (const.ratio, const.low, const.high) == (0.5, 0.5, 0.5)


def test_margins_are_band_minus_the_absolute_error() -> None:
    m = margins(1e-3, [0.2e-3, -0.5e-3, 1.5e-3, math.nan])
    # hand: 1 - (0.2, 0.5, 1.5) mm = (0.8, 0.5, -0.5) mm
    assert (m.n, m.min, m.median, m.max) == pytest.approx((3, -0.5e-3, 0.5e-3, 0.8e-3))
    assert distribution([]).n == 0


def _study_rows():
    """Synthetic rows of a 2-level study (mismatch.scale 0 and 1) x 4 draws x 2 controllers:
    scale 0 identical per controller (deterministic), scale 1 varying."""
    from rps3_mj.studies.robustness.spec import parse_spec

    spec = parse_spec(
        {
            "study": {"name": "t", "duration": 0.2, "samples": 4, "seed": 7},
            "mismatch": {"R": {"dist": "uniform", "spread": 0.1}},
            "grid": {"mismatch.scale": [0.0, 1.0]},
        }
    )
    rows, run = [], 0
    for point in (0, 1):
        for sample in range(4):
            for c, base in (("smc", 1e-4), ("fl", 5e-4)):
                v = base * (1.0 if point == 0 else 1.0 + sample)
                rows.append(
                    {
                        "run_id": run,
                        "point": point,
                        "sample": sample,
                        "controller": c,
                        "status": "ok",
                        "reason": "",
                        **{f"rms_steady_{a}": v for a in ("phi_rad", "theta_rad", "Zc_m")},
                        **{f"mean_steady_{a}": v for a in ("phi_rad", "theta_rad", "Zc_m")},
                        "peak_force_N": 100.0 + (sample if point else 0) + (c == "fl"),
                        "success": bool(v < 1e-3),
                    }
                )
                run += 1
    return spec, rows


def test_study_report_reads_its_csv_and_states_deterministic_levels(tmp_path) -> None:
    import csv

    from rps3_mj.studies.robustness.store import format_value
    from rps3_mj.studies.robustness.summary import group_stats, read_summary, report_markdown

    spec, rows = _study_rows()
    with open(tmp_path / "summary.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(list(rows[0]))
        w.writerows([format_value(v) for v in r.values()] for r in rows)
    back = read_summary(tmp_path / "summary.csv")
    assert back == rows  # typed values back: ints, floats, bools, strings
    stats = {(g.point, g.controller): g for g in group_stats(spec, back)}
    assert stats[0, "smc"].deterministic and not stats[1, "smc"].deterministic
    assert stats[0, "fl"].ci == (1.0, 1.0)  # no sampling interval on a deterministic level
    # FL at scale 1: rms 5e-4 x (1, 2, 3, 4): conventional median 1.25e-3 (not 1.5e-3)
    assert stats[1, "fl"].rms_median[0] == pytest.approx(1.25e-3)
    # Zc margin: band 1 mm - |mean| 0.5 .. 2 mm
    assert stats[1, "fl"].margin[2].median == pytest.approx(1e-3 - 1.25e-3)
    text = report_markdown(spec, back)
    assert "1 (deterministic, n = 4)" in text
    assert "0.250 [0.046, 0.699]" in text  # FL at scale 1: 1 of 4 inside, Wilson
    assert "SMC below FL in 4/4 pairs (Wilcoxon p = 0.12" in text


def test_study_report_states_the_median_force_variation_per_group() -> None:
    from rps3_mj.studies.robustness.summary import group_stats, report_markdown

    spec, rows = _study_rows()
    for r in rows:  # SMC chatters: TV 1e4 x (1 .. 4) N/s at scale 1; FL 60 N/s
        k = 1.0 + (r["sample"] if r["point"] else 0)
        r["chattering_N_per_s"] = (1e4 * k) if r["controller"] == "smc" else 60.0
        r["hf_share"] = 0.9 if r["controller"] == "smc" else 0.01
    stats = {(g.point, g.controller): g for g in group_stats(spec, rows)}
    assert stats[1, "smc"].chattering_median == pytest.approx(2.5e4)  # median of 1, 2, 3, 4 e4
    assert stats[1, "fl"].hf_share_median == pytest.approx(0.01)
    text = report_markdown(spec, rows)
    assert "median force TV (N/s) / >20 Hz share" in text
    assert "| 2.5e+04 / 0.9 |" in text and "| 60 / 0.01 |" in text
    # a summary from before the effort columns: '-' in their place, nothing breaks
    old = [
        {k: v for k, v in r.items() if k not in ("chattering_N_per_s", "hf_share")} for r in rows
    ]
    assert "| - / - |" in report_markdown(spec, old)
