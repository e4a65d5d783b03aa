"""``--controller`` names on the real ``rps3``: comma lists, ``both``, ``all``, unknown names
listed in one line (exit 2), at most one for ``rps3 view`` and four side by side in a video."""

from __future__ import annotations

import argparse
import subprocess
from pathlib import Path

import pytest
from test_cli_hardening import one_line, rps3

from rps3_mj.cli.argtypes import controller_list
from rps3_mj.sim.results import Result
from rps3_mj.sim.scenario import CONTROLLER_NAMES


def error_line(proc: subprocess.CompletedProcess) -> str:
    """Exit 2, no traceback, one line on stderr: that line."""
    return one_line(proc, 2)


def test_controller_lists() -> None:
    assert controller_list("both") == ("smc", "fl")
    assert controller_list("all") == CONTROLLER_NAMES
    assert controller_list("SMC, fl,fli,smc") == ("smc", "fl", "fli")  # once each, in order
    assert controller_list("fl,both") == ("fl", "smc")
    with pytest.raises(argparse.ArgumentTypeError, match="unknown controller 'sta2'"):
        controller_list("smc,sta2")


def test_simulate_runs_a_comma_list(tmp_path: Path) -> None:
    proc = rps3(
        "simulate",
        *("--plant", "analytic", "--duration", "0.05", "--controller", "fl,fli,pid,sta"),
        *("--out", str(tmp_path / "o"), "--no-progress"),
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    for name in ("FL", "FLI", "PID", "STA"):
        assert f"\n{name} (analytic)" in proc.stdout, proc.stdout
    for name in ("fl", "fli", "pid", "sta"):
        r = Result.load(tmp_path / "o" / f"nominal_{name}_analytic_50ms.npz")
        assert r.metadata["controller_config"]["controller"] == name
    assert (tmp_path / "o" / "nominal_analytic_50ms_sliding.png").exists()  # sta records s


def test_unknown_controller_lists_the_known_ones(tmp_path: Path) -> None:
    line = error_line(rps3("simulate", "--controller", "smc,pd", cwd=tmp_path))
    assert "unknown controller 'pd'" in line and "did you mean 'pid'?" in line, line
    assert "known: smc, fl, fli, pid, sta, smc_i, both, all" in line, line
    assert not (tmp_path / "rps3_out").exists()


def test_view_takes_one_controller(tmp_path: Path) -> None:
    line = error_line(rps3("view", "--controller", "smc,fl", cwd=tmp_path))
    assert "--controller" in line and "at most 1 controller" in line, line


def test_a_video_shows_at_most_four(tmp_path: Path) -> None:
    line = error_line(
        rps3("simulate", "--controller", "all", "--video", "--plant", "analytic", cwd=tmp_path)
    )
    assert "--video shows at most 4 controllers side by side, got 6" in line, line
    assert not (tmp_path / "rps3_out").exists()
    files = [str(tmp_path / f"r{k}.npz") for k in range(5)]
    line = error_line(rps3("render", *files, "--out", str(tmp_path / "v.mp4"), cwd=tmp_path))
    assert "at most 4 results side by side, got 5" in line, line
