"""validate/leg_mass_study.py end to end (short runs, analytic plant, run as the script it is)
and the study's pure parts (rps3_mj.studies.leg_mass)."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from rps3_mj import Params
from rps3_mj.studies import leg_mass as lm

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "validate" / "leg_mass_study.py"


def _script(*args: str) -> subprocess.CompletedProcess:
    """Run the script as a user does, in a subprocess (nothing loaded by path here)."""
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=ROOT,
        check=False,
    )


def test_cases_build_the_right_models():
    s = lm.case_scenario(lm.LegMassCase(1.5, "fl", "massless"))
    assert s.plant_params.legs.mass == pytest.approx(1.5, rel=1e-15)
    assert s.controller_params.legs is None
    s = lm.case_scenario(lm.LegMassCase(1.5, "smc", "legs"))
    assert s.controller_params.legs == s.plant_params.legs
    assert s.controller_params.replace(legs=None) == Params()  # otherwise the paper's values
    assert lm.plant_params(0.0) == Params()
    with pytest.raises(ValueError, match="model must be one of"):
        lm.LegMassCase(1.0, "fl", "heavy")
    with pytest.raises(ValueError, match="leg mass"):
        lm.LegMassCase(-1.0, "fl", "legs")


def _row(mass, ratio):
    band = (2e-3, 2e-3, 1e-3)
    return lm.LegMassRow(
        case=lm.LegMassCase(mass, "fl", "massless"),
        status="ok",
        rms_steady=(0.0, 0.0, 0.0),
        peak_steady=(0.0, 0.0, ratio * 1e-3),
        reaching_time=(0.3, 0.3, 0.4 if ratio < 1 else math.inf),
        peak_force=700.0,
        band=band,
    )


def test_band_limit_interpolates_the_crossing():
    rows = [_row(0.0, 0.01), _row(1.0, 0.6), _row(2.0, 1.4), _row(3.0, 2.0)]
    first, interp = lm.band_limit(rows, "fl")
    assert first == 2.0
    assert interp == pytest.approx(1.5)  # 0.6 -> 1.4 crosses 1 half way
    assert lm.band_limit(rows[:2], "fl") == (None, None)
    # a marginal run: peak over the 2nd half just above the band, but inside at the end
    marginal = dataclasses.replace(_row(2.0, 1.2), reaching_time=(0.3, 0.3, 9.8))
    first, interp = lm.band_limit([rows[0], rows[1], marginal, rows[3]], "fl")
    assert first == 3.0 and interp == pytest.approx(1.0 + 0.4 / 0.6)


def test_script_quick_run(tmp_path):
    """0 and 3 kg, 0.5 s on the analytic plant: every file written, one row per case."""
    res = _script("--out", str(tmp_path), "--plant", "analytic", "--quick", "--duration", "0.5")
    assert res.returncode == 0, res.stderr
    with open(tmp_path / "leg_mass.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * 2 * 2  # masses x controllers x models
    heavy = {(r["controller"], r["model"]): r for r in rows if float(r["leg_mass_kg"]) == 3.0}
    # knowing 3 kg legs costs force (the legs are accelerated and held up too)
    assert float(heavy["fl", "legs"]["peak_force_N"]) > float(
        heavy["fl", "massless"]["peak_force_N"]
    )
    md = (tmp_path / "leg_mass.md").read_text(encoding="utf-8")
    assert md.count("\n| 3.00 |") == 4
    assert (tmp_path / "leg_mass.png").stat().st_size > 10_000
    meta = json.loads((tmp_path / "leg_mass.json").read_text(encoding="utf-8"))
    assert meta["settings"]["plant"] == "analytic" and len(meta["rows"]) == 8
    assert not list(tmp_path.glob(".*tmp*"))  # temporary files renamed


def test_script_rejects_negative_mass(tmp_path):
    res = _script("--out", str(tmp_path / "o"), "--masses", "-1")
    assert res.returncode == 2
    assert "--masses" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o").exists()
