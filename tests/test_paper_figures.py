"""The paper reproduction: its files on a 2-case matrix, the quick run pinned to the committed
verdicts (slow), and the pure parts of rps3_mj.studies.paper."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from rps3_mj import Params
from rps3_mj.control.controllers import Switching
from rps3_mj.files import TEMP_MARK
from rps3_mj.outputs.paper_figures import EXTRA_NAMES, FIGURE_NAMES, write_figures
from rps3_mj.outputs.paper_tables import write_claims, write_metrics, write_scenarios
from rps3_mj.sim.plants import Plant, Sensor
from rps3_mj.sim.results import ARRAY_FIELDS, Result, metrics
from rps3_mj.studies import paper as rp

ROOT = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: the committed reproduction (10 s runs, both plants)
COMMITTED_CLAIMS = ROOT / "docs" / "figures" / "claims.json"


def _is_plot(p: Path) -> bool:
    # a real plot, not an empty canvas (an empty 1000x380 PNG is ~5 kB)
    return p.is_file() and p.read_bytes()[:8] == PNG_MAGIC and p.stat().st_size > 10_000


def test_figure_names() -> None:
    assert len(FIGURE_NAMES) == 15
    assert FIGURE_NAMES[0] == "fig04_phi_tracking.png"
    assert FIGURE_NAMES[6] == "fig10_phi_error_step.png"
    assert FIGURE_NAMES[-1] == "fig18_z_error_uncertain.png"


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> tuple[rp.Reproduction, Path]:
    """SMC and FL, nominal, 0.5 s on the analytic plant: every writer on the runs it has."""
    out = tmp_path_factory.mktemp("paper_small")
    cases = [rp.Case("nominal", c, Plant.ANALYTIC) for c in ("smc", "fl")]
    rep = rp.reproduce(cases=cases, duration=0.5)
    write_figures(rep, Plant.ANALYTIC, out)
    write_metrics(list(rep.metrics.values()), out)
    write_claims(rep.claims, out)
    write_scenarios(out, 0.5)
    return rep, out


def test_small_matrix_writes_the_figures_of_its_runs(small) -> None:
    _, out = small
    for name in FIGURE_NAMES[:6] + EXTRA_NAMES[:2]:  # nominal tracking, forces, extras
        assert _is_plot(out / name), name
    for name in FIGURE_NAMES[6:] + EXTRA_NAMES[2:]:  # their runs are not in the matrix
        assert not (out / name).exists(), name
    assert not [p for p in out.iterdir() if TEMP_MARK in p.name]  # temporary files renamed


def test_small_matrix_writes_metrics_tables(small) -> None:
    rep, out = small
    with open(out / "metrics.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["case"] for r in rows] == [c.key for c in rep.metrics]
    for r in rows:
        assert r["status"] == "ok"
        assert float(r["duration_s"]) == pytest.approx(0.5)
        for col in (
            "rms_phi",
            "rms_steady_Zc",
            "peak_steady_theta",
            "steady_error_Zc",
            "peak_force_N",
            "rms_force_N",
            "chattering_N_per_s",
        ):
            assert math.isfinite(float(r[col])), col
    md = (out / "metrics.md").read_text(encoding="utf-8")
    assert "### analytic plant" in md and "### mujoco plant" not in md
    assert md.count("\n| ") == len(rows) + 1  # header + one row a run
    claims = json.loads((out / "claims.json").read_text(encoding="utf-8"))
    by_id = {c["claim"]: c for c in claims}
    assert by_id["a"]["verdict"] in ("holds", "does not hold")  # its runs are there
    assert by_id["e"]["verdict"] == "not run"  # the sine runs are not
    scen = json.loads((out / "scenarios.json").read_text(encoding="utf-8"))
    assert set(rp.SCENARIO_LABELS) <= set(scen)
    assert scen["_run"] == {"duration_override_s": 0.5}


@pytest.mark.slow
def test_quick_run_reproduces_every_committed_verdict(tmp_path: Path) -> None:
    """validate/paper_figures.py --quick on both plants (40 runs of 2.5 s, ~40 s on 2 cores):
    every figure, every metrics row, and every verdict of docs/figures/claims.json (the 10 s
    reproduction) again. The quick run is shorter, so its numbers differ; the verdicts must
    not (2.5 s covers the reaching phase and 0.5 s of the disturbances)."""
    sys.path.insert(0, str(ROOT / "validate"))
    try:
        import paper_figures as script  # the script, imported as a module (its main(argv))
    finally:
        sys.path.remove(str(ROOT / "validate"))
    assert script.main(["--out", str(tmp_path), "--plant", "both", "--quick"]) == 0
    for folder, extras in ((tmp_path, EXTRA_NAMES), (tmp_path / "analytic", EXTRA_NAMES[:2])):
        for name in FIGURE_NAMES + extras:
            assert _is_plot(folder / name), folder / name
    cases = rp.standard_cases([Plant.MUJOCO, Plant.ANALYTIC])
    with open(tmp_path / "metrics.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["case"] for r in rows] == [c.key for c in cases]
    assert all(r["status"] == "ok" for r in rows)
    assert all(float(r["duration_s"]) == pytest.approx(rp.QUICK_DURATION) for r in rows)
    quick = json.loads((tmp_path / "claims.json").read_text(encoding="utf-8"))
    committed = json.loads(COMMITTED_CLAIMS.read_text(encoding="utf-8"))
    assert [(c["plant"], c["claim"]) for c in quick] == [
        (c["plant"], c["claim"]) for c in committed
    ]
    assert {(c["plant"], c["claim"]): c["verdict"] for c in quick} == {
        (c["plant"], c["claim"]): c["verdict"] for c in committed
    }
    md = (tmp_path / "claims.md").read_text(encoding="utf-8")
    verdicts = ("| **holds** |", "| **does not hold", "| **not reproduced with these gains** |")
    assert sum(md.count(v) for v in verdicts) == len(committed)


def test_encoder_claim_on_mujoco() -> None:
    """Claim (f) with the leg encoders, short MuJoCo runs: the check runs and reports the FK
    bias of the controller's wrong geometry."""
    cases = [
        rp.Case(lab, c, Plant.MUJOCO, s)
        for lab in ("nominal", "geometric")
        for c in ("smc", "fl")
        for s in (Sensor.POSE, Sensor.ENCODERS)
    ]
    rep = rp.reproduce(cases=cases, duration=0.3)
    by_id = {c.claim: c for c in rep.claims}
    chk = by_id["f.geometric.encoders"]
    assert chk.holds in (True, False)
    # FK with R, r 12-17% short misreads the tilt by ~12 mrad (measured 11.8 mrad over 10 s);
    # 2 mrad is far below that and far above Newton's 1e-12 tolerance
    assert chk.numbers["smc_fk_bias_rms_angles_rad"] > 2e-3
    assert rep.fk_bias[rp.Case("nominal", "smc", Plant.MUJOCO, Sensor.ENCODERS)] < 1e-9
    assert by_id["f.inertial.encoders"].holds is None  # its runs were not in the matrix
    assert by_id["a"].holds in (True, False)


