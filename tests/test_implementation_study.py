"""validate/implementation.py end to end in its ``--quick`` form (1 s runs on the MuJoCo plant,
every controller, run as the script it is, in a subprocess): the files, the CSV, a boundary or
'not reached up to X' for every controller and effect, and the SMC limit cycle of the
harmonic-balance theory against the simulated one."""

from __future__ import annotations

import csv
import itertools
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rps3_mj.sim.scenario import CONTROLLER_NAMES

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "validate" / "implementation.py"
EFFECTS = ("control_period", "delay", "actuator_bandwidth")


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp_path_factory.mktemp("implementation")
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=ROOT,
        check=False,
    )
    return proc, out


def test_quick_study_writes_every_file(study) -> None:
    proc, out = study
    assert proc.returncode == 0, proc.stderr[-2000:]
    names = {p.name for p in out.iterdir()}
    expected = {"implementation.csv", "implementation.json", "implementation.md", "theory.json"}
    assert expected | {f"{e}.png" for e in EFFECTS} <= names
    assert not [n for n in names if ".part-" in n], "a temporary file was left behind"
    meta = json.loads((out / "implementation.json").read_text())
    assert meta["quick"] is True and meta["plant"] == "mujoco"
    assert json.loads((out / "theory.json").read_text())["fl"][0]["critical_delay_s"] > 0


def test_csv_has_every_controller_and_effect_from_the_ideal_out_to_divergence(study) -> None:
    _, out = study
    with open(out / "implementation.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["controller"] for r in rows} == set(CONTROLLER_NAMES)
    for c in CONTROLLER_NAMES:
        for e in EFFECTS:
            sel = [r for r in rows if r["controller"] == c and r["effect"] == e]
            # the first row of each sweep is the ideal loop, which runs
            assert sel and sel[0]["status"] == "ok", (c, e)
            values = [float(r["value"]) for r in sel]
            # outwards: a longer period / delay, a lower bandwidth, each value once
            step = (lambda a, b: b < a) if e == "actuator_bandwidth" else (lambda a, b: b > a)
            assert all(step(a, b) for a, b in itertools.pairwise(values)), (c, e)
            # nothing is run after a controller has diverged along an effect
            div = [i for i, r in enumerate(sel) if r["status"] == "diverged"]
            assert div in ([], [len(sel) - 1]), (c, e)


def test_report_gives_each_boundary_or_how_far_it_was_not_reached(study) -> None:
    _, out = study
    md = (out / "implementation.md").read_text()
    for c in CONTROLLER_NAMES:
        for e in EFFECTS:
            line = next(ln for ln in md.splitlines() if ln.startswith(f"| {c.upper()} | {e} |"))
            cells = [x.strip() for x in line.strip("|").split("|")]
            for cell in cells[3:5]:  # first out of band, first diverged
                assert re.fullmatch(r"(not reached up to )?[0-9.e+-]+ (ms|Hz)", cell), line


def test_smc_limit_cycle_matches_the_harmonic_balance(study) -> None:
    """The delay-induced limit cycle of the SMC (theory: describing function on the exact
    discrete loop) against the simulated e oscillation, 5 ms delay, every axis. Tolerance
    25 %: the describing function neglects the higher harmonics of the saturation and the
    beta |e| term, and the 1 s quick run leaves a 0.5 s window (the full study's agreement is
    in docs/implementation/implementation.md); the frequency is resolved to the 2 Hz bins of
    that window, and must agree to 10 %."""
    _, out = study
    md = (out / "implementation.md").read_text()
    rows = [ln for ln in md.splitlines() if re.match(r"\| 5 ms \| (phi|theta|Zc) \|", ln)]
    assert len(rows) == 3, md
    for ln in rows:
        cells = [x.strip() for x in ln.strip("|").split("|")]
        assert 0.75 < float(cells[4]) < 1.25, ln
        assert float(cells[6]) == pytest.approx(float(cells[5]), rel=0.1), ln
