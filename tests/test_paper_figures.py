"""validate/paper_figures.py --quick end to end, and the pure parts of rps3_mj.reproduction."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from rps3_mj import Params
from rps3_mj import reproduction as rp
from rps3_mj.controllers import Switching
from rps3_mj.results import ARRAY_FIELDS, Result
from rps3_mj.simulate import Plant, Sensor

_ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("paper_figures",
                                               _ROOT / "validate" / "paper_figures.py")
pf = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pf)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def quick_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One --quick run on the analytic plant (~30 s on 2 cores)."""
    out = tmp_path_factory.mktemp("paper_figures")
    assert pf.main(["--out", str(out), "--plant", "analytic", "--quick"]) == 0
    return out


def test_quick_writes_every_figure(quick_out: Path) -> None:
    fig_dir = quick_out / "analytic"
    assert len(pf.FIGURE_NAMES) == 15
    assert pf.FIGURE_NAMES[0] == "fig04_phi_tracking.png"
    assert pf.FIGURE_NAMES[-1] == "fig18_z_error_uncertain.png"
    # the encoder-bias extra is MuJoCo-only
    for name in pf.FIGURE_NAMES + pf.EXTRA_NAMES[:2]:
        p = fig_dir / name
        assert p.is_file(), name
        assert p.read_bytes()[:8] == PNG_MAGIC, name
        assert p.stat().st_size > 10_000, name  # a real plot, not an empty canvas


def test_quick_writes_metrics_tables(quick_out: Path) -> None:
    cases = rp.standard_cases([Plant.ANALYTIC])
    with open(quick_out / "metrics.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["case"] for r in rows] == [c.key for c in cases]
    for r in rows:
        assert r["status"] == "ok"
        assert float(r["duration_s"]) == pytest.approx(pf.QUICK_DURATION)
        for col in ("rms_phi", "rms_steady_Zc", "peak_steady_theta", "steady_error_Zc",
                    "peak_force_N", "rms_force_N", "chattering_N_per_s"):
            assert math.isfinite(float(r[col])), col
    md = (quick_out / "metrics.md").read_text(encoding="utf-8")
    assert "### analytic plant" in md
    assert md.count("\n| ") == len(cases) + 1  # header + one row a run


def test_quick_checks_every_claim(quick_out: Path) -> None:
    claims = json.loads((quick_out / "claims.json").read_text(encoding="utf-8"))
    ids = [c["claim"] for c in claims]
    assert ids == ["a", "b", "c", "d", "d'", "e", "f.geometric.pose", "f.inertial.pose",
                   "f.uncertain.pose", "f'", "f''", "g.nominal", "g.step"]
    for c in claims:
        assert c["plant"] == "analytic"
        assert c["verdict"] in ("holds", "does not hold"), c
        assert c["numbers"], c["claim"]
        assert all(isinstance(v, float) or v in ("inf", "-inf", "nan")
                   for v in c["numbers"].values())
        assert c["detail"] and c["statement"]
    md = (quick_out / "claims.md").read_text(encoding="utf-8")
    assert md.count("| **holds** |") + md.count("| **does not hold** |") == len(claims)
    scen = json.loads((quick_out / "scenarios.json").read_text(encoding="utf-8"))
    assert set(rp.SCENARIO_LABELS) <= set(scen)


def test_encoder_claim_on_mujoco() -> None:
    """Claim (f) with the leg encoders, short MuJoCo runs: the check runs and reports the FK
    bias of the controller's wrong geometry."""
    cases = [rp.Case(lab, c, Plant.MUJOCO, s) for lab in ("nominal", "geometric")
             for c in ("smc", "fl") for s in (Sensor.POSE, Sensor.ENCODERS)]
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
    assert (ine.controller_params.Ixx, ine.controller_params.Iyy,
            ine.controller_params.Izz) == (unc.Ixx, unc.Iyy, unc.Izz)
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
    with pytest.raises(ValueError, match="Case.controller"):
        rp.Case("nominal", "pid")
    c = rp.Case("step", "smc", "mujoco", "encoders", "sign")
    assert c.key == "mujoco/encoders/step/smc-sign"
    assert c.build().smc_gains.switching is Switching.SIGN
    keys = [c.key for c in rp.standard_cases([Plant.MUJOCO, Plant.ANALYTIC])]
    assert len(keys) == len(set(keys)) == 24 + 16


def _synthetic(t: np.ndarray, e: np.ndarray, F: np.ndarray) -> Result:
    n = t.size
    arrays = {name: np.zeros((n, w)) if w > 1 else np.zeros(n) for name, w in
              ARRAY_FIELDS.items()}
    arrays.update(t=t, e=e, F=F)
    return Result(metadata={"status": "ok", "requested_duration_s": float(t[-1])}, **arrays)


def test_case_metrics_on_known_signals() -> None:
    t = np.linspace(0.0, 10.0, 10001)
    e = np.zeros((t.size, 3))
    e[:, 2] = np.where(t < 1.0, 0.01, 0.002)            # Zc: 2 mm offset after 1 s
    A, f = 50.0, 2.0
    F = np.stack([200.0 + A * np.sin(2 * np.pi * f * t)] * 3, axis=1)
    m = rp.case_metrics(rp.Case("step", "fl", Plant.ANALYTIC), _synthetic(t, e, F))
    assert m.steady_error[2] == pytest.approx(0.002)
    assert m.peak_steady[2] == pytest.approx(0.002)
    assert m.reaching_time[:2] == (0.0, 0.0)
    assert m.reaching_time[2] == math.inf                  # never within the 1 mm band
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