# --------------------------------------------------------------------------------------------
# pure parts
# --------------------------------------------------------------------------------------------
def test_scenario_variants_change_only_the_controller_params() -> None:
    unc, nom = Params.paper_uncertain(), Params()
    geo, ine = rp.scenario("geometric"), rp.scenario("inertial")
    assert (geo.controller_params.R, geo.controller_params.r) == (unc.R, unc.r)
    assert (geo.controller_params.m_p, geo.controller_params.Izz) == (nom.m_p, nom.Izz)
    assert (ine.controller_params.R, ine.controller_params.m_p) == (nom.R, unc.m_p)
    assert (ine.controller_params.Ixx, ine.controller_params.Iyy, ine.controller_params.Izz) == (
        unc.Ixx,
        unc.Iyy,
        unc.Izz,
    )
    for sc in (geo, ine):
        assert sc.plant_params == nom
        assert sc.disturbance.kind == "none"
    with pytest.raises(ValueError, match="unknown scenario label"):
        rp.scenario("bogus")


def test_case_validation() -> None:
    with pytest.raises(ValueError, match="SMC only"):
        rp.Case("nominal", "fl", switching=Switching.SIGN)
    with pytest.raises(ValueError, match="analytic plant gives the true state"):
        rp.Case("nominal", "smc", Plant.ANALYTIC, Sensor.ENCODERS)
    with pytest.raises(ValueError, match=r"Case\.controller"):
        rp.Case("nominal", "pd")
    c = rp.Case("step", "smc", "mujoco", "encoders", "sign")
    assert c.key == "mujoco/encoders/step/smc-sign"
    assert c.build().smc_gains.switching is Switching.SIGN
    keys = [c.key for c in rp.standard_cases([Plant.MUJOCO, Plant.ANALYTIC])]
    assert len(keys) == len(set(keys)) == 24 + 16


