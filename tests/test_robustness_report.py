"""The committed robustness reports are what the code computes from the committed summary.csv
files (validate/robustness.py --report-only, run as a script: no simulation), statistics
included."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "robustness"


def test_committed_reports_are_recomputed_from_the_committed_tables(tmp_path) -> None:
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
    proc = subprocess.run(
        [sys.executable, str(ROOT / "validate" / "robustness.py"), *args, "--report-only"],
        capture_output=True,
        text=True,
        check=False,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("wrote "), proc.stdout
    for rel in ["report.md", "report.tex"] + [f"{n}/report.md" for n in studies]:
        assert (out / rel).read_text() == (DOCS / rel).read_text(), rel
