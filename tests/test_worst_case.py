"""Worst case over the uncertainty box: its draws are the Monte-Carlo draws' parametrisation
(a box point at a draw's own coordinates is that draw), and the search reports the worst it
evaluated, corners included, against the Monte-Carlo rows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rps3_mj.studies.robustness.runs import run_one
from rps3_mj.studies.robustness.sampling import draw
from rps3_mj.studies.robustness.spec import parse_spec
from rps3_mj.studies.robustness.worst_case import badness, box_draw, box_keys, search

SPREAD = {"R": 0.125, "r": 0.166667, "m_p": 0.1, "I": 0.1}


def _spec(duration: float = 0.3, scale: float = 1.0, **mismatch):
    return parse_spec(
        {
            "study": {"name": "w", "duration": duration, "samples": 4, "seed": 11},
            "mismatch": mismatch
            or {k: {"dist": "uniform", "spread": v} for k, v in SPREAD.items()},
            "grid": {"mismatch.scale": [scale]},
        }
    )


def test_a_box_point_at_a_draws_coordinates_is_that_draw() -> None:
    spec = _spec(scale=1.5)
    pt = spec.points[0]
    assert box_keys(pt) == ("R", "r", "m_p", "I")
    for sample in range(4):
        d = draw(pt, spec.seed, sample)
        v = d.values
        rel = {"R": v["mismatch_R_rel"], "r": v["mismatch_r_rel"], "m_p": v["mismatch_m_p_rel"]}
        rel["I"] = v["mismatch_Ixx_rel"]  # the common inertia factor
        z = [rel[k] / (1.5 * SPREAD[k]) for k in box_keys(pt)]
        b = box_draw(pt, z, seed=spec.seed)
        for name in ("R", "r", "m_p", "Ixx", "Iyy", "Izz"):
            assert getattr(b.controller_params, name) == pytest.approx(
                getattr(d.controller_params, name), rel=1e-12
            )
        assert b.plant_params == d.plant_params


def test_box_limits_and_unbounded_boxes_are_refused() -> None:
    pt = _spec().points[0]
    with pytest.raises(ValueError, match="in \\[-1, 1\\]"):
        box_draw(pt, [1.5, 0, 0, 0], seed=11)
    with pytest.raises(ValueError, match="4 values"):
        box_draw(pt, [0, 0], seed=11)
    normal = _spec(R={"dist": "normal", "spread": 0.1}).points[0]
    with pytest.raises(ValueError, match="unbounded"):
        box_keys(normal)
    # the corner is the box's edge: R 12.5 % too large at z = +1, 12.5 % too small at -1
    hi = box_draw(pt, [1, 0, 0, 0], seed=11).controller_params.R
    lo = box_draw(pt, [-1, 0, 0, 0], seed=11).controller_params.R
    assert (hi / 0.4, lo / 0.4) == pytest.approx((1.125, 0.875))


def test_search_reports_the_worst_it_ran_and_compares_with_monte_carlo() -> None:
    spec = _spec(R={"dist": "uniform", "spread": 0.125}, m_p={"dist": "uniform", "spread": 0.1})
    pt = spec.points[0]
    bad_mc = [{"status": "ok", **dict.fromkeys(_peak_cols(), 1.0)}]  # far outside the band
    w = search(pt, "fl", seed=spec.seed, mc_rows=bad_mc, maxiter=1)
    assert w.keys == ("R", "m_p")
    assert w.runs == 4 + 5 * 2  # corners, then the initial population and one generation
    assert w.badness >= w.corner_badness > 0.0
    assert w.mc_as_bad and w.mc_n == 1
    # the reported draw, run again, gives the reported badness (nothing mixed up)
    again = run_one(pt, box_draw(pt, w.z, seed=spec.seed), "fl", seed=spec.seed)
    assert badness(again, pt.band) == pytest.approx(w.badness, rel=1e-12)
    good_mc = [{"status": "ok", **dict.fromkeys(_peak_cols(), 0.0)}]
    assert not search(pt, "fl", seed=spec.seed, mc_rows=good_mc, maxiter=1).mc_as_bad
    assert badness({"status": "diverged"}, pt.band) == math.inf


def _peak_cols() -> list[str]:
    return ["peak_steady_phi_rad", "peak_steady_theta_rad", "peak_steady_Zc_m"]


def test_badness_is_the_worst_axis_over_its_band() -> None:
    row = {"status": "ok", "peak_steady_phi_rad": 1e-3, "peak_steady_theta_rad": 3e-3}
    row["peak_steady_Zc_m"] = 0.5e-3
    assert badness(row, np.array([2e-3, 2e-3, 1e-3])) == pytest.approx(1.5)
