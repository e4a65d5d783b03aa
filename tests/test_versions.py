"""Versions: one definition (pyproject.toml), reported by ``rps3 --version`` and recorded in
every result's metadata together with the MuJoCo version the run used."""

from __future__ import annotations

import importlib.metadata
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest

import rps3_mj
from rps3_mj.sim.loop import run_scenarios
from rps3_mj.sim.results import Result
from rps3_mj.studies import scenarios

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT_VERSION = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]


def test_package_version_is_the_pyproject_one() -> None:
    assert rps3_mj.__version__ == PYPROJECT_VERSION
    with pytest.raises(AttributeError, match="no attribute '__verison__'"):
        rps3_mj.__verison__  # the module __getattr__ still refuses other names


@pytest.mark.parametrize(
    "command",
    [["-c", "from rps3_mj.cli import main; main(['--version'])"], ["-m", "rps3_mj", "--version"]],
    ids=["rps3", "python -m rps3_mj"],
)
def test_rps3_version_prints_one_line_and_exits_0(command: list[str]) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, *command],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    want = (
        f"rps3 {PYPROJECT_VERSION} (mujoco {mujoco.__version__}, numpy {np.__version__}, "
        f"numba {importlib.metadata.version('numba')})"
    )
    assert proc.stdout.splitlines() == [want]


@pytest.mark.parametrize("plant", ["analytic", "mujoco"])
def test_every_result_records_the_versions_it_was_computed_with(plant: str, tmp_path) -> None:
    batch = run_scenarios(scenarios.get("nominal"), ["smc", "fl"], plant=plant, duration=0.02)
    results = list(batch)
    assert len(results) == 2
    for r in results:
        v = r.metadata["versions"]
        assert v["mujoco"] == mujoco.__version__ and v["rps3_mj"] == PYPROJECT_VERSION
        assert v["numpy"] == np.__version__ and v["numba"]
    results[0].save(tmp_path / "r")
    assert Result.load(tmp_path / "r.npz").metadata["versions"] == results[0].metadata["versions"]
