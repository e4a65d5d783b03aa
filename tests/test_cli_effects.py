"""``rps3 simulate`` implementation-effect options (issue 20): every nonsensical value is refused
by the real console script before anything runs, exit 2, one line naming the option; an ideal
record reaches the loop as nothing at all."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from rps3_mj.cli.simulate import FIRST_RUN_NOTICE, simulation_keywords
from rps3_mj.sim.effects import Implementation

RPS3 = Path(sys.executable).with_name("rps3")
SHORT = ("simulate", "--plant", "analytic", "--duration", "0.2")


def refused(*args: str, cwd: Path) -> str:
    """Run ``rps3 simulate`` with ``args``: exit 2, no traceback, one line on stderr, nothing
    written; returns the line."""
    out = cwd / "out"
    proc = subprocess.run(
        [str(RPS3), *SHORT, "--out", str(out), *args],
        check=False,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        env=dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")),
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln != FIRST_RUN_NOTICE]
    assert len(lines) == 1, proc.stderr
    assert not out.exists() or not any(out.iterdir())  # refused before anything was written
    return lines[0]


@pytest.mark.skipif(not RPS3.exists(), reason=f"no rps3 console script at {RPS3}")
@pytest.mark.parametrize(
    "args, expected",
    [
        (("--delay", "0.0015"), "--delay 0.0015 s is not a whole number of plant steps"),
        (("--delay", "-0.001"), "argument --delay: --delay must be >= 0 s"),
        (("--delay", "0.2"), "--delay 0.2 s is not shorter than the run (0.2 s)"),
        (("--control-period", "0.0005"), "--control-period 0.0005 s is below the plant step"),
        (("--control-period", "0.0025"), "--control-period 0.0025 s is not a whole number"),
        (("--control-period", "0.003"), "--control-period 0.003 s: the run (0.2 s) is not a"),
        (("--control-period", "0"), "argument --control-period: --control-period must be > 0"),
        (("--actuator-bandwidth", "600"), "--actuator-bandwidth 600 Hz is above the Nyquist"),
        (("--actuator-bandwidth", "-3"), "argument --actuator-bandwidth: --actuator-bandwidth"),
        (("--force-rate-limit", "nan"), "argument --force-rate-limit: --force-rate-limit must"),
        (("--encoder-resolution", "1e-6"), "--encoder-resolution quantises the leg encoders"),
        (("--pose-noise", "-1"), "argument --pose-noise: --pose-noise must be >= 0"),
        (("--rate-noise", "x"), "argument --rate-noise: --rate-noise must be a number"),
        (("--seed", "-2"), "argument --seed: must be >= 0"),
    ],
)
def test_nonsense_is_refused_in_one_line(args: tuple[str, ...], expected: str, tmp_path) -> None:
    line = refused(*args, cwd=tmp_path)
    assert line.startswith("rps3 simulate: error: ") and expected in line, line


def test_an_ideal_record_passes_nothing() -> None:
    # the default and an explicit control period equal to the plant step are the paper's loop
    assert simulation_keywords(Implementation(), 1e-3, 0.2, "pose") == {}
    assert simulation_keywords(Implementation(control_period=1e-3), 1e-3, 0.2, "pose") == {}
    assert simulation_keywords(Implementation(seed=4), 1e-3, 0.2, "pose") == {}


def test_a_non_ideal_record_is_passed_on() -> None:
    imp = Implementation(delay=2e-3)
    assert simulation_keywords(imp, 1e-3, 0.2, "pose") == {"implementation": imp}


@pytest.mark.skipif(not RPS3.exists(), reason=f"no rps3 console script at {RPS3}")
def test_a_run_prints_and_records_its_effort(tmp_path) -> None:
    import json

    import numpy as np

    from rps3_mj.sim.results import Result, metrics
    from rps3_mj.studies import scenarios

    out = tmp_path / "out"
    proc = subprocess.run(
        [str(RPS3), *SHORT, "--controller", "fl", "--out", str(out), "--no-progress"],
        check=False,
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")),
    )
    assert proc.returncode == 0, proc.stderr
    head = next(ln for ln in proc.stdout.splitlines() if ln.startswith("effort "))
    assert "TV reach" in head and "energy" in head
    stem = out / "nominal_fl_analytic_200ms"
    side = json.loads(stem.with_suffix(".json").read_text())
    res = Result.load(stem.with_suffix(".npz"))
    assert res.metadata["metrics"] == side["metrics"]
    # the recorded numbers are the metrics of the recorded samples
    m = metrics(res, scenarios.get("nominal").reach_band)
    for key in ("rms_force", "chattering", "force_squared_integral", "actuator_energy"):
        assert side["metrics"][key] == pytest.approx(getattr(m, key), rel=1e-12), key
    assert side["metrics"]["saturation_time"] == 0.0
    np.testing.assert_allclose(side["metrics"]["rms_steady"], m.rms_steady, rtol=1e-12)


@pytest.mark.skipif(not RPS3.exists(), reason=f"no rps3 console script at {RPS3}")
def test_the_effects_reach_the_run_and_its_metadata(tmp_path) -> None:
    """A real run with a delay and an actuator lag: it runs (exit 0), its metadata records the
    implementation, and its forces differ from the ideal run's (the effects were applied)."""
    import json

    import numpy as np

    def run(name: str, *extra: str) -> dict:
        out = tmp_path / name
        proc = subprocess.run(
            [str(RPS3), *SHORT, "--controller", "fl", "--out", str(out), *extra],
            check=False,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            env=dict(os.environ, MPLBACKEND="Agg"),
        )
        assert proc.returncode == 0, proc.stderr
        (meta,) = out.glob("*_fl_analytic*.json")
        (npz,) = out.glob("*_fl_analytic*.npz")
        return {"meta": json.loads(meta.read_text()), "F": np.load(npz)["F"]}

    ideal = run("ideal")
    real = run("real", "--delay", "0.003", "--actuator-bandwidth", "20")
    assert "implementation" not in ideal["meta"]
    assert real["meta"]["implementation"]["delay_s"] == 0.003
    assert np.max(np.abs(real["F"] - ideal["F"])) > 1.0  # N: a 3 ms delay and a 20 Hz lag
