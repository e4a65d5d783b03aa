"""validate/controllers.py (the fair comparison of issue 19): the end-to-end smoke run as the
script it is, its bad-input exit, and its pure parts (the cost's formula on hand-made
histories, the parametrisations' defaults, the held-out draws)."""

from __future__ import annotations

import csv
import json
import math
import signal
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from rps3_mj.control.controllers import FLGains
from rps3_mj.control.integral_action import FLI_GAINS, SMC_I_GAINS
from rps3_mj.control.pid import PID_GAINS
from rps3_mj.control.super_twisting import STA_GAINS
from rps3_mj.sim.scenario import CONTROLLER_NAMES
from rps3_mj.studies import scenarios

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "validate" / "controllers.py"


def _script(*args: str) -> subprocess.CompletedProcess:
    """Run the script as a user does, in a subprocess."""
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=ROOT,
        check=False,
    )


@pytest.fixture(scope="module")
def study():
    """The procedure's module (rps3_mj.studies.tuning: the pure functions the script runs)."""
    from rps3_mj.studies import tuning

    return tuning


def test_quick_run_writes_every_output(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    p = _script("--quick", "--out", str(out))
    assert p.returncode == 0, p.stderr
    last = p.stdout.strip().splitlines()[-1]
    assert last.startswith("controllers: ranking ") and str(out) in last
    assert sorted(f.name for f in out.iterdir()) == [
        "controllers.csv",
        "controllers.json",
        "controllers.png",
        "report.md",
    ]
    with open(out / "controllers.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    # 6 controllers x (tuned, default) analytic + 6 tuned on MuJoCo
    assert len(rows) == 3 * len(CONTROLLER_NAMES)
    assert {(r["controller"], r["gains"], r["plant"]) for r in rows} >= {
        (c, g, "analytic") for c in CONTROLLER_NAMES for g in ("tuned", "default")
    }
    meta = json.loads((out / "controllers.json").read_text(encoding="utf-8"))
    assert [t["controller"] for t in meta["tuning"]] == list(CONTROLLER_NAMES)
    for t in meta["tuning"]:
        # the tuned point is the best one evaluated, so never worse than the default
        assert t["cost"] <= t["default_cost"]
        assert t["evaluations"] >= 1 and t["runs"] == 4 * t["evaluations"]
    # the same held-out draws for every controller: one per-draw cost per draw
    assert {len(v) for v in meta["per_draw_cost"].values()} <= {8, 2}
    assert len(meta["ranking_tests"]) == len(CONTROLLER_NAMES) - 1
    assert (out / "controllers.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_unknown_controller_is_one_line_exit_2(tmp_path: Path) -> None:
    p = _script("--quick", "--out", str(tmp_path / "x"), "--controllers", "fl,lqr")
    assert p.returncode == 2
    assert p.stderr.strip() == (
        "error: --controllers: unknown lqr; expected some of " + ", ".join(CONTROLLER_NAMES)
    )
    assert not (tmp_path / "x").exists()


class _One(SimpleNamespace):
    """A one-run stand-in for a BatchResult (t, arrays, status, len)."""

    def __len__(self) -> int:
        return 1


def _batch(t, e, F, status="ok") -> _One:
    """True error ``e`` about a zero reference, forces ``F``."""
    x = np.asarray(e, dtype=float)[None]
    return _One(
        t=t,
        arrays={"x": x, "x_ref": np.zeros_like(x), "F": np.asarray(F, dtype=float)[None]},
        status=np.array([status]),
    )


def test_cost_by_hand(study) -> None:
    t = np.arange(0.0, 3.0 + 5e-4, 1e-3)  # 3 s at 1 kHz
    e = np.zeros((t.size, 3))
    e[:, 0] = 2e-3  # 2 mrad on phi throughout; after SETTLE_S too
    e[t < study.SETTLE_S, 2] = 0.5  # a large Zc error only inside the transient: ignored
    F = np.zeros((t.size, 3))
    F[:, 1] = 300.0 * t  # leg 2 ramps at 300 N/s: TV per leg mean = 100 N/s
    b = _batch(t, e, F)
    m = study.run_metrics(b, force_limit=3000.0)
    # RMS over axes of (2, 0, 0) mrad = 2 / sqrt(3); + W_TV x 100 N/s; never saturated
    want = 2.0 / math.sqrt(3.0) + study.W_TV * 100.0
    assert m.cost[0] == pytest.approx(want, rel=1e-9)  # rounding only
    assert study.cost(m) == pytest.approx(want, rel=1e-9)
    assert m.steady[0] == pytest.approx([2e-3, 0.0, 0.0], abs=1e-15)
    # saturating: leg 1 at the limit for the last 0.3 s of 3 s = 10 % of the run
    F2 = F.copy()
    F2[t >= 2.7 - 1e-9, 0] = 3000.0
    m2 = study.run_metrics(_batch(t, e, F2), force_limit=3000.0)
    assert m2.saturated[0] == pytest.approx(0.1, abs=2e-3)  # +-1 sample of 3001
    assert m2.excess[0] == 0.0  # at the limit, not beyond it
    # beyond the limit (an unclipped training plant): 3300 N is 10 % over -> + W_PEAK x 0.1
    F3 = F.copy()
    F3[-1, 2] = 3300.0
    m3 = study.run_metrics(_batch(t, e, F3), force_limit=3000.0)
    tv3 = 100.0 + 3300.0 / 3.0 / 3.0  # leg 3 jumps by 3300 N in the last step: its TV / 3 legs
    want3 = 2.0 / math.sqrt(3.0) + study.W_TV * tv3 + study.W_PEAK * 0.1
    assert study.cost(m3) == pytest.approx(want3, rel=1e-9)
    diverged = study.run_metrics(_batch(t, e, F, "diverged"), force_limit=3000.0)
    assert study.cost(diverged) == study.DIVERGED_COST


def test_families_reproduce_the_defaults(study) -> None:
    """At its default parameters every parametrisation gives the module's default gains."""
    fam = study.FAMILIES
    assert set(fam) == set(CONTROLLER_NAMES)
    assert fam["fl"].gains(fam["fl"].default) == FLGains.critically_damped(15.0)
    assert fam["fl"].gains(fam["fl"].default) == scenarios.FL_GAINS
    assert fam["smc"].gains(fam["smc"].default) == scenarios.SMC_GAINS
    assert fam["fli"].gains(fam["fli"].default) == FLI_GAINS
    assert fam["pid"].gains(fam["pid"].default) == PID_GAINS
    assert fam["sta"].gains(fam["sta"].default) == STA_GAINS
    assert fam["smc_i"].gains(fam["smc_i"].default) == SMC_I_GAINS
    for f in fam.values():
        assert all(lo <= v <= hi for v, (lo, hi) in zip(f.default, f.bounds, strict=True))


def test_draws_are_seeded_and_inside_the_box(study) -> None:
    a = study.draws(50, 7, 1.0)
    b = study.draws(50, 7, 1.0)
    c = study.draws(50, 8, 1.0)
    assert np.array_equal(a[2], b[2]) and [s.controller_params for s in a[0]] == [
        s.controller_params for s in b[0]
    ]
    assert not np.array_equal(a[2], c[2])
    assert a[2].shape == (50, 1001, 2, 3)
    p0 = scenarios.get("nominal").plant_params
    for s, d in zip(a[0], a[1], strict=True):
        p = s.controller_params
        assert s.plant_params == p0  # the plant is the paper's; only the model is off
        assert abs(p.R / p0.R - 1) <= 0.125 + 1e-12
        assert abs(p.r / p0.r - 1) <= 1 / 6 + 1e-12
        assert abs(p.m_p / p0.m_p - 1) <= 0.1 + 1e-12
        assert p.Ixx / p0.Ixx == pytest.approx(p.Izz / p0.Izz, rel=1e-12)  # one factor
        assert s.disturbance == d and 1.0 <= d.onset <= 3.0 and 0.0 <= d.amplitude <= 100.0


def test_sigterm_exits_143_with_one_line_and_no_file(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    p = subprocess.Popen(
        [sys.executable, str(SCRIPT), "--quick", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        first = p.stdout.readline()  # the first tuned controller: the study is under way
        assert first.startswith("tuned"), first
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 143
    assert err.strip().splitlines() == [
        "controllers: interrupted (SIGTERM); no file left half-written"
    ]
    assert list(out.iterdir()) == []  # outputs are written at the end, atomically


def test_refuses_to_replace_a_file_it_did_not_write(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    out.mkdir()
    (out / "report.md").write_text("mine\n", encoding="utf-8")
    p = _script("--quick", "--out", str(out))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --out: ")
    assert "report.md" in lines[0] and "--overwrite" in lines[0]
    assert (out / "report.md").read_text(encoding="utf-8") == "mine\n"
    assert p.stdout == ""  # refused before any run