def _synthetic(t: np.ndarray, e: np.ndarray, F: np.ndarray) -> Result:
    n = t.size
    arrays = {name: np.zeros((n, w)) if w > 1 else np.zeros(n) for name, w in ARRAY_FIELDS.items()}
    arrays.update(t=t, e=e, F=F)
    return Result(metadata={"status": "ok", "requested_duration_s": float(t[-1])}, **arrays)


def test_case_metrics_on_known_signals() -> None:
    t = np.linspace(0.0, 10.0, 10001)
    e = np.zeros((t.size, 3))
    e[:, 2] = np.where(t < 1.0, 0.01, 0.002)  # Zc: 2 mm offset after 1 s
    A, f = 50.0, 2.0
    F = np.stack([200.0 + A * np.sin(2 * np.pi * f * t)] * 3, axis=1)
    m = rp.case_metrics(rp.Case("step", "fl", Plant.ANALYTIC), _synthetic(t, e, F))
    assert m.steady_error[2] == pytest.approx(0.002)
    assert m.peak_steady[2] == pytest.approx(0.002)
    assert m.reaching_time[:2] == (0.0, 0.0)
    assert m.reaching_time[2] == math.inf  # never within the 1 mm band
    assert not m.converged
    # total variation of A sin(2 pi f t) is 4 A f per second (sampling error ~1e-4 relative)
    assert m.chattering == pytest.approx(4 * A * f, rel=1e-3)
    assert m.peak_force == pytest.approx(250.0, abs=1e-6)
    assert m.rms_force == pytest.approx(math.sqrt(200.0**2 + A**2 / 2), rel=1e-3)
    with pytest.raises(ValueError, match="steady_fraction"):
        rp.case_metrics(m.case, _synthetic(t, e, F), steady_fraction=0.0)


def test_missing_runs_give_no_verdict() -> None:
    t = np.linspace(0.0, 1.0, 11)
    r = _synthetic(t, np.zeros((11, 3)), np.zeros((11, 3)))
    case = rp.Case("nominal", "smc", Plant.ANALYTIC)
    claims = rp.check_claims({case: rp.case_metrics(case, r)})
    assert claims and all(c.holds is None and c.verdict == "not run" for c in claims)


def test_one_metric_definition_on_the_requested_clock() -> None:
    """CaseMetrics is results.metrics with the case's band; a run that diverged at 6 s of a
    requested 10 s is judged on the 10 s clock (steady window from 5 s) and never reached."""
    t = np.linspace(0.0, 6.0, 601)
    e = np.zeros((t.size, 3))
    r = _synthetic(t, e, np.ones((t.size, 3)))
    r = Result(
        metadata={"status": "diverged", "requested_duration_s": 10.0},
        **{name: getattr(r, name) for name in ARRAY_FIELDS},
    )
    case = rp.Case("nominal", "smc", Plant.ANALYTIC)
    m = rp.case_metrics(case, r)
    direct = metrics(r, case.build().reach_band)
    for f in dataclasses.fields(direct):  # NaN == NaN here (nothing in the final window)
        np.testing.assert_array_equal(getattr(m.metrics, f.name), getattr(direct, f.name))
    assert m.rms_steady == tuple(direct.rms_steady)
    assert m.steady_start == pytest.approx(5.0) and m.final_start == pytest.approx(8.0)
    assert m.reaching_time == (math.inf,) * 3 and not m.converged
    assert m.duration == pytest.approx(6.0)
    # without a recorded duration the samples' span is the clock
    bare = Result(metadata={}, **{name: getattr(r, name) for name in ARRAY_FIELDS})
    assert metrics(bare, case.build().reach_band).steady_start == pytest.approx(3.0)
