"""The committed robustness reports are what the code computes from the committed summary.csv
files (validate/robustness.py --report-only: no simulation), statistics included."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "robustness"


def _script():
    path = ROOT / "validate" / "robustness.py"
    spec_ = importlib.util.spec_from_file_location("robustness_script", path)
    mod = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(mod)
    return mod


def test_committed_reports_are_recomputed_from_the_committed_tables(tmp_path, capsys) -> None:
    out = tmp_path / "robustness"
    out.mkdir()
    studies = sorted(p.name for p in DOCS.iterdir() if (p / "summary.csv").exists())
    for name in studies:
        (out / name).mkdir()
        for f in ("spec.toml", "spec.json", "summary.csv", "timing.json", "report.md"):
            if (DOCS / name / f).exists():
                shutil.copy(DOCS / name / f, out / name / f)
    if (DOCS / "worst_case.json").exists():
        shutil.copy(DOCS / "worst_case.json", out / "worst_case.json")
    args = ["--out", str(out), "--draws", "1000", "--duration", "10", "--mujoco-draws", "100"]
    assert _script().main([*args, "--report-only"]) == 0
    assert "wrote" in capsys.readouterr().out
    for rel in ["report.md", "report.tex"] + [f"{n}/report.md" for n in studies]:
        assert (out / rel).read_text() == (DOCS / rel).read_text(), rel
