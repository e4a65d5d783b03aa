"""The study spec, its draws, the sensing wrapper and the statistics of rps3 sweep."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from rps3_mj import Params
from rps3_mj.cli.sweep import EXAMPLE_SPEC
from rps3_mj.control.controllers import FeedbackLinearization, TaskState
from rps3_mj.model.kinematics import X_NAMES
from rps3_mj.studies import scenarios
from rps3_mj.studies.robustness import builtin
from rps3_mj.studies.robustness.claims import claim_d_e, claim_f
from rps3_mj.studies.robustness.runs import run_chunk
from rps3_mj.studies.robustness.sampling import draw
from rps3_mj.studies.robustness.sensing import NoisySensing
from rps3_mj.studies.robustness.spec import SpecError, parse_spec
from rps3_mj.studies.robustness.summary import varying_columns
from rps3_mj.studies.statistics import wilson_interval

BOX = {
    "R": {"dist": "uniform", "spread": 0.125},
    "r": {"dist": "uniform", "spread": 0.167},
    "m_p": {"dist": "uniform", "spread": 0.1},
    "I": {"dist": "uniform", "spread": 0.1},
}


def spec(**sections):
    raw = {"study": {"name": "t", "duration": 0.2, "samples": 3, "seed": 7, "chunk": 2}}
    for k, v in sections.items():
        if k == "study":
            raw["study"].update(v)
        else:
            raw[k] = v
    return parse_spec(raw)


# --------------------------------------------------------------------------------------------
# spec errors: one line naming the key
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "sections, key",
    [
        ({"stduy": {}}, "stduy"),
        ({"study": {"sample": 3}}, "study.sample"),
        ({"mismatch": {"Rb": 0.1}}, "mismatch.Rb"),
        ({"mismatch": {"R": {"dist": "uniform", "spred": 0.1}}}, "mismatch.R.spred"),
        ({"mismatch": {"R": {"dist": "uniform", "spread": -0.1}}}, "mismatch.R.spread"),
        ({"plant": {"m_p": {"dist": "normal", "spread": -1.0}}}, "plant.m_p.spread"),
        ({"plant": {"R": {"dist": "uniform", "spread": 1.5}}}, "plant.R"),
        ({"mismatch": {"r": -1.0}}, "mismatch.r"),
        ({"plant": {"R": -0.4}}, "plant.R"),
        ({"disturbance": {"kind": "ramp"}}, "disturbance.kind"),
        (
            {"disturbance": {"amplitude": {"dist": "uniform", "low": -10, "high": 10}}},
            "disturbance.amplitude",
        ),
        ({"noise": {"encoder_std": 1e-5}}, "noise.encoder_std"),
        ({"noise": {"pose_std": -1e-5}}, "noise.pose_std"),
        ({"gains": {"fl": {"omega": 0.0}}}, "gains.fl.omega"),
        ({"gains": {"smc": {"beta": 1.0}}}, "gains.smc"),
        ({"grid": {"study.seed": [1, 2]}}, "grid.study.seed"),
        ({"grid": {"mismatch.scale": []}}, "grid.mismatch.scale"),
        ({"study": {"duration": 0.0105}}, "study.duration"),
        ({"study": {"scenario": "windy"}}, "study.scenario"),
        ({"study": {"controllers": ["smc", "pd"]}}, "study.controllers"),
    ],
)
def test_invalid_spec_is_one_line_naming_the_key(sections, key):
    with pytest.raises(SpecError) as info:
        spec(**sections)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(key) or f"{key}:" in msg, msg


def test_a_grid_point_error_names_the_point():
    with pytest.raises(SpecError, match=r"gains.fl.omega.*grid point"):
        spec(grid={"gains.fl.omega": [10.0, -1.0]})


def test_example_spec_parses_and_is_small():
    s = parse_spec(tomllib.loads(EXAMPLE_SPEC))
    assert set(s.controllers) == {"smc", "fl"}
    assert s.n_runs <= 20 and s.points[0].duration <= 2.0  # small: its time is in docs/robustness


# --------------------------------------------------------------------------------------------
# draws: seeded per sample, distributions as specified
# --------------------------------------------------------------------------------------------
def test_draw_depends_only_on_seed_and_sample():
    s = spec(mismatch=BOX, grid={"mismatch.scale": [0.5, 1.0]})
    a = draw(s.points[1], s.seed, 2)
    b = draw(s.points[1], s.seed, 2)
    assert a.values == b.values
    assert draw(s.points[1], s.seed, 1).values != a.values
    assert draw(s.points[1], s.seed + 1, 2).values != a.values
    # common random numbers across grid levels: the relative error scales with the level
    lo, hi = draw(s.points[0], s.seed, 2).values, a.values
    for name in ("R", "r", "m_p", "Ixx"):
        assert hi[f"mismatch_{name}_rel"] == pytest.approx(
            2 * lo[f"mismatch_{name}_rel"], rel=1e-12
        )  # rounding only


def test_rows_do_not_depend_on_chunking():
    a = spec(mismatch=BOX, study={"chunk": 2})
    b = spec(mismatch=BOX, study={"chunk": 3})
    rows_a = [r for k in range(a.n_chunks) for r in run_chunk(a, k)]
    rows_b = [r for k in range(b.n_chunks) for r in run_chunk(b, k)]
    assert rows_a == rows_b
    # both controllers of a sample see the same draw
    smc, fl = rows_a[0], rows_a[1]
    assert (smc["controller"], fl["controller"]) == ("smc", "fl")
    assert smc["ctrl_R_m"] == fl["ctrl_R_m"] and smc["sample"] == fl["sample"]


def test_uniform_relative_mismatch_has_the_stated_bounds_and_mean():
    s = spec(
        mismatch={"R": {"dist": "uniform", "spread": 0.2, "bias": -0.1}}, study={"samples": 2000}
    )
    d = np.array([draw(s.points[0], s.seed, i).values["mismatch_R_rel"] for i in range(2000)])
    assert d.min() >= -0.3 - 1e-12 and d.max() <= 0.1 + 1e-12
    # mean -0.1, std of U(-0.2, 0.2) = 0.2/sqrt(3); 5 standard errors
    assert abs(d.mean() + 0.1) < 5 * 0.2 / math.sqrt(3) / math.sqrt(2000)
    assert d.max() - d.min() > 0.39  # it really spreads over the box


def test_normal_plant_draw_has_the_stated_std():
    s = spec(plant={"m_p": {"dist": "normal", "mean": 50.0, "std": 2.0}})
    m = np.array([draw(s.points[0], s.seed, i).values["plant_m_p_kg"] for i in range(3000)])
    # std estimate of n normal samples has relative standard error 1/sqrt(2n); 5 of them
    assert abs(m.std(ddof=1) / 2.0 - 1.0) < 5 / math.sqrt(2 * 3000)
    assert abs(m.mean() - 50.0) < 5 * 2.0 / math.sqrt(3000)


def test_inertia_factor_keeps_the_triangle_inequality():
    s = spec(mismatch={"I": {"dist": "uniform", "spread": 0.3}}, study={"samples": 50})
    for i in range(50):
        d = draw(s.points[0], s.seed, i)
        assert d.feasible
        c = d.controller_params
        assert c.Izz / c.Ixx == pytest.approx(2.0, rel=1e-12)


def test_infeasible_draws_are_rows_not_gaps():
    # huge normal mass spread: some plant masses are <= 0 (Params refuses them); the
    # initial offset down to -1 m puts half the starts below the base (workspace check)
    s = spec(
        plant={"m_p": {"dist": "normal", "spread": 1.0}},
        initial_offset={"Zc": {"dist": "uniform", "low": -1.0, "high": 0.0}},
        study={"samples": 12, "controllers": ["fl"], "chunk": 12},
    )
    rows = run_chunk(s, 0)
    assert [r["run_id"] for r in rows] == list(range(12))
    status = {r["status"] for r in rows}
    assert "infeasible" in status and "ok" in status
    reasons = " ".join(r["reason"] for r in rows if r["status"] == "infeasible")
    assert "m_p" in reasons and ("Zc" in reasons or "workspace" in reasons.lower())
    for r in rows:
        if r["status"] == "infeasible":
            assert not r["success"] and math.isnan(r["rms_steady_Zc_m"])


def test_a_diverging_run_is_a_row_with_its_time():
    # 5000 N pulling every leg down against a 3000 N actuator limit: the platform falls
    s = spec(
        disturbance={
            "kind": "step",
            "amplitude": 5000.0,
            "onset": 0.05,
            "channel": [-1.0, -1.0, -1.0],
        },
        study={"duration": 1.0, "samples": 1, "controllers": ["smc"]},
    )
    (row,) = run_chunk(s, 0)
    assert row["status"] == "diverged"
    assert 0.05 < row["divergence_time_s"] < 1.0
    assert not row["success"]


# --------------------------------------------------------------------------------------------
# sensing
# --------------------------------------------------------------------------------------------
def _sensing(sensor, std, rate_std, ctrl_params=Params(), seed=0, samples=4000):
    fl = FeedbackLinearization(ctrl_params, scenarios.FL_GAINS)
    return NoisySensing(
        fl,
        sensor,
        Params(),
        std=std,
        rate_std=rate_std,
        rng=np.random.default_rng(seed),
        samples=samples,
        control_dt=1e-3,
        x0=[0.05, -0.05, 0.5],
    )


def test_pose_noise_has_the_stated_std_and_is_white():
    s = _sensing("pose", [1e-3, 2e-3, 3e-3], [0.0, 0.0, 0.1])
    x, xd = np.array([0.05, -0.05, 0.5]), np.zeros(3)
    m = np.array(
        [
            np.concatenate(
                [s.measure(k * 1e-3, TaskState(x, xd)).x, s.measure(k * 1e-3, TaskState(x, xd)).xd]
            )
            for k in range(4000)
        ]
    )
    n = m - np.concatenate([x, xd])
    std = n.std(axis=0, ddof=1)
    # relative standard error of a std estimate: 1/sqrt(2 n); 5 of them
    assert np.allclose(std[[0, 1, 2, 5]] / [1e-3, 2e-3, 3e-3, 0.1], 1.0, atol=5 / math.sqrt(8000))
    assert np.all(std[[3, 4]] == 0.0)
    lag1 = np.corrcoef(n[:-1, 0], n[1:, 0])[0, 1]
    assert abs(lag1) < 5 / math.sqrt(4000)  # white: no correlation between samples


def test_noise_of_a_sample_does_not_depend_on_call_count():
    a, b = _sensing("pose", 1e-3, 0.0), _sensing("pose", 1e-3, 0.0)
    st = TaskState(np.array([0.0, 0.0, 0.5]), np.zeros(3))
    for _ in range(3):
        a.measure(0.0, st)
    assert np.array_equal(a.measure(0.005, st).x, b.measure(0.005, st).x)


def test_encoder_sensing_reads_the_true_pose_with_the_exact_geometry():
    s = _sensing("encoders", 0.0, 0.0)
    x, xd = np.array([0.06, -0.04, 0.52]), np.array([0.1, -0.2, 0.05])
    m = s.measure(0.0, TaskState(x, xd))
    assert np.allclose(m.x, x, atol=1e-11)  # Newton stops at |l(x) - l| <= 1e-12 m
    assert np.allclose(m.xd, xd, atol=1e-9)


def test_encoder_sensing_with_a_wrong_platform_radius_misreads_the_tilt():
    # leg-length differences are ~ r x tilt: FK with r_c reads the tilt r / r_c too large
    s = _sensing("encoders", 0.0, 0.0, ctrl_params=Params(r=0.25))
    x = np.array([0.06, 0.0, 0.5])
    m = s.measure(0.0, TaskState(x, np.zeros(3)))
    assert m.x[0] / x[0] == pytest.approx(0.3 / 0.25, rel=0.05)  # first-order estimate


def test_encoder_noise_propagates_through_the_forward_kinematics():
    # with leg noise sigma_l, the tilt reading scatters by about sigma_l / (r * 1.5^0.5)..;
    # here only check that it scatters at all and by the order of sigma_l / r
    s = _sensing("encoders", 1e-5, 0.0)
    x = np.array([0.0, 0.0, 0.5])
    phi = np.array([s.measure(k * 1e-3, TaskState(x, np.zeros(3))).x[0] for k in range(500)])
    assert 0.2 * 1e-5 / 0.3 < phi.std() < 5 * 1e-5 / 0.3


# --------------------------------------------------------------------------------------------
# statistics
# --------------------------------------------------------------------------------------------
def _wilson_oracle(k, n, z=1.959963984540054):
    """The Wilson interval by its definition: the p with |k/n - p| <= z sqrt(p (1-p) / n),
    found by bisection (a second algorithm for the closed form)."""
    ph = k / n

    def inside(p):
        return abs(ph - p) <= z * math.sqrt(p * (1 - p) / n)

    def edge(lo, hi):  # lo inside, hi outside (or the reverse)
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if inside(mid) == inside(lo):
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    centre = (ph + z * z / (2 * n)) / (1 + z * z / n)  # always inside
    low = 0.0 if inside(0.0) else edge(centre, 0.0)
    high = 1.0 if inside(1.0) else edge(centre, 1.0)
    return low, high


@pytest.mark.parametrize("k, n", [(0, 10), (5, 10), (10, 10), (1, 1000), (973, 1000), (3, 7)])
def test_wilson_interval_matches_its_definition(k, n):
    assert wilson_interval(k, n) == pytest.approx(_wilson_oracle(k, n), abs=1e-12)


def test_wilson_interval_detects_a_wrong_formula():
    # the Wald interval (p +- z sqrt(p(1-p)/n)) is what a careless implementation returns;
    # it collapses to a point at p = 0, which the Wilson interval does not
    wald = (0.0, 0.0)
    assert wilson_interval(0, 10) != pytest.approx(wald, abs=1e-3)
    assert wilson_interval(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)  # Wilson 1927 table


def test_varying_columns_skip_duplicates_and_constants():
    rows = [
        {"mismatch_Ixx_rel": v, "mismatch_Iyy_rel": v, "plant_R_m": 0.4, "dist_kind": "none"}
        for v in (0.1, 0.2)
    ]
    assert varying_columns(rows) == ["mismatch_Ixx_rel"]


def test_builtin_studies_parse_and_round_trip_through_toml():
    for name in builtin.STUDIES:
        s = builtin.study_spec(name, draws=10, duration=1.0, mujoco_draws=4)
        assert tomllib.loads(s.text) == s.raw
    unc = builtin.study_spec("uncertainty", draws=10, duration=1.0, mujoco_draws=4)
    # the scale-1 box reaches Table 1's uncertain column exactly at its corner
    assert unc.points[2].mismatch["R"].a == pytest.approx(-0.125)
    assert unc.points[2].mismatch["r"].a == pytest.approx(-1 / 6, abs=1e-6)


def test_claim_f_compares_each_draw_with_its_own_exact_model_run():
    # with sensor noise the exact-model FL error differs per draw (its noise): (f) must
    # compare a draw with the same draw at scale 0, not with one nominal run
    s = parse_spec(
        {
            "study": {"samples": 2, "duration": 0.2},
            "noise": {"pose_std": 1e-4},
            "grid": {"mismatch.scale": [0.0, 1.0]},
        }
    )

    def row(point, sample, controller, rms, success):
        r = {
            "point": point,
            "sample": sample,
            "controller": controller,
            "status": "ok",
            "success": success,
        }
        r.update(
            {
                f"rms_steady_{a}_{u}": rms
                for a, u in zip(("phi", "theta", "Zc"), ("rad", "rad", "m"), strict=True)
            }
        )
        return r

    rows = [
        row(0, 0, "fl", 1e-4, True),
        row(0, 0, "smc", 1e-5, True),
        row(0, 1, "fl", 1e-5, True),
        row(0, 1, "smc", 1e-5, True),
        row(1, 0, "fl", 5e-4, False),
        row(1, 0, "smc", 1e-5, True),  # 5x its own
        row(1, 1, "fl", 5e-4, False),
        row(1, 1, "smc", 1e-5, True),
    ]  # 50x its own
    _, probs = claim_f(s, rows)
    assert probs == {"scale 1": (1, 2, False)}  # (k, n, deterministic)


def test_claim_d_e_counts_the_draws_where_each_claim_holds():
    """(d): FL's |mean steady Zc error| beyond the band's 1 mm AND SMC's inside, per step
    level; (e): SMC's steady RMS below FL's on every axis, per sine level. Hand-made rows: the
    counts are known."""
    s = parse_spec(
        {
            "study": {"samples": 2, "duration": 0.2},
            "disturbance": {"frequency": 1.0},
            "grid": {"disturbance.kind": ["step", "sine"], "disturbance.amplitude": [100.0]},
        }
    )
    step, sine = (pt.index for pt in s.points)
    assert s.points[step].band[2] == 1e-3  # the band's Zc half-width the claim compares with

    def row(point, sample, controller, zc, rms):
        r = {"point": point, "sample": sample, "controller": controller, "status": "ok"}
        r.update(success=True, mean_steady_Zc_m=zc, smc_eps_margin=1.0)
        r.update(rms_force_N=1.0, peak_force_N=1.0)
        r.update(
            {
                f"rms_steady_{a}_{u}": v
                for a, u, v in zip(X_NAMES, ("rad", "rad", "m"), rms, strict=True)
            }
        )
        return r

    rows = [
        row(step, 0, "fl", 2e-3, (1e-4,) * 3),  # (d) holds: FL 2 mm, SMC 0.5 mm
        row(step, 0, "smc", -5e-4, (1e-5,) * 3),
        row(step, 1, "fl", 2e-3, (1e-4,) * 3),  # (d) fails: SMC also beyond 1 mm
        row(step, 1, "smc", 1.5e-3, (1e-5,) * 3),
        row(sine, 0, "fl", 0.0, (1e-4, 1e-4, 1e-4)),  # (e) holds on every axis
        row(sine, 0, "smc", 0.0, (1e-5, 1e-5, 1e-5)),
        row(sine, 1, "fl", 0.0, (1e-4, 1e-4, 1e-6)),  # (e) fails on Zc
        row(sine, 1, "smc", 0.0, (1e-5, 1e-5, 1e-5)),
    ]
    d_lines, e_lines, d_probs, e_probs = claim_d_e(s, rows)
    assert d_probs == {"step 100 N": (1, 2, False)}
    assert e_probs == {"sine 100 N": (1, 2, False)}
    assert len(d_lines) == len(e_lines) == 1 and d_lines[0].startswith("step 100 N: 1/2")
